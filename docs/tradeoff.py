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
figures per variant, marking those within the time-to-speed budget. Each run takes a few
seconds; the default sweep about 3 minutes on 2 cores.
"""

import argparse
import datetime
import multiprocessing
import pathlib
import sys
import tempfile
import time

import fmpy

from cmmvib.cosim.metrics import EVENT_LABELS, improvement_percent
from cmmvib.cosim.runner import run_case
from cmmvib.cosim.scenario import CaseSpec, load_scenario
from cmmvib.fmus.build import ensure_built

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper_table2.yaml"
ZV = {"frequency_hz": 15.0, "damping_ratio": 0.015}
LAWS = {"N_p 5": {"prediction_horizon": 5, "control_horizon": 1},
        "N_p = N_u = 20": {"prediction_horizon": 20, "control_horizon": 20}}
RAMPS_S = (0.0, 0.015, 0.02, 0.03, 0.036, 0.045)
WEIGHTS = (0.05, 0.1, 0.2)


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


def run_one(job):
    label, case_type, parameters, cycles = job
    scenario = load_scenario(SCENARIO, overrides=[f"motion.cycles={cycles}"])
    with tempfile.TemporaryDirectory() as directory:
        result = run_case(scenario, CaseSpec("variant", case_type, parameters), out_dir=directory)
    last = {event.label: event for event in result.metrics.events}
    return label, {
        "j": [last[l].j for l in EVENT_LABELS],
        "ptp": [last[l].peak_to_peak_v for l in EVENT_LABELS],
        "residual": [last[l].residual_peak_to_peak_v for l in EVENT_LABELS],
        "rise_ms": [1e3 * last[l].rise_time_s if last[l].rise_time_s is not None else float("inf")
                    for l in EVENT_LABELS if l.startswith("start")],
        "travel": max(abs(m.travel_error_percent) for m in result.metrics.moves),
    }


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
    description = fmpy.read_model_description(str(ensure_built("CmmPlant")))
    sensitivity = next(float(v.start) for v in description.modelVariables
                       if v.name == "accelerometer_sensitivity")
    peak_v = sensitivity * 0.95 * speed_change / (1e-3 * budget_ms)
    return peak_v, [improvement_percent(p, peak_v) for p in none_ptp]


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
        if not isinstance(label, tuple):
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
    lines += ["", f"For scale, the rigid-body limit: a speed change that reaches 95 % within "
              f"{budget:.1f} ms accelerates by at least {peak_v:.3f} V on the accelerometer "
              f"(0.95 dv / T times the sensitivity), so no controller within the budget gets more "
              f"than about {_cells(bound)} % less peak-to-peak; the 75 % asked for is inside "
              "that limit, so the gap is this controller's, not the plant's."]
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
