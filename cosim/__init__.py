"""The co-simulation runner: slaves, master, scenarios, MCAP logs and metrics.

Modules: :mod:`~cmmvib.cosim.slave` (the slave lifecycle), :mod:`~cmmvib.cosim.fmu_slave`
(FMI 2.0 co-simulation FMUs), :mod:`~cmmvib.cosim.master` (the multi-rate master),
:mod:`~cmmvib.cosim.scenario` (YAML scenarios), :mod:`~cmmvib.cosim.cases` (controller
cases), :mod:`~cmmvib.cosim.mcaplog` / :mod:`~cmmvib.cosim.logreader` (logging),
:mod:`~cmmvib.cosim.metrics` (J(s) and friends), :mod:`~cmmvib.cosim.runner` (a run).
"""
