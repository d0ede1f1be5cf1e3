# A held pose, a step in heave, a stuck valve and a hose burst; time series to CSV.
# Run: motiond sim run sim/scenarios/step_and_faults.yaml
duration: 3.0
seed: 1
initial_pose: [0, 0, 0, 0, 0, 0]        # neutral-relative, m and deg
events:
  - {t: 0.0, hold_pose: [0, 0, 0, 0, 0, 0], gain: 5.0}
  - {t: 0.5, hold_pose: [0, 0, 0.1, 0, 0, 0]}
  - {t: 1.5, fault: valve_stuck, actuator: 2}
  - {t: 2.0, clear: valve_stuck}
  - {t: 2.5, fault: hose_burst, actuator: 4}
  - {t: 2.6, isolation: false}
output: step_and_faults.csv
