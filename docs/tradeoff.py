"""Peak-to-peak against time to speed: the trade-off of the adaptive controller, measured.

Usage::

    python docs/tradeoff.py [--cycles 3] [--jobs 2] [--out docs/tradeoff.md]

The issue asks for 75 % less peak-to-peak vibration on ``scenarios/paper_table2.yaml``
*and* the carriage at 95 % of its speed no later than behind the ZV shaper. The
peak-to-peak of an event window holds the rigid-body acceleration of the speed change
itself, which only a slower speed change lowers. This script sweeps the controller's
knobs that move along that trade-off (the reference ramp ``reference_ramp_s``, the
weight R, the law: the paper's one-move law with N_p 5 or a 20-move law), runs each
variant of the tuned preset at the nominal position, and writes the last cycle's
figures per variant, marking those within the time-to-speed budget. A second sweep, of
the tuned preset's ``travel_weight``, gives the overshoot at the stops against J. Each run
takes a few seconds; the default sweep about 3 minutes on 2 cores.
"""

import argparse
import datetime
import multiprocessing
import pathlib
import sys
import tempfile
import time

import numpy as np

from cmmvib.calibrate.replay import step_responses
from cmmvib.controller.limits import least_energy, least_peak_to_peak
from cmmvib.controller.settings import TUNED
from cmmvib.cosim.logreader import read_log
from cmmvib.cosim.metrics import EVENT_LABELS, improvement_percent
from cmmvib.cosim.runner import run_case
from cmmvib.cosim.scenario import CaseSpec, load_scenario
from cmmvib.fmus.build import parameter_start_values

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper_table2.yaml"
ZV = {"frequency_hz": 15.0, "damping_ratio": 0.015}
LAWS = {"N_p 5": {"prediction_horizon": 5, "control_horizon": 1},
        "N_p = N_u = 20": {"prediction_horizon": 20, "control_horizon": 20}}
RAMPS_S = (0.0, 0.015, 0.02, 0.03, 0.036, 0.045)
#: R values swept; the tuned preset's own is always among them.
WEIGHTS = tuple(sorted({TUNED.control_weight, 0.04, 0.05, 0.1, 0.2}))
#: Travel weights q of the tuned preset (its own is 0): overshoot at the stops against J.
TRAVEL_WEIGHTS = (0.0, 0.1, 0.3, 1.0, 3.0)


def variants():
    """(label, case type, parameters) of every run, the baselines first."""
    yield "none", "none", {}
    yield "zv", "zv", dict(ZV)
    for law, law_parameters in LAWS.items():
        for ramp in RAMPS_S:
            for weight in WEIGHTS:
                yield ((law, ramp, weight), "adaptive",
                       dict(preset="tuned", reference_ramp_s=ramp, control_weight=weight,
                            **law_parameters))
    for travel_weight in TRAVEL_WEIGHTS:
        yield (("travel weight", travel_weight), "adaptive",
               dict(preset="tuned", travel_weight=travel_weight))


def run_one(job):
    label, case_type, parameters, cycles = job
    scenario = load_scenario(SCENARIO, overrides=[f"motion.cycles={cycles}"])
    with tempfile.TemporaryDirectory() as directory:
        result = run_case(scenario, CaseSpec("variant", case_type, parameters), out_dir=directory)
        overdrive = start_overdrive(read_log(result.log_path))
    last = {event.label: event for event in result.metrics.events}
    return label, {
        "j": [last[l].j for l in EVENT_LABELS],
        "ptp": [last[l].peak_to_peak_v for l in EVENT_LABELS],
        "residual": [last[l].residual_peak_to_peak_v for l in EVENT_LABELS],
        "rise_ms": [1e3 * last[l].rise_time_s if last[l].rise_time_s is not None else float("inf")
                    for l in EVENT_LABELS if l.startswith("start")],
        "travel": max(abs(m.travel_error_percent) for m in result.metrics.moves),
        "still_ms": [1e3 * last[l].speed_change_time_s if last[l].speed_change_time_s is not None
                     else float("inf") for l in EVENT_LABELS if l.startswith("stop")],
        "overshoot_mm": max(1e3 * m.overshoot_m for m in result.metrics.moves[-2:]
                            if m.overshoot_m is not None),
        "overdrive": overdrive,
    }


def start_overdrive(log):
    """Largest velocity command beyond the step over the start windows, in units of the step.

    Window: from each start event to the next event; 0 if the command never passes the
    new reference level.
    """
    t, command = log.signal("controller.velocity_command")
    _, reference = log.signal("motion.reference_command")
    events = log.metadata["cmmvib.run"]["motion_events"]
    largest = 0.0
    for i, event in enumerate(events):
        if event["kind"] != "start":
            continue
        end = events[i + 1]["time_s"] if i + 1 < len(events) else np.inf
        window = (t >= event["time_s"] - 1e-9) & (t < end - 1e-9)
        step = reference[window][0] - reference[t < event["time_s"] - 1e-9][-1]
        largest = max(largest, float(np.max((command[window] - reference[window]) / step)))
    return largest


def _reductions(none, values):
    return [improvement_percent(a, b) if b is not None else None for a, b in zip(none, values)]


def _cells(values):
    return " / ".join("—" if v is None else f"{v:.0f}" for v in values)


def rigid_body_bound(none_ptp, budget_ms):
    """Largest peak-to-peak reduction per column a speed change within the budget allows.

    To reach 95 % of the speed change dv within T, the acceleration must average
    0.95 dv / T over [0, T], so its peak is at least that; the accelerometer shows it
    times its sensitivity (the anti-alias filter, ignored here, smooths it a little).
    """
    scenario = load_scenario(SCENARIO)
    move = scenario.motion.moves[0]
    speed_change = move.command_v * scenario.motion.speed_per_volt
    sensitivity = parameter_start_values("CmmPlant")["accelerometer_sensitivity"]
    peak_v = sensitivity * 0.95 * speed_change / (1e-3 * budget_ms)
    return peak_v, [improvement_percent(p, peak_v) for p in none_ptp]


#: The bound keeps the servo current within this fraction of its limit (where the
#: replay of the optimum agrees with the programme to 0.15 %; tests/test_controller_limits.py).
CURRENT_MARGIN = 0.97


def bound_rules(guard_samples):
    """(label, keyword arguments of ``least_peak_to_peak``) of each set of rules compared.

    The first is the bound itself (the time-to-speed rule on the carriage speed); the
    others add the rules a controller that does not see the carriage speed keeps
    instead: its command within the step, the tuned preset's guard on the command.
    """
    guard = dict(guard_samples=guard_samples, guard_fraction=TUNED.speed_guard_fraction)
    return (("the speed rule only (the bound)", {}),
            ("and the command within the step", dict(command_range=(0.0, 1.0))),
            ("and the tuned guard on the command", guard),
            ("and both", dict(guard, command_range=(0.0, 1.0))))


def plant_bound(budget_ms, samples=256):
    """Least peak-to-peak per column for any command within the budget (an LP).

    The unit step responses of the accelerometer, carriage velocity and servo current
    come from a noise-free replay of the move's step through the servo and plant, with
    the plant starting in the move's direction (``calibrate.replay.step_responses``); a
    stop is the same response with the opposite sign, from the running current.
    ``controller/limits.py`` has the programme and why it is a lower bound.

    Returns
    -------
    tuple
        (uncontrolled peak-to-peak per column [V], {rules label: LeastPeakToPeak or
        None (no command keeps those rules) per column} in the order of
        :func:`bound_rules`, LeastEnergy per column: the J-minimising command under the
        tuned guard)
    """
    current_limit = parameter_start_values("ServoLoop")["current_limit"]
    none_ptp, optima, energy = [], {}, []
    for move in load_scenario(SCENARIO).motion.moves:
        scenario = load_scenario(SCENARIO, overrides=[
            f"plant.parameters.initial_direction={float(move.direction)}"])
        budget = int(np.ceil(budget_ms * 1e-3 / (scenario.controller_step_ns * 1e-9)))
        signed = move.direction * move.command_v
        responses = step_responses(scenario, signed, samples)
        current = responses.fine["servo.motor_current"]
        running = responses.final["servo.motor_current"]
        guard = round(TUNED.speed_guard_s / (scenario.controller_step_ns * 1e-9))
        for before, after, base in ((0.0, signed, 0.0), (signed, 0.0, running)):
            none_ptp.append(float(np.ptp(responses.accel * (after - before))))
            for label, rules in bound_rules(guard):
                try:
                    optimum = least_peak_to_peak(
                        responses.accel, responses.speed_fraction, current, before_v=before,
                        after_v=after, budget_samples=budget,
                        command_limit_v=scenario.dac_range_v,
                        current_limit_a=CURRENT_MARGIN * current_limit, base_current_a=base,
                        current_substeps=current.size // samples, **rules)
                except RuntimeError:  # infeasible under these rules
                    optimum = None
                optima.setdefault(label, []).append(optimum)
            energy.append(least_energy(
                responses.accel, responses.speed_fraction, before_v=before, after_v=after,
                guard_samples=guard, guard_fraction=TUNED.speed_guard_fraction,
                weight=TUNED.control_weight))
    return none_ptp, optima, energy


def write(results, cycles, seconds, out):
    none, zv = results["none"], results["zv"]
    budget = max(zv["rise_ms"])
    peak_v, bound = rigid_body_bound(none["ptp"], budget)
    lines = [
        "# Peak-to-peak against time to speed (the adaptive controller's trade-off)",
        "",
        f"Written by `python docs/tradeoff.py` on {datetime.date.today().isoformat()} "
        f"({len(results)} runs, {seconds:.0f} s). `scenarios/paper_table2.yaml`, nominal plant, "
        f"{cycles} cycles, last cycle; variants of the `tuned` preset "
        "(docs/controller.md). Columns start(+X) / stop(+X) / start(-X) / stop(-X); "
        "reductions in % against no control. Time to speed: 95 % of the commanded speed at "
        f"start(+X) / start(-X); budget = behind the ZV shaper, {budget:.1f} ms. "
        "**in budget** marks variants that reach speed no later than that.",
        "",
        "| law | ramp [ms] | R | J(s) [%] | peak-to-peak [%] | residual peak-to-peak [%] | "
        "time to speed [ms] | travel error [%] | |",
        "|---|---:|---:|---|---|---|---|---:|---|",
        f"| ZV shaper | — | — | {_cells(_reductions(none['j'], zv['j']))} | "
        f"{_cells(_reductions(none['ptp'], zv['ptp']))} | "
        f"{_cells(_reductions(none['ptp'], zv['residual']))} | "
        f"{_cells(zv['rise_ms'])} | {zv['travel']:.3f} | |",
    ]
    best, reaching = None, []
    for label, r in results.items():
        if not isinstance(label, tuple) or len(label) != 3:
            continue
        law, ramp, weight = label
        ptp = _reductions(none["ptp"], r["ptp"])
        in_budget = max(r["rise_ms"]) <= budget and r["travel"] <= 1.0
        lines.append(
            f"| {law} | {1e3 * ramp:.0f} | {weight:g} | {_cells(_reductions(none['j'], r['j']))} | "
            f"{_cells(ptp)} | {_cells(_reductions(none['ptp'], r['residual']))} | "
            f"{_cells(r['rise_ms'])} | {r['travel']:.3f} | {'**in budget**' if in_budget else ''} |")
        if in_budget and (best is None or min(ptp) > best[0]):
            best = (min(ptp), label, ptp)
        if min(ptp) >= 75.0:
            reaching.append(max(r["rise_ms"]))
    lines += ["", "## Reading", ""]
    if best is None:
        lines.append("No variant reaches speed within the budget.")
    else:
        worst, (law, ramp, weight), ptp = best
        lines.append(
            f"Best worst-column peak-to-peak reduction within the time-to-speed budget: "
            f"{worst:.0f} % ({law}, ramp {1e3 * ramp:.0f} ms, R {weight:g}: {_cells(ptp)} %); "
            "the issue asks for 75 %. "
            + (f"{len(reaching)} variants reach 75 % in all four columns; they reach speed after "
               f"{min(reaching):.0f}-{max(reaching):.0f} ms (worse of the two starts), later than "
               "behind ZV. " if reaching else "No variant reaches 75 % in all four columns. ")
            + "The peak-to-peak of the event window is mostly the acceleration of the speed "
            "change, which only a slower change lowers.")
    lines += ["", "## Overshoot at the stops against J (`travel_weight` q)", "",
              "The tuned preset with its cost also counting q times the squared washout state "
              "(the travel the correction holds back; docs/controller.md, \"The overshoot at the "
              "stops\"). Overshoot: how far the carriage runs past where it then waits, the larger "
              "of the last two stops; to stand still: to 5 % of the speed, stop(+X) / stop(-X). "
              f"Without control: {none['overshoot_mm']:.2f} mm, behind ZV: {zv['overshoot_mm']:.2f} mm.",
              "",
              "| q | J(s) [%] | peak-to-peak [%] | time to speed [ms] | to stand still [ms] | "
              "overshoot [mm] | travel error [%] |",
              "|---:|---|---|---|---|---:|---:|"]
    for label, r in results.items():
        if isinstance(label, tuple) and label[0] == "travel weight":
            lines.append(f"| {label[1]:g} | {_cells(_reductions(none['j'], r['j']))} | "
                         f"{_cells(_reductions(none['ptp'], r['ptp']))} | {_cells(r['rise_ms'])} | "
                         f"{_cells(r['still_ms'])} | {r['overshoot_mm']:.2f} | {r['travel']:.3f} |")
    none_lp, optima, energy = plant_bound(budget)
    step_ms = load_scenario(SCENARIO).controller_step_ns * 1e-6
    energy_ptp = [improvement_percent(a, o.peak_to_peak) for a, o in zip(none_lp, energy)]
    energy_rise = []
    for o in energy:
        below = np.flatnonzero(o.speed_fraction < 0.95)
        energy_rise.append(step_ms * (below[-1] + 1 if below.size else 0))
    labels = list(optima)
    least = [o.peak_to_peak for o in optima[labels[0]]]
    commands = [float(np.abs(o.command_v).max()) for o in optima[labels[0]]]
    currents = [float(np.abs(o.current_a).max()) for o in optima[labels[0]]]
    lp_bound = [improvement_percent(a, b) for a, b in zip(none_lp, least)]
    ladder = {label: [None if o is None else improvement_percent(a, o.peak_to_peak)
                      for a, o in zip(none_lp, row)] for label, row in optima.items()}
    starts = [i for i, label in enumerate(EVENT_LABELS) if label.startswith("start")]
    guarded, both = ([ladder[labels[k]][i] for i in starts] for k in (2, 3))
    tuned_overdrive = results[("N_p = N_u = 20", 0.0, TUNED.control_weight)]["overdrive"]
    lines += ["", "## What the plant allows", "",
              f"* Rigid-body limit: a speed change that reaches 95 % within {budget:.1f} ms "
              f"accelerates by at least {peak_v:.3f} V on the accelerometer (0.95 dv / T times "
              f"the sensitivity): at most about {_cells(bound)} % less peak-to-peak.",
              f"* With the servo, belt and arm (`controller/limits.py`, a linear programme on the "
              "noise-free plant's step responses; every command value of the 256-sample window "
              f"free and known in advance, the servo current within {100 * CURRENT_MARGIN:.0f} % of its "
              "limit, the carriage not reversing, the speed change at "
              "95 % from the budget on): the "
              f"least peak-to-peak is {' / '.join(f'{v:.3f}' for v in least)} V, "
              f"{_cells(lp_bound)} % less than without control (commands up to "
              f"{max(commands):.1f} V, servo current up to {max(currents):.1f} A).",
              "",
              "The same programme with rules added, to see what each costs: the command within "
              "the step (never beyond the new level, never against the step), and the guard "
              "the tuned preset keeps because it does not see the carriage speed: the "
              "time-to-speed rule kept on the command (from "
              f"{1e3 * TUNED.speed_guard_s:.0f} ms on at most "
              f"{100 * TUNED.speed_guard_fraction:.0f} % of the step withheld). — : no command "
              "keeps those rules and stops the carriage without turning it (the servo "
              "overshoots the speed it is sent; once the carriage turns, its direction-dependent "
              "modes switch and the linear programme no longer bounds anything).",
              "",
              "| rules | least peak-to-peak, reduction [%] | largest command [V] |",
              "|---|---|---:|"]
    for label, row in optima.items():
        largest = max((float(np.abs(o.command_v).max()) for o in row if o is not None),
                      default=float("nan"))
        lines.append(f"| {label} | {_cells(ladder[label])} | {largest:.1f} |")
    lines += ["",
              "So 75 % within the budget is possible on this plant, for a controller that knows "
              "the plant exactly, plans each whole speed change and sees the carriage speed. "
              "One that keeps its rule on the command, knowing the plant exactly, still has "
              f"{_cells(guarded)} % at the starts, by overdriving the step (within the step "
              f"{_cells(both)} %; the tuned preset's law does overdrive, by up to "
              f"{100 * tuned_overdrive:.0f} % of the step beyond it at a start), but "
              "at the stops it cannot keep the carriage from turning. The gap to the variants "
              "above is then the controller's cost (below) and model (docs/controller.md lists "
              "what was tried).",
              "",
              "* What minimising an energy buys (`controller/limits.py`, `least_energy`): the "
              "command that minimises the sum of squared accelerometer samples plus R times the "
              "squared correction over the whole window, on the same exact responses, under the "
              f"tuned preset's guard (from {1e3 * TUNED.speed_guard_s:.0f} ms on at most "
              f"{100 * TUNED.speed_guard_fraction:.0f} % of the step withheld, R "
              f"{TUNED.control_weight:g}): {_cells(energy_ptp)} % less peak-to-peak, at speed "
              f"after {_cells(energy_rise)} ms (controller samples). It is close to the adaptive "
              "controller's cost with a perfect model and an unlimited horizon (relaxed: R on the "
              "correction sent rather than the law's output, and no condition that the held-back "
              "travel returns), so a J-minimising law gets at most about "
              f"{max(energy_ptp):.0f} % even then: J weighs the long ringing, the peak-to-peak "
              "the one largest swing."]
    out.write_text("\n".join(lines) + "\n")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=pathlib.Path, default=ROOT / "docs" / "tradeoff.md")
    args = parser.parse_args(argv)
    jobs = [(label, case_type, parameters, args.cycles)
            for label, case_type, parameters in variants()]
    start = time.perf_counter()
    results = {}
    with multiprocessing.Pool(args.jobs) as pool:
        for done, (label, result) in enumerate(pool.imap(run_one, jobs), 1):
            results[label] = result
            print(f"[{done}/{len(jobs)}] {label}", file=sys.stderr, flush=True)
    write(results, args.cycles, time.perf_counter() - start, args.out)
    print(args.out)


if __name__ == "__main__":
    main()
