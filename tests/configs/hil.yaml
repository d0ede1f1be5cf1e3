# The HIL bench for the tests on the development VM: config/hil.yaml with the timing WIDENED.
# The CI profile (docs/watchdog.md) is 100 / 200 / 50 ms (heartbeat, DAQ dead-man, no fresh
# output); these tests widen it further to 500 / 1000 / 500 ms, as tests/configs/daemon.yaml
# does, and say so: they share the VM's two cores with the daemon, its watchdog, its bridge,
# the simulated DAQ, their clients and other test runs, and with a load average of 9-11 the
# loop was measured stalling for 81 ms (output_stale, the watchdog's heartbeat trip and the
# DAQ's dead-man, all correctly) under the 100 / 200 / 50 profile. The DAQ frame timeout and
# the transducer staleness are widened to 500 samples (500 ms, as output_timeout): at a load
# average of 5-6 the simulated DAQ's own process was measured silent for 230-290 ms. The strict 3-sample reaction
# is tested with its own override (test_hil.py: the DAQ killed) and in lockstep
# (test_can.py). The tests replace driver.options.port with a free port per bench.
timing:
  heartbeat_timeout: 0.500
  deadman_timeout: 1.000
  output_timeout: 0.500
limits:
  transducer_stale_cycles: 500
park:                             # FASTER than the default's 0.1 m/s and 0.5 m/s^2, to save
  speed: 0.3                      # test time: an engage or a park takes 1.9 s instead of 5.2 s,
  acceleration: 1.5               # and most daemon tests do both. The default's park is run by
                                  # tests/test_embedded_default.py (the embedded default exactly)
                                  # and tests/test_stop_and_park.py (lockstep)
driver:
  name: can
  options:
    interface: udp_multicast
    channel: ff11:7079:7468:6f6e:6465:6d6f:6d63:6173
    port: 43113
    hop_limit: 0
    fd: true
    missed_frames: 500
    counter_gap_max: 1
hosts:
  vehicle_input: false            # no cmd/vehicle cueing in the bridge: its start (2-4 s, which
                                  # the bridge process waits for) is not these tests'; tests/test_hosts.py
                                  # turns it on
