"""The supervisory adaptive controller of Shi & Ni and its baselines (issue 5).

Modules, one concept each:

* :mod:`~cmmvib.controller.settings` - every parameter, the ``paper`` and ``tuned`` presets;
* :mod:`~cmmvib.controller.state_space` - ARX(n, n-1) to state space (eq. 7), stability tests;
* :mod:`~cmmvib.controller.kalman` - time-varying Kalman filter with the P = P_s I reset;
* :mod:`~cmmvib.controller.predictive` - the predictive law (eqs. 8-10);
* :mod:`~cmmvib.controller.washout` - the high-pass through which the correction acts;
* :mod:`~cmmvib.controller.shaping` - ZV and ZVD input shapers (baselines);
* :mod:`~cmmvib.controller.identifier_adapter` - the protocol to :mod:`cmmvib.ident`;
* :mod:`~cmmvib.controller.adaptive` - :class:`AdaptiveController`, :class:`FixedModelController`;
* :mod:`~cmmvib.controller.slave`, :mod:`~cmmvib.controller.cases` - co-simulation cases;
* :mod:`~cmmvib.controller.mode_plant` - a small plant for closed-loop checks without FMUs.

See ``docs/controller.md``.
"""
