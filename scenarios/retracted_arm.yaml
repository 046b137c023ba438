# The nominal motion of Table 2 with the arm fully retracted (arm_extension 0): the
# paper (Fig. 3) shows the 21.2, 26.5 and 34.2 Hz peaks absent there. Keys: docs/runner.md.
schema_version: 1
name: retracted_arm
description: The nominal motion with the horizontal arm fully retracted (fewer modes, Fig. 3).
plant:
  fmu: builtin
servo:
  fmu: builtin
timing:
  fine_step: 0.00025       # s, servo-plant exchange
  controller_step: 0.0025  # s, 400 Hz
  initial_rest: 1.0        # s
motion:
  cycles: 1
  speed_per_volt: 0.05     # m/s per V of the built-in servo
  moves:
    - {direction: +X, command: 2.0, duration: 3.0, dwell: 4.0, arm_extension: 0.0}
    - {direction: -X, command: 2.0, duration: 3.0, dwell: 4.0, arm_extension: 0.0}
cases:
  - {name: none, type: none}
seed: 1
metrics:
  samples: 256
  settling_threshold: 0.1  # V
  speed_fraction: 0.95
