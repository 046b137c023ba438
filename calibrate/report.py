"""Write what the calibration found: the calibrated scenario, figures, calibration.md and .json.

Into the output folder:

* ``<scenario>_calibrated.yaml``: the original scenario plus the found effects under
  ``effects:`` (FMU paths made absolute, so it runs from there): ``cmmvib run`` runs it;
* ``residual.png``, ``spectrum.png``, ``correlation.png``: the residual, its spectrum, its
  autocorrelation and its cross-correlation with the command, before and after (matplotlib,
  Agg backend);
* ``calibration.md``: the tables (fit per step, effects with standard errors and 99 %
  intervals, J(s) per event, whiteness, ranking of the candidates per round, unexplained);
* ``calibration.json``: the same figures, machine-readable.

:func:`summary_json` is the structure ``cmmvib calibrate --json`` prints.
"""

import copy
import json
import math
import pathlib

import numpy as np
import scipy.stats
import yaml

from cmmvib.calibrate.effects import EFFECT_TYPES
from cmmvib.cosim.errors import OutputError

__all__ = ["write_calibrated_scenario", "write_figures", "format_markdown", "details_json",
           "summary_json", "write_report"]

_Z99 = float(scipy.stats.norm.ppf(0.995))


def _clean(value):
    """JSON-able copy: numpy scalars to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def write_calibrated_scenario(result, out_dir):
    """Write the original scenario plus the found effects; return the path.

    Parameters
    ----------
    result : CalibrationResult
    out_dir : str or pathlib.Path

    Returns
    -------
    pathlib.Path
    """
    scenario = result.scenario
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    data = copy.deepcopy(scenario.data)
    for role, spec in (("plant", scenario.plant), ("servo", scenario.servo)):
        if spec.fmu is not None and isinstance(data.get(role), dict):
            data[role]["fmu"] = str(spec.fmu)
    effects = list(data.get("effects") or [])
    for effect in result.effects:
        item = {"name": effect.name, "parameters": {k: float(v) for k, v in effect.parameters.items()}}
        if effect.replaces is not None:  # a refit: in the place of the scenario's own
            index = next(i for i, e in enumerate(effects) if e.get("name") == effect.name)
            effects[index] = item
        else:
            effects.append(item)
    data["effects"] = effects
    data["name"] = f"{scenario.name}_calibrated"
    path = out_dir / f"{scenario.path.stem}_calibrated.yaml"
    header = (f"# {scenario.path.name} calibrated by 'cmmvib calibrate' against "
              f"{pathlib.Path(result.data.source).name}:\n# the original scenario plus the "
              f"effects found (docs/calibration.md).\n")
    for override in scenario.overrides:  # (--set: in the data below)
        # (on one line: a value with a line break, description=$'a\n b', left ' b' outside
        # the comment, and the calibrated scenario was malformed YAML)
        header += f"# with --set {' '.join(override.splitlines())}\n"
    for warning in result.warnings:  # (they belong with the file, not only the report)
        header += "# warning: " + warning.replace("\n", " ") + "\n"
    path.write_text(header + yaml.safe_dump(_clean(data), sort_keys=False))
    return path


#: The figures :func:`write_figures` writes.
FIGURE_NAMES = ("residual.png", "spectrum.png", "correlation.png")


def write_figures(result, out_dir):
    """Residual traces, spectra and correlations before and after; return the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = pathlib.Path(out_dir)
    first, last = result.steps[0], result.steps[-1]
    t = result.data.time_s
    label_after = "after: " + (", ".join(e.name for e in result.effects) or "no effect added")
    paths = []

    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    axes[0].plot(t, result.data.accel, lw=0.6, label="measured")
    axes[0].plot(t, first.simulated, lw=0.6, label="model before")
    axes[0].plot(t, last.simulated, lw=0.6, ls="--", label="model after")
    axes[0].set_ylabel("accelerometer [V]")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].plot(t, first.residual, lw=0.6, color="C1")
    axes[1].set_ylabel("residual before [V]")
    axes[2].plot(t, last.residual, lw=0.6, color="C2")
    axes[2].set_ylabel("residual after [V]")
    axes[2].set_xlabel("time [s]")
    axes[0].set_title(f"fit {first.fit_percent:.1f} % -> {last.fit_percent:.1f} %   ({label_after})",
                      fontsize=9)
    fig.tight_layout()
    paths.append(out_dir / "residual.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(10, 4.5))
    for step, name, color in ((first, "before", "C1"), (last, "after", "C2")):
        d = step.diagnostics
        ax.semilogy(d.frequency, d.psd, color=color, lw=0.8, label=name)
        for peak in d.peaks:
            ax.plot(peak["frequency_hz"], peak["power"], "v", color=color, ms=5)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("residual PSD [V^2/Hz]")
    ax.set_title("residual spectrum (Welch); triangles: significant peaks at 99 %", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(out_dir / "spectrum.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharey="row")
    for column, (step, name) in enumerate(((first, "before"), (last, "after"))):
        d = step.diagnostics
        band = d.whiteness["band"]
        lags = np.arange(d.autocorrelation.size)
        axes[0, column].bar(lags[1:], d.autocorrelation[1:], width=0.8)
        axes[0, column].axhline(band, color="k", ls="--", lw=0.8)
        axes[0, column].axhline(-band, color="k", ls="--", lw=0.8)
        axes[0, column].set_title(f"autocorrelation {name} (Ljung-Box p = "
                                  f"{d.whiteness['p_value']:.3g})", fontsize=9)
        axes[0, column].set_xlabel("lag [samples]")
        axes[1, column].plot(d.cross_lags, d.cross_correlation, lw=0.8)
        axes[1, column].axhline(band, color="k", ls="--", lw=0.8)
        axes[1, column].axhline(-band, color="k", ls="--", lw=0.8)
        axes[1, column].set_title(f"cross-correlation with the command {name}", fontsize=9)
        axes[1, column].set_xlabel("lag [samples] (positive: residual after command)")
    fig.tight_layout()
    paths.append(out_dir / "correlation.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths


def _interval(value, se):
    if se is None or not math.isfinite(se):
        return "-"
    return f"[{value - _Z99 * se:.6g}, {value + _Z99 * se:.6g}]"


def format_markdown(result, scenario_path, figures=()):
    """The calibration report as Markdown text."""
    data, first, last = result.data, result.steps[0], result.steps[-1]
    lines = [f"# Calibration of {result.scenario.name} against {pathlib.Path(data.source).name}",
             "",
             f"{data.time_s.size} samples at {1.0 / (data.time_s[1] - data.time_s[0]):g} Hz "
             f"({data.time_s[-1]:.2f} s); columns {data.columns}. Calibrated scenario: "
             f"`{scenario_path}`. Method and stopping rule: docs/calibration.md.",
             ""]
    if result.warnings:
        lines += ["## Warnings", ""] + [f"- **{w}**" for w in result.warnings] + [""]
    lines += ["## Fit after each step",
             "",
             "| step | model | NRMSE fit [%] | RMS residual [V] | white (Ljung-Box p) |",
             "|---:|---|---:|---:|---|"]
    for i, step in enumerate(result.steps):
        model = " + ".join(["scenario"] + [e.name + (" (refitted)" if e.replaces is not None else "")
                                           for e in result.effects[:i]])
        w = step.diagnostics.whiteness
        lines.append(f"| {i} | {model} | {step.fit_percent:.2f} | {step.rms:.5g} | "
                     f"{'yes' if w['white'] else 'no'} ({w['p_value']:.3g}) |")
    lines += ["", "## Effects found", ""]
    if not result.effects:
        lines.append("None: no candidate explains a significant part of the residual.")
    else:
        lines += ["| effect | parameter | value | standard error | 99 % interval | unit |",
                  "|---|---|---:|---:|---|---|"]
        for e in result.effects:
            kind = EFFECT_TYPES[e.name]
            for key in kind.fitted:
                se = e.standard_errors.get(key)
                lines.append(f"| {e.name} | {key} | {e.parameters[key]:.6g} | "
                             f"{se:.3g} | {_interval(e.parameters[key], se)} | {kind.units[key]} |")
            fixed = {k: v for k, v in e.parameters.items() if k not in kind.fitted}
            if fixed:
                lines.append(f"| {e.name} | (fixed) | " + ", ".join(f"{k} = {v:g}" for k, v in fixed.items())
                             + " | | | |")
        notes = [(e.name, note) for e in result.effects for note in e.notes]
        if notes:
            lines += [""] + [f"- **{name}**: {note}" for name, note in notes]
        lines += ["", "| effect | fit before [%] | fit after [%] | F | F critical |",
                  "|---|---:|---:|---:|---:|"]
        for e in result.effects:
            lines.append(f"| {e.name} | {e.fit_percent_before:.2f} | {e.fit_percent_after:.2f} | "
                         f"{e.test['f']:.4g} | {e.test['critical']:.4g} |")
    if first.j_events:
        lines += ["", "## J(s) per event [V^2], after each step", "",
                  "At the measured command's steps" + (
                      ", labelled by the scenario's motion events." if result.command_check is None
                      or result.command_check.matched else
                      ": they do not follow the scenario's motion program (see the warnings)."), "",
                  "| event | time [s] | measured | " + " | ".join(
                      f"step {i}: model | error [%]" for i in range(len(result.steps))) + " |",
                  "|---|---:|---:|" + "---:|---:|" * len(result.steps)]
        for k, event in enumerate(first.j_events):
            cells = " | ".join(f"{s.j_events[k]['j_simulated']:.4g} | {s.j_events[k]['j_error_percent']:+.1f}"
                               for s in result.steps)
            lines.append(f"| {event['label']} | {event['time_s']:.3f} | {event['j_measured']:.4g} | "
                         f"{cells} |")
    lines += ["", "## Residual diagnostics before and after", "",
              "| | before | after |", "|---|---|---|"]
    for name, get in (
            ("mean [V]", lambda d: f"{d.mean_drift['mean']:.3g} +- {d.mean_drift['mean_se']:.2g}"),
            ("drift [V/s]", lambda d: f"{d.mean_drift['drift']:.3g} +- {d.mean_drift['drift_se']:.2g}"),
            ("lags outside the 99 % band", lambda d: f"{d.whiteness['outside']} of {d.whiteness['lags']}"),
            ("cross-correlation peak", lambda d: f"{d.cross_peak['rho']:.3f} at {d.cross_peak['lag_s'] * 1e3:.1f} ms"),
            ("spectral peaks [Hz]", lambda d: ", ".join(f"{p['frequency_hz']:.2f}" for p in d.peaks[:6]) or "none"),
            *[(f"r with {k}", (lambda k: lambda d: f"{d.correlations[k]['r']:.3f} (bound {d.correlations[k]['bound']:.3f})")(k))
              for k in ("sign_velocity", "velocity", "position", "direction")]):
        lines.append(f"| {name} | {get(first.diagnostics)} | {get(last.diagnostics)} |")
    lines += ["", "## Candidates per round", "",
              "| round | candidate | explained [%] | re-simulated | F | F critical | kept | note |",
              "|---:|---|---:|---|---:|---:|---|---|"]
    for r in result.rounds:
        f = r.test.get("f")
        c = r.test.get("critical")
        lines.append(f"| {r.round} | {r.name} | {r.explained_percent:.2f} | "
                     f"{'yes' if r.resimulated else 'no'} | {'-' if f is None else f'{f:.4g}'} | "
                     f"{'-' if c is None else f'{c:.4g}'} | {'yes' if r.accepted else 'no'} | {r.note} |")
    lines += ["", "## Unexplained", ""]
    if not result.unexplained:
        lines.append("Nothing: the final residual is white, without significant peaks, "
                     "correlations, mean or drift.")
    for item in result.unexplained:
        lines.append("- " + ", ".join(f"{k}: {v:.4g}" if isinstance(v, float) else f"{k}: {v}"
                                      for k, v in item.items()))
    if figures:
        lines += ["", "## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figures]
    return "\n".join(lines) + "\n"


def summary_json(result, scenario_path):
    """The structure ``cmmvib calibrate --json`` prints (issue 8)."""
    return _clean({
        "effects": [{"name": e.name, "parameters": dict(e.parameters),
                     "fit_percent_after": e.fit_percent_after, "notes": list(e.notes)}
                    for e in result.effects],
        "fit_percent_before": result.fit_percent_before,
        "fit_percent_after": result.fit_percent_after,
        "unexplained": result.unexplained,
        "warnings": list(result.warnings),
        "calibrated_scenario": str(scenario_path),
    })


def details_json(result, scenario_path):
    """Everything in calibration.md, machine-readable."""
    return _clean({
        **summary_json(result, scenario_path),
        "effect_details": [{"name": e.name, "parameters": e.parameters,
                            "standard_errors": e.standard_errors,
                            "fit_percent_before": e.fit_percent_before,
                            "fit_percent_after": e.fit_percent_after, "test": e.test,
                            "replaces": e.replaces}
                           for e in result.effects],
        "steps": [s.summary() | {"diagnostics": s.diagnostics.to_dict()} for s in result.steps],
        "rounds": [{"round": r.round, "name": r.name, "parameters": r.parameters,
                    "standard_errors": r.standard_errors, "explained_percent": r.explained_percent,
                    "resimulated": r.resimulated, "test": r.test, "accepted": r.accepted,
                    "note": r.note} for r in result.rounds],
        "data": {"source": result.data.source, "samples": int(result.data.time_s.size),
                 "columns": result.data.columns},
    })


def write_report(result, out_dir, figures=True):
    """Write the calibrated scenario, figures, calibration.md and calibration.json.

    Without ``figures``, figures of an earlier calibration in ``out_dir`` are removed.

    Returns
    -------
    dict
        ``scenario``, ``markdown``, ``json`` and ``figures`` paths.
    """
    out_dir = pathlib.Path(out_dir)
    OutputError.make_folder(out_dir, option="--out")
    scenario_path = write_calibrated_scenario(result, out_dir)
    figure_paths = write_figures(result, out_dir) if figures else []
    if not figures:  # an earlier calibration's figures would sit beside this report
        for name in FIGURE_NAMES:
            (out_dir / name).unlink(missing_ok=True)
    md = out_dir / "calibration.md"
    md.write_text(format_markdown(result, scenario_path, figure_paths))
    js = out_dir / "calibration.json"
    js.write_text(json.dumps(details_json(result, scenario_path), indent=2) + "\n")
    return {"scenario": scenario_path, "markdown": md, "json": js, "figures": figure_paths}
