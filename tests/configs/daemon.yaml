# Config for the daemon tests on the development VM. Only what differs from config/default.yaml.
# The timing profile (docs/watchdog.md) is widened beyond the embedded default's 100 / 200 / 50 ms
# and says so: these tests share the VM's two cores with the daemon, its watchdog, its bridge,
# their clients and other test runs, and with a load average of 7.5 the loop was measured
# stalling for 265 ms (output_stale and the watchdog's heartbeat trip, both correctly). These
# tests are about the interface and the modes; the loop's timing is measured by
# benchmarks/loop.py, the watchdog's reaction by benchmarks/watchdog.py, and the dead-man's by
# tests/test_drivers.py and tests/test_watchdog.py. Flight recordings (written on every trip,
# docs/recorder.md) go to /tmp, not into the checkout.
timing:
  heartbeat_timeout: 0.500
  deadman_timeout: 1.000
  output_timeout: 0.500
park:                             # FASTER than the default's 0.1 m/s and 0.5 m/s^2, to save
  speed: 0.3                      # test time: an engage or a park takes 1.9 s instead of 5.2 s,
  acceleration: 1.5               # and most daemon tests do both. The default's park is run by
                                  # tests/test_embedded_default.py (the embedded default exactly)
                                  # and tests/test_stop_and_park.py (lockstep)
driver:
  name: sim
recorder:
  directory: /tmp/motiond-test-recordings
hosts:
  vehicle_input: false            # no cmd/vehicle cueing in the bridge: its start (2-4 s, which
                                  # the bridge process waits for) is not these tests'; tests/test_hosts.py
                                  # turns it on
