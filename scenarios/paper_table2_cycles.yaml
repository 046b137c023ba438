# The paper's nominal case (Table 2) repeated for four cycles: arm at (0, 0, Zmax), a +X
# then a -X move of 2.0 V (0.1 m/s) for 3.0 s with 4.0 s dwells, after a 1.0 s rest. The
# J(s) table shows the last cycle and the learning over cycles; j_table.json has every
# event. Only the uncontrolled case is listed: docs/results.py runs it with every controller
# and baseline case (cmmvib run --set 'cases=[...]' does the same by hand). Keys: docs/runner.md.
schema_version: 1
name: paper_table2_cycles
description: The nominal case of Table 2 repeated for four cycles (the base of docs/results.py).
plant:
  fmu: builtin
servo:
  fmu: builtin
timing:
  fine_step: 0.00025       # s, servo-plant exchange
  controller_step: 0.0025  # s, 400 Hz
  initial_rest: 1.0        # s
motion:
  cycles: 4
  speed_per_volt: 0.05     # m/s per V of the built-in servo
  moves:
    - {direction: +X, command: 2.0, duration: 3.0, dwell: 4.0, arm_extension: 1.0}
    - {direction: -X, command: 2.0, duration: 3.0, dwell: 4.0, arm_extension: 1.0}
cases:
  - {name: none, type: none}
seed: 1
metrics:
  samples: 256
  settling_threshold: 0.1  # V
  speed_fraction: 0.95
