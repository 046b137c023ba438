# The paper's nominal case (Shi & Ni, Table 2 "without control"): arm at (0, 0, Zmax),
# a +X move then a -X move, each a 2.0 V velocity-command step (0.1 m/s) for 3.0 s,
# each followed by a 4.0 s dwell, after a 1.0 s rest. The dwell lets the ~1.5 s ringing
# decay (to 0.3 %) before the next event, so events do not interfere. Three cycles: the
# adaptive controller starts cold (zero coefficients) and learns; the J(s) table shows the
# last cycle and the learning over cycles. Cases: no control, the supervisory adaptive
# controller tuned for this plant, and the same with the paper's own parameters
# (docs/controller.md, "Presets"). Keys: docs/runner.md.
schema_version: 1
name: paper_table2
description: Nominal case of the paper's Table 2, arm fully extended, three cycles.
plant:
  fmu: builtin
servo:
  fmu: builtin
timing:
  fine_step: 0.00025       # s, servo-plant exchange
  controller_step: 0.0025  # s, 400 Hz
  initial_rest: 1.0        # s
motion:
  cycles: 3
  speed_per_volt: 0.05     # m/s per V of the built-in servo
  moves:
    - {direction: +X, command: 2.0, duration: 3.0, dwell: 4.0, arm_extension: 1.0}
    - {direction: -X, command: 2.0, duration: 3.0, dwell: 4.0, arm_extension: 1.0}
cases:
  - {name: none, type: none}
  - {name: adaptive, type: adaptive, parameters: {preset: tuned}}
  - {name: adaptive_paper, type: adaptive, parameters: {preset: paper}}
seed: 1
metrics:
  samples: 256
  settling_threshold: 0.1  # V
  speed_fraction: 0.95
