"""Calibrate a scenario's plant model against measured data (``cmmvib calibrate``).

Replay the measured velocity command through the scenario's servo and plant, diagnose
the residual (:mod:`~cmmvib.calibrate.diagnostics`), rank and fit candidate effects
added around the plant (:mod:`~cmmvib.calibrate.effects`,
:mod:`~cmmvib.calibrate.candidates`), keep them while they explain a significant part
of the residual (:mod:`~cmmvib.calibrate.loop`) and report (:mod:`~cmmvib.calibrate.report`).
See ``docs/calibration.md``.
"""
