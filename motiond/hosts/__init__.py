"""UDP host adapters (docs/hosts.md): each is one client of the daemon, in a process of its own.

:mod:`.moog` is the Moog-6DOF2000E-compatible host interface (DOF, length and MDA modes),
:mod:`.telemetry` the generic per-axis telemetry input of game and sim rigs; :mod:`.common`
holds the socket, the allowed-host list, the counters and the daemon link they share.
"""
