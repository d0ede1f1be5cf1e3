# Config for the daemon tests on the development VM. Only what differs from config/default.yaml:
# the VM stalls for 1-50 ms at times (SPEC §2) and the tests share its two cores with the
# daemon and its clients, so the overrun trip (default 20 per 1000 cycles) is widened to 900 per
# 1000 cycles: these tests are about the interface and the modes, the loop's timing is measured
# by benchmarks/loop.py. Nothing else changes.
limits:
  overrun_limit: 900
