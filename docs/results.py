"""Write docs/results.md: every controller case under every plant condition.

    python docs/results.py [--jobs 2] [--cycles 4] [--out docs/results.md]

Runs ``scenarios/paper_table2_cycles.yaml`` (the paper's nominal moves, repeated) with
the cases ``none``, ``zv``, ``zvd``, ``fixed_model``, ``adaptive`` (presets ``paper`` and
``tuned``, and the tuned preset without its models scheduled at rest, ``MOVE_MEMORY_ONLY``) and
``adaptive_no_supervision`` (tuned, every rule off), at the nominal plant and with the arm
at extension 0 and 0.5, the belt stiffness and the servo loop gain at -50 % and +50 %, and
the adaptive cases at the nominal plant with five more noise seeds (their spread). Every
figure is taken from the last cycle of each run, from the metrics of the run's MCAP log
(``cmmvib.cosim.metrics``); nothing is typed in, and the rules (travel, time to speed) are
checked on every cycle. A last section moves the arm between measurements (extension 1, 0,
then 1 again, a cycle each, ``POSITION_SEEDS``; the cases above but ``MOVE_MEMORY_ONLY``,
and the tuned preset with one model memory for every position, ``ONE_MEMORY``) and gives
every cycle: how each case copes with a position it was not tuned at, and with a return.

The baselines are tuned once, at the nominal plant, as a user would: the shapers at the
nominal dominant mode (15.0 Hz, 1.5 %, ``fmus/CmmPlant/readme.md``), the fixed-model
controller on an ARX(8) model fitted by batch least squares
(``cmmvib.ident.batch.fit_arx``) to the nominal uncontrolled run.
"""

import argparse
import datetime
import multiprocessing
import pathlib
import sys
import tempfile
import time

import numpy as np
import yaml

from cmmvib.cosim.logreader import read_log
from cmmvib.cosim.metrics import EVENT_LABELS, improvement_percent, metrics_from_log
from cmmvib.cosim.runner import run_case
from cmmvib.cosim.scenario import CaseSpec, load_scenario
from cmmvib.fmus.build import parameter_start_values
from cmmvib.ident.batch import fit_arx

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper_table2_cycles.yaml"
NOMINAL_MODE_HZ, NOMINAL_DAMPING = 15.0, 0.015
#: The paper's Table 2 improvements of J(s) [%].
PAPER_IMPROVEMENT = dict(zip(EVENT_LABELS, (81.0, 79.6, 73.5, 76.1)))

#: The fixed-model baseline's law: the one-move law of N_p = 5, R = 0.1. The tuned
#: preset's plan (N_u = N_p = 20, with the order-8 preset's R = 0.04, measured then) on
#: the fixed nominal model holds every move back (95 % speed after about 190 ms, travel
#: 15 % short at the nominal plant): a baseline that weak would flatter the adaptive
#: controller.
FIXED_MODEL_LAW = {"prediction_horizon": 5, "control_horizon": 1, "control_weight": 0.1}
#: Further noise seeds of the nominal run (the scenario's own is 1), for the spread.
SEEDS = (2, 3, 4, 5, 6)
#: The cases run with those seeds too.
SEED_CASES = ("zv", "adaptive_tuned", "adaptive_paper", "adaptive_move_memory",
              "adaptive_control_at_rest")
#: The tuned preset without the models scheduled at rest on the carriage's own direction
#: (the tuned preset until session 6; docs/controller.md, `rest_direction_lag_s`): what
#: that scheduling buys, in every condition.
MOVE_MEMORY_ONLY = {"preset": "tuned", "rest_direction_lag_s": 0.0}
#: The tuned preset controlling through the dwells too (`control_when_quiet` true, the tuned
#: preset until session 14): the sensor noise it fed back at rest.
CONTROL_AT_REST = {"preset": "tuned", "control_when_quiet": True}
#: The adaptive cases whose shortfalls against the baselines are listed.
UNDER_TEST = ("adaptive_tuned",)
#: The arm's extension in turn, one cycle each, and the seeds of those runs.
POSITIONS = (1.0, 0.0, 1.0)
POSITION_SEEDS = (1, 2, 3)
#: The tuned preset with one model memory for every arm position (before session 13).
ONE_MEMORY = {"preset": "tuned", "position_memory_step": 0.0}

CASES = [
    ("none", "none", {}),
    ("zv", "zv", {"frequency_hz": NOMINAL_MODE_HZ, "damping_ratio": NOMINAL_DAMPING}),
    ("zvd", "zvd", {"frequency_hz": NOMINAL_MODE_HZ, "damping_ratio": NOMINAL_DAMPING}),
    ("fixed_model", "fixed_model", None),  # the model comes from the nominal 'none' run
    ("adaptive_paper", "adaptive", {"preset": "paper"}),
    ("adaptive_tuned", "adaptive", {"preset": "tuned"}),
    ("adaptive_move_memory", "adaptive", MOVE_MEMORY_ONLY),
    ("adaptive_control_at_rest", "adaptive", CONTROL_AT_REST),
    ("no_supervision", "adaptive_no_supervision", {"preset": "tuned"}),
]


def conditions():
    """(name, function that edits the scenario dict) for every plant condition."""
    plant, servo = parameter_start_values("CmmPlant"), parameter_start_values("ServoLoop")

    def extension(value):
        def edit(data):
            for move in data["motion"]["moves"]:
                move["arm_extension"] = value
        return edit

    def plant_parameter(name, factor):
        def edit(data):
            data["plant"].setdefault("parameters", {})[name] = plant[name] * factor
        return edit

    def servo_gain(factor):  # the PI loop gain: both gains scaled together
        def edit(data):
            parameters = data["servo"].setdefault("parameters", {})
            parameters["proportional_gain"] = servo["proportional_gain"] * factor
            parameters["integral_gain"] = servo["integral_gain"] * factor
        return edit

    return [
        ("nominal", lambda data: None),
        ("extension 0", extension(0.0)),
        ("extension 0.5", extension(0.5)),
        ("belt stiffness -50 %", plant_parameter("belt_stiffness", 0.5)),
        ("belt stiffness +50 %", plant_parameter("belt_stiffness", 1.5)),
        ("servo gain -50 %", servo_gain(0.5)),
        ("servo gain +50 %", servo_gain(1.5)),
    ]


def _scenario_file(condition_index, cycles, directory, seed=None):
    data = yaml.safe_load(SCENARIO.read_text())
    data["motion"]["cycles"] = cycles
    if seed is not None:
        data["seed"] = seed
    conditions()[condition_index][1](data)
    path = pathlib.Path(directory) / f"condition{condition_index}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def run_one(job):
    """Run one (condition, case); return the last-cycle metrics and every cycle's J."""
    condition_index, case_name, case_type, parameters, cycles, *seed = job
    seed = seed[0] if seed else None
    with tempfile.TemporaryDirectory() as directory:
        scenario = load_scenario(_scenario_file(condition_index, cycles, directory, seed))
        start = time.perf_counter()
        result = run_case(scenario, CaseSpec(case_name, case_type, parameters), out_dir=directory)
        wall = time.perf_counter() - start
        log = read_log(result.log_path)
        metrics = metrics_from_log(log)
        fit = None
        if case_name == "none" and condition_index == 0:
            t, y = log.signal("controller.measurement")
            _, u = log.signal("controller.velocity_command")
            fit = fit_arx(y - metrics.baseline_v, u, 8)
            fit = {"a": fit.a.tolist(), "b": fit.b.tolist(), "noise_mean_v": metrics.baseline_v}
    last = {}
    for event in metrics.events:
        last[event.label] = event
    j_cycles = {label: [e.j for e in metrics.events if e.label == label] for label in EVENT_LABELS}
    return {
        "condition": condition_index, "case": case_name, "wall_s": wall, "seed": seed,
        "j": {label: last[label].j for label in EVENT_LABELS},
        "j_cycles": j_cycles,
        "peak_to_peak": {label: last[label].peak_to_peak_v for label in EVENT_LABELS},
        "residual_peak_to_peak": {label: last[label].residual_peak_to_peak_v for label in EVENT_LABELS},
        "settling": {label: last[label].settling_time_s for label in EVENT_LABELS},
        "late_rms": {label: last[label].late_rms_v for label in EVENT_LABELS},
        "noise_rms": (float(np.std(log.signal("plant.accelerometer_noise")[1]))
                      if "plant.accelerometer_noise" in log.signals else None),
        "late_deflection_um": _late_deflection(
            log, metrics, last, scenario.metrics.samples * scenario.controller_step_ns * 1e-9),
        "rise_ms": {label: (None if last[label].rise_time_s is None else 1e3 * last[label].rise_time_s)
                    for label in EVENT_LABELS if label.startswith("start")},
        "still_ms": {label: (None if last[label].speed_change_time_s is None
                             else 1e3 * last[label].speed_change_time_s)
                     for label in EVENT_LABELS if label.startswith("stop")},
        "travel_error_percent": max(abs(m.travel_error_percent) for m in metrics.moves[-2:]),
        # The rules hold for every move, not only the last cycle's.
        "worst_travel_error_percent": max(abs(m.travel_error_percent) for m in metrics.moves),
        "worst_rise_ms": {label: _worst_speed_change(metrics, label) for label in EVENT_LABELS
                          if label.startswith("start")},
        "worst_still_ms": {label: _worst_speed_change(metrics, label) for label in EVENT_LABELS
                           if label.startswith("stop")},
        "overshoot_mm": max((1e3 * m.overshoot_m for m in metrics.moves[-2:] if m.overshoot_m is not None),
                            default=None),
        "fit": fit,
    }


def _late_deflection(log, metrics, last, window_s):
    """RMS of the arm's tip deflection about its mean [um] over each last-cycle event's window
    after J(s), from the built-in plant's ``plant.tip_deflection`` (None without it)."""
    if "plant.tip_deflection" not in log.signals:
        return None
    t, deflection = log.signal("plant.tip_deflection")
    times = [e.time_s for e in metrics.events]
    out = {}
    for label, event in last.items():
        index = times.index(event.time_s)
        end = times[index + 1] if index + 1 < len(times) else t[-1] + 1.0
        part = deflection[(t >= event.time_s + window_s) & (t < end)]
        out[label] = float(1e6 * np.std(part)) if part.size else None
    return out


def run_positions(job):
    """One run of the nominal moves at each arm extension in turn, `cycles` cycles each.

    Returns
    -------
    tuple
        (case, seed, J per event, worst move's travel error [%], latest time to speed over
        the starts [ms]; inf if one never got there)
    """
    name, kind, parameters, extensions, cycles, seed = job
    data = yaml.safe_load(SCENARIO.read_text())
    motion = data["motion"]
    moves = motion["moves"]
    motion["cycles"] = 1
    motion["moves"] = [dict(move, arm_extension=extension)
                       for extension in extensions for _ in range(cycles) for move in moves]
    data["seed"] = seed
    with tempfile.TemporaryDirectory() as directory:
        path = pathlib.Path(directory) / "positions.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        result = run_case(load_scenario(path), CaseSpec(name, kind, parameters), out_dir=directory)
        metrics = metrics_from_log(read_log(result.log_path))
    rises = [e.rise_time_s for e in metrics.events if e.label.startswith("start")]
    return (name, seed, [e.j for e in metrics.events],
            max(abs(m.travel_error_percent) for m in metrics.moves),
            float("inf") if any(r is None for r in rises) else 1e3 * max(rises))


def position_summary(runs, case, seeds):
    """(J improvement [%] per event, mean over `seeds`; worst travel error [%]; latest time
    to speed [ms]) of `case` in the :func:`run_positions` results `runs`, against 'none'."""
    by = {(name, seed): rest for name, seed, *rest in runs}
    improvement = np.mean([[improvement_percent(n, j) for j, n in
                            zip(by[(case, seed)][0], by[("none", seed)][0])]
                           for seed in seeds], axis=0)
    return (improvement, max(by[(case, seed)][1] for seed in seeds),
            max(by[(case, seed)][2] for seed in seeds))


def _positions_section(runs):
    """The arm moved between measurements: every cycle's J improvement, seed means."""
    if not runs:
        return []
    order = [name for name in dict.fromkeys(name for name, *_ in runs) if name != "none"]
    zv_rise = position_summary(runs, "zv", POSITION_SEEDS)[2]
    header = " | ".join(f"cycle {k + 1}, extension {e:g}" for k, e in enumerate(POSITIONS))
    lines = ["", "## The arm moves between measurements", "",
             f"The nominal moves with the arm at extension {', then '.join(f'{e:g}' for e in POSITIONS)}, "
             "one cycle each, in one run: J(s) improvement [%] of every cycle, start(+X) / stop(+X) / "
             f"start(-X) / stop(-X), mean over the seeds {', '.join(map(str, POSITION_SEEDS))}. "
             "The baselines are tuned at extension 1. `adaptive_one_memory` is the tuned preset "
             "with one model memory for every position (`position_memory_step` 0, the tuned preset "
             "before session 13). Travel: the worst move of every run; time to speed: the latest "
             f"start of every run, against ZV's {zv_rise:.1f} ms.", "",
             f"| case | {header} | worst travel error [%] | latest time to speed [ms] |",
             "|---|" + "---|" * len(POSITIONS) + "---:|---:|"]
    for case in order:
        improvement, travel, rise = position_summary(runs, case, POSITION_SEEDS)
        cells = [" / ".join(_f(v) for v in improvement[4 * k:4 * k + 4]) for k in range(len(POSITIONS))]
        lines.append(f"| {case} | " + " | ".join(cells) + f" | {travel:.2f} | {rise:.1f} |")
    return lines


def _worst_speed_change(metrics, label):
    """The latest time to speed of a start, or to stand still of a stop, over every cycle [ms]
    (None: not reached)."""
    times = [e.speed_change_time_s for e in metrics.events if e.label == label]
    return None if any(t is None for t in times) else 1e3 * max(times)


def _f(value, digits=1):
    return "—" if value is None else f"{value:.{digits}f}"


def _constraint_marks(r, zv_c, case):
    """The honesty rules a run breaks, in any cycle: **slow** (time to speed after ZV's),
    **travel** (a move's travel more than 1 % off)."""
    marks = []
    slow = any(v is None or (z is not None and v > z + 1e-6)
               for v, z in zip(r["worst_rise_ms"].values(), zv_c["worst_rise_ms"].values()))
    if slow and case != "zv":
        marks.append("**slow**")
    if r["worst_travel_error_percent"] > 1.0:
        marks.append("**travel**")
    return marks


def _late_section(by, by_seed):
    """After the J(s) window: the accelerometer's RMS and the arm's deflection (nominal)."""
    noise = by[(0, "none")]["noise_rms"]
    lines = ["", "## After the J(s) window: the dwell and the constant-speed move", "",
             "J(s) covers the first 0.64 s after each event. From there to the next event (after a "
             "stop, the dwell in which the machine measures; after a start, the move at constant "
             "speed): the RMS of the accelerometer y [V] (`late_rms_v`, docs/metrics.md) and the "
             "RMS of the arm's tip deflection about its mean [um] (the built-in plant's "
             "`plant.tip_deflection`), start(+X) / stop(+X) / start(-X) / stop(-X), last cycle. "
             f"The sensor noise alone has an RMS of {_f(noise, 4)} V. "
             "`adaptive_control_at_rest` is the tuned preset controlling through the dwells too "
             "(`control_when_quiet` true, the tuned preset before session 14). Means over the "
             f"seeds 1, {', '.join(map(str, SEEDS))} where the case was run with them.", "",
             "| case | RMS of y [V], seed 1 | seed mean | tip deflection [um], seed 1 | seed mean |",
             "|---|---|---|---|---|"]
    for case, _, _ in CASES:
        r = by[(0, case)]
        runs = [r] + [by_seed[(seed, case)] for seed in SEEDS if (seed, case) in by_seed]
        cells = []
        for key, digits in (("late_rms", 4), ("late_deflection_um", 1)):
            if r[key] is None:
                cells += ["—", "—"]
                continue
            cells.append(" / ".join(_f(r[key][l], digits) for l in EVENT_LABELS))
            cells.append(" / ".join(_f(float(np.mean([x[key][l] for x in runs])), digits)
                                    for l in EVENT_LABELS) if len(runs) > 1 else "—")
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    return lines


def _seed_section(by, by_seed):
    """The adaptive presets' figures (and ZV's) at the nominal plant for every noise seed."""
    seeds = [None] + sorted({seed for seed, _ in by_seed})
    if len(seeds) == 1:
        return []
    lines = ["", "## Sensitivity to the noise seed (nominal plant)", "",
             "The adaptive loop is sensitive: a different noise sequence (or a different "
             "rounding in the last bits) changes which samples the detectors and the order "
             "test act on, and the last cycle's figures move with it: by a point or two for "
             "the tuned preset, by far more for the paper's, whose loop is close to "
             "instability on this plant (ZV's hardly move). Improvement of J(s), peak-to-peak "
             "and settling-time reductions [%] against no control with the same seed; seed 1 "
             "is the scenario's (the tables above).", "",
             "| case | seed | J(s) [%] | peak-to-peak [%] | settling time [%] | time to speed [ms] |",
             "|---|---|---|---|---|---|"]
    for case in SEED_CASES:
        table = []
        for seed in seeds:
            r = by[(0, case)] if seed is None else by_seed[(seed, case)]
            none = by[(0, "none")] if seed is None else by_seed[(seed, "none")]
            j = [improvement_percent(none["j"][l], r["j"][l]) for l in EVENT_LABELS]
            p = [improvement_percent(none["peak_to_peak"][l], r["peak_to_peak"][l]) for l in EVENT_LABELS]
            st = [improvement_percent(none["settling"][l], r["settling"][l]) for l in EVENT_LABELS]
            table.append((j, p, st))
            lines.append(f"| {case} | {seed or 1} | " + " / ".join(_f(x) for x in j) + " | "
                         + " / ".join(_f(x, 0) for x in p) + " | "
                         + " / ".join(_f(x, 0) for x in st) + " | "
                         + " / ".join(_f(v, 1) for v in r["rise_ms"].values()) + " |")

        def summary(pick, column, i, digits):
            values = [row[column][i] for row in table]
            return "—" if None in values else _f(pick(values), digits)
        for name, pick in (("lowest", min), ("mean", lambda v: sum(v) / len(v))):
            lines.append(f"| {case} | {name} | "
                         + " / ".join(summary(pick, 0, i, 1) for i in range(4)) + " | "
                         + " / ".join(summary(pick, 1, i, 0) for i in range(4)) + " | "
                         + " / ".join(summary(pick, 2, i, 0) for i in range(4)) + " | |")
    return lines


def write_report(results, cycles, seconds, out, positions=()):
    names = [name for name, _ in conditions()]
    by = {(r["condition"], r["case"]): r for r in results if r.get("seed") is None}
    by_seed = {(r["seed"], r["case"]): r for r in results if r.get("seed") is not None}
    lines = [
        "# Controller results: every case, every plant condition",
        "",
        f"Written by `python docs/results.py` on {datetime.date.today().isoformat()} "
        f"({len(results) + len(positions)} runs, {seconds:.0f} s on this machine). Scenario "
        f"`scenarios/paper_table2_cycles.yaml` with {cycles} cycles; every figure is from the "
        "**last cycle**, computed from the run's MCAP log (definitions: `docs/metrics.md`). "
        "Baselines tuned at the nominal plant: ZV/ZVD at 15.0 Hz, 1.5 %; `fixed_model` = "
        "ARX(8) by batch least squares on the nominal uncontrolled run, with the one-move law "
        "N_p = 5, R = 0.1 (the tuned preset's 20-move plan on that fixed model holds the moves "
        "back: `FIXED_MODEL_LAW` in the script). "
        "Presets: `docs/controller.md`.",
        "",
        "## Table 2 at the nominal position (J(s) [V²], improvement against no control)",
        "",
        "| case | " + " | ".join(EVENT_LABELS) + " |",
        "|---|" + "---:|" * len(EVENT_LABELS),
        "| paper, improvement | " + " | ".join(f"{PAPER_IMPROVEMENT[l]:.1f} %" for l in EVENT_LABELS) + " |",
    ]
    none = by[(0, "none")]
    for case, _, _ in CASES:
        r = by[(0, case)]
        cells = []
        for label in EVENT_LABELS:
            reduction = improvement_percent(none["j"][label], r["j"][label])
            cells.append(f"{r['j'][label]:.2f}" + ("" if case == "none" else f" ({_f(reduction)} %)"))
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Nominal position: vibration, settling, travel and time to speed",
        "",
        "Reductions against no control, per event of the last cycle "
        "(start(+X) / stop(+X) / start(-X) / stop(-X)). Peak-to-peak over the whole "
        "event window includes the acceleration of the move itself; the residual "
        "peak-to-peak starts once the speed change is made. Travel error: the last cycle's "
        "moves, and the worst move of the whole run (the rule holds for every move). Time to "
        "speed: 95 % of the "
        "commanded speed, start(+X) / start(-X), in the last cycle and the latest over every "
        "cycle, against the ZV shaper's; to stand still: to 5 % "
        "of it, stop(+X) / stop(-X) (not a rule of the issue). Overshoot: how far "
        "the carriage runs past the position where it then waits for the next move, the larger "
        "of the two stops (not a rule of the issue; `docs/metrics.md`).",
        "",
        "| case | peak-to-peak [%] | residual peak-to-peak [%] | settling time [%] | travel error [%] | worst move's [%] | time to speed [ms] | worst cycle's [ms] | ZV's [ms] | to stand still [ms] | overshoot [mm] |",
        "|---|---|---|---|---:|---:|---|---|---|---|---:|",
    ]
    zv = by[(0, "zv")]
    for case, _, _ in CASES:
        r = by[(0, case)]
        p2p = " / ".join(_f(improvement_percent(none["peak_to_peak"][l], r["peak_to_peak"][l]), 0) for l in EVENT_LABELS)
        res = " / ".join(_f(improvement_percent(none["residual_peak_to_peak"][l], r["residual_peak_to_peak"][l]), 0)
                         for l in EVENT_LABELS)
        settle = " / ".join(_f(improvement_percent(none["settling"][l], r["settling"][l]), 0) for l in EVENT_LABELS)
        rise = " / ".join(_f(v, 1) for v in r["rise_ms"].values())
        zv_rise = " / ".join(_f(v, 1) for v in zv["rise_ms"].values())
        still = " / ".join(_f(v, 1) for v in r["still_ms"].values())
        worst_rise = " / ".join(_f(v, 1) for v in r["worst_rise_ms"].values())
        lines.append(f"| {case} | {p2p} | {res} | {settle} | {r['travel_error_percent']:.3f} "
                     f"| {r['worst_travel_error_percent']:.3f} | {rise} | {worst_rise} | {zv_rise} "
                     f"| {still} | {_f(r['overshoot_mm'], 2)} |")
    lines += _late_section(by, by_seed)
    lines += _seed_section(by, by_seed)
    lines += ["", "## Learning over cycles (nominal; J(s) [V²] of each cycle)", ""]
    for case in ("adaptive_tuned", "adaptive_move_memory", "adaptive_paper", "no_supervision"):
        r = by[(0, case)]
        lines.append(f"**{case}**: " + "; ".join(
            f"{label} " + ", ".join(f"{j:.1f}" for j in r["j_cycles"][label]) for label in EVENT_LABELS))
        lines.append("")
    lines += [
        "## Robustness: improvement of J(s) [%] against no control in the same condition",
        "",
        "Per condition and case: the four columns (start(+X) / stop(+X) / start(-X) / "
        "stop(-X)), last cycle. Marks: **worse** = J above no control in a column; "
        "**slow** = time to speed later than behind ZV in that condition, in any cycle; "
        "**travel** = the travel of any move of the run more than 1 % off.",
        "",
        "| condition | " + " | ".join(case for case, _, _ in CASES[1:]) + " |",
        "|---|" + "---|" * (len(CASES) - 1),
    ]
    fair, unfair = [], []
    for index, name in enumerate(names):
        none_c, zv_c = by[(index, "none")], by[(index, "zv")]
        cells = []
        for case, _, _ in CASES[1:]:
            r = by[(index, case)]
            red = [improvement_percent(none_c["j"][l], r["j"][l]) for l in EVENT_LABELS]
            marks = (["**worse**"] if any(x is not None and x < 0 for x in red) else [])
            marks += _constraint_marks(r, zv_c, case)
            cells.append(" / ".join(_f(x, 0) for x in red) + (" " + " ".join(marks) if marks else ""))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
        for adaptive in UNDER_TEST:
            tested = by[(index, adaptive)]
            for rival in ("fixed_model", "zv", "zvd"):
                worse = [l for l in EVENT_LABELS if tested["j"][l] >= by[(index, rival)]["j"][l]]
                if worse and index != 0:
                    marks = _constraint_marks(by[(index, rival)], zv_c, rival)
                    line = (f"- {name}: `{adaptive}` not better than `{rival}` at {', '.join(worse)}"
                            + (f" ({rival}: {' '.join(marks)})" if marks else ""))
                    (unfair if marks else fair).append(line)
    lines += ["", "## Where the adaptive controller is not better than a baseline "
              "(plant differing from the one the baseline was tuned on)", "",
              f"For {', '.join(f'`{c}`' for c in UNDER_TEST)}.", "",
              "Against baselines that keep the travel within 1 % and reach speed no later "
              "than behind ZV, as the adaptive controller must:", ""]
    lines += fair or ["- nowhere"]
    lines += ["", "Against baselines that do not (their J is bought with a slower move or a "
              "travel error the adaptive controller is not allowed):", ""]
    lines += unfair or ["- nowhere"]
    own = [f"- {name}: `{case}` {' '.join(_constraint_marks(by[(i, case)], by[(i, 'zv')], case))}"
           for case in UNDER_TEST for i, name in enumerate(names)
           if _constraint_marks(by[(i, case)], by[(i, "zv")], case)]
    lines += ["", "Where the adaptive controller itself breaks a rule (in any cycle):", ""]
    lines += own or ["- nowhere"]
    lines += _positions_section(positions)
    lines.append("")
    pathlib.Path(out).write_text("\n".join(lines) + "\n")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--cycles", type=int, default=4)
    parser.add_argument("--out", default=str(ROOT / "docs" / "results.md"))
    args = parser.parse_args(argv)
    start = time.perf_counter()
    first = run_one((0, "none", "none", {}, args.cycles))
    fixed = dict(first["fit"], preset="tuned", **FIXED_MODEL_LAW)
    jobs = []
    for index in range(len(conditions())):
        for case, case_type, parameters in CASES:
            if index == 0 and case == "none":
                continue
            jobs.append((index, case, case_type, fixed if case == "fixed_model" else parameters,
                         args.cycles))
    for seed in SEEDS:
        jobs.append((0, "none", "none", {}, args.cycles, seed))
        for case in SEED_CASES:
            case_type, parameters = next((t, p) for name, t, p in CASES if name == case)
            jobs.append((0, case, case_type, parameters, args.cycles, seed))
    position_cases = [(name, kind, fixed if name == "fixed_model" else parameters)
                      for name, kind, parameters in CASES
                      if name not in ("adaptive_move_memory", "adaptive_control_at_rest")]
    position_cases.append(("adaptive_one_memory", "adaptive", ONE_MEMORY))
    position_jobs = [(name, kind, parameters, POSITIONS, 1, seed) for seed in POSITION_SEEDS
                     for name, kind, parameters in position_cases]
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        results = [first]
        for r in pool.imap_unordered(run_one, jobs):
            results.append(r)
            print(f"{conditions()[r['condition']][0]:22s} {r['case']:16s} {r['seed'] or '':2} "
                  + " ".join(f"{r['j'][l]:7.2f}" for l in EVENT_LABELS)
                  + f"  ({r['wall_s']:.1f} s)", flush=True)
        positions = pool.map(run_positions, position_jobs)
    write_report(results, args.cycles, time.perf_counter() - start, args.out, positions)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
