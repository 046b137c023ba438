"""The numbers of a report equal j_table.json and an independent numpy computation on the log."""

import json

import numpy as np
import pytest
from support.report_logs import ZV, cell_values, parse_page, run_short

from cmmvib.cosim.logreader import read_log
from cmmvib.report import build_report, write_report

LABELS = ("start(+X)", "stop(+X)", "start(-X)", "stop(-X)")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("numbers")
    result = run_short(folder, "  - {name: none, type: none}\n" + ZV)
    table = json.loads(result.table_json.read_text())
    logs = [c.log_path for c in result.cases]
    page = write_report(build_report(logs), folder / "report.html")
    return folder, logs, table, parse_page(page)


def independent_metrics(path):
    """J, peak-to-peak, settling, the RMS after the J window, time to speed per event and
    travel per move, from the raw logged signals with numpy only (the definitions of
    docs/metrics.md)."""
    log = read_log(path)
    run = log.metadata["cmmvib.run"]
    events = run["motion_events"]
    t, y = log.signals["controller.measurement"]
    y = y - y[t < events[0]["time_s"] - 1e-12].mean()
    vt, v = log.signals["plant.carriage_velocity"]
    pt, p = log.signals["plant.carriage_position"]
    out = []
    for i, event in enumerate(events):
        t0 = event["time_s"]
        t1 = events[i + 1]["time_s"] if i + 1 < len(events) else np.inf
        first = np.flatnonzero(t >= t0 - 1e-9)[0]
        j = float(np.sum(y[first:first + 256] ** 2))
        segment = (t >= t0 - 1e-9) & (t < t1 - 1e-9)
        ys, ts = y[segment], t[segment]
        loud = np.flatnonzero(np.abs(ys) >= 0.1)
        settling = None if loud.size and loud[-1] == ys.size - 1 else (
            0.0 if not loud.size else ts[loud[-1] + 1] - t0)
        rise = None
        if event["kind"] == "start":
            fine = (vt >= t0 - 1e-9) & (vt < t1 - 1e-9)
            fast = np.flatnonzero(event["direction"] * v[fine] >= 0.95 * abs(event["commanded_speed_m_per_s"]))
            rise = vt[fine][fast[0]] - t0 if fast.size else None
        late = ys[256:]
        out.append({"label": event["label"], "j": j, "p2p": ys.max() - ys.min(),
                    "settling": settling, "rise": rise,
                    "late": float(np.sqrt(np.mean(late ** 2))) if late.size else None})
    starts = [e["time_s"] for e in events if e["kind"] == "start"] + [pt[-1]]
    travel = [np.interp(b, pt, p) - np.interp(a, pt, p) for a, b in zip(starts[:-1], starts[1:])]
    return out, travel


def _table_case(table, name):
    return next(c for c in table["cases"] if c["name"] == name)


@pytest.mark.parametrize("case", ["none", "zv"])
def test_event_numbers_equal_j_table_and_the_independent_computation(runs, case):
    _, logs, table, page = runs
    reference = _table_case(table, case)
    mine, _ = independent_metrics(next(p for p in logs if p.stem == case))
    for metric, key, independent in (("peak_to_peak_v", "peak_to_peak_v", "p2p"),
                                     ("settling_time_s", "settling_time_s", "settling"),
                                     ("late_rms_v", "late_rms_v", "late"),
                                     ("rise_time_s", "rise_time_s", "rise")):
        shown = {k[2]: v for k, v in cell_values(page, metric).items() if k[0] == case}
        expected_events = [i for i, e in enumerate(reference["events"])
                           if metric != "rise_time_s" or e["label"].startswith("start")]
        assert sorted(shown) == expected_events
        for index in expected_events:
            assert shown[index] == reference["events"][index][key], (metric, index)
            if mine[index][independent] is None:
                assert shown[index] is None
            else:
                assert shown[index] == pytest.approx(mine[index][independent], rel=1e-9, abs=1e-12)
    assert [e["label"] for e in mine] == list(LABELS)


def test_every_per_event_cell_equals_its_j_table_entry(runs):
    # Whatever per-event metrics the runner's table has, the page shows the same values.
    _, _, table, page = runs
    checked = 0
    for attrs in page.cells:
        if "data-event" not in attrs or attrs["data-metric"].startswith("travel"):
            continue
        event = _table_case(table, attrs["data-run"])["events"][int(attrs["data-event"])]
        assert event["label"] == attrs["data-label"]
        expected = event[attrs["data-metric"]]
        assert (float(attrs["data-value"]) if "data-value" in attrs else None) == expected
        checked += 1
    assert checked >= 2 * (4 + 4 + 4 + 2)  # peak-to-peak, settling, late RMS, time to speed


@pytest.mark.parametrize("case", ["none", "zv"])
def test_j_and_improvement_equal_j_table_and_the_independent_computation(runs, case):
    _, logs, table, page = runs
    j_shown = {k[1]: v for k, v in cell_values(page, "j").items() if k[0] == case}
    improvement_shown = {k[1]: v for k, v in cell_values(page, "improvement").items() if k[0] == case}
    mine = {e["label"]: e["j"] for e in independent_metrics(next(p for p in logs if p.stem == case))[0]}
    base = {e["label"]: e["j"] for e in independent_metrics(next(p for p in logs if p.stem == "none"))[0]}
    for label in LABELS:
        assert j_shown[label] == _table_case(table, case)["j"][label]
        assert j_shown[label] == pytest.approx(mine[label], rel=1e-12)
        expected = 100 * (base[label] - mine[label]) / base[label]
        assert improvement_shown[label] == pytest.approx(expected, rel=1e-9, abs=1e-9)
        if case != "none":
            assert improvement_shown[label] == pytest.approx(table["improvement_percent"][case][label],
                                                             rel=1e-12)
    if case == "zv":  # the shaper tuned at the dominant mode does reduce every column
        assert all(improvement_shown[label] > 30 for label in LABELS), improvement_shown


def test_travel_equals_j_table_and_the_independent_computation(runs):
    _, logs, table, page = runs
    for case in ("none", "zv"):
        shown = {k[2]: v for k, v in cell_values(page, "travel_m").items() if k[0] == case}
        _, travel = independent_metrics(next(p for p in logs if p.stem == case))
        reference = _table_case(table, case)["moves"]
        assert sorted(shown) == [0, 1]
        for m in (0, 1):
            assert shown[m] == reference[m]["travel_m"]
            assert shown[m] == pytest.approx(travel[m], rel=1e-12)
            assert abs(shown[m]) == pytest.approx(0.1, rel=0.01)  # 0.05 m/s/V x 2 V x 1 s


def test_baseline_option_changes_the_reference_of_the_improvement(runs):
    folder, logs, _, _ = runs
    page = parse_page(write_report(build_report(logs, baseline="zv"), folder / "zv_base.html"))
    improvement = cell_values(page, "improvement")
    zv = {e["label"]: e["j"] for e in independent_metrics(logs[1])[0]}
    none = {e["label"]: e["j"] for e in independent_metrics(logs[0])[0]}
    for label in LABELS:
        assert improvement[("zv", label, None)] == 0.0
        assert improvement[("none", label, None)] == pytest.approx(100 * (zv[label] - none[label]) / zv[label],
                                                                   rel=1e-9)
        assert improvement[("none", label, None)] < 0  # no control is worse than the shaper


def test_markdown_has_the_same_tables_and_every_png_beside_it(runs):
    from matplotlib.image import imread

    folder, logs, table, _ = runs
    report = build_report(logs)
    path = write_report(report, folder / "md" / "report.md", "md")
    text = path.read_text()
    for case in ("none", "zv"):
        j = _table_case(table, case)["j"]
        row = next(line for line in text.splitlines() if line.startswith(f"| {case} | ")
                   and "V²" not in line and f"{j['start(+X)']:.3g}" in line)
        assert all((f"{j[label]:.3g}" if j[label] < 100 else f"{j[label]:.1f}") in row for label in LABELS)
    links = [line for line in text.splitlines() if line.startswith("![")]
    assert len(links) == len(report.figures) >= 4
    for figure in report.figures:
        png = folder / "md" / "report.md_files" / f"{figure.id}.png"
        assert f"(report.md_files/{figure.id}.png)" in text
        assert imread(png).shape[0] > 100


def test_several_cycles_give_one_row_per_cycle_and_the_last_cycles_j(tmp_path):
    from support.report_logs import SHORT

    result = run_short(tmp_path, "  - {name: none, type: none}\n",
                       SHORT.replace("motion:\n", "motion:\n  cycles: 2\n"))
    table = json.loads(result.table_json.read_text())
    page = parse_page(write_report(build_report([result.cases[0].log_path]), tmp_path / "r.html"))
    mine, _ = independent_metrics(result.cases[0].log_path)
    assert [e["label"] for e in mine] == list(LABELS) * 2
    j = cell_values(page, "j")
    p2p = cell_values(page, "peak_to_peak_v")
    for k, label in enumerate(LABELS):
        # the headline J(s) is the last cycle's, as cmmvib run's table; every cycle's below it
        assert j[("none", label, None)] == table["cases"][0]["j_last_cycle"][label]
        assert j[("none", label, None)] == pytest.approx(mine[k + 4]["j"], rel=1e-12)
        assert j[("none", label, k)] == pytest.approx(mine[k]["j"], rel=1e-12)
        assert j[("none", label, k + 4)] == pytest.approx(mine[k + 4]["j"], rel=1e-12)
        assert mine[k]["j"] != mine[k + 4]["j"]  # (the noise differs: the two cycles can be told apart)
        assert p2p[("none", label, k)] == pytest.approx(mine[k]["p2p"], rel=1e-12)
        assert p2p[("none", label, k + 4)] == pytest.approx(mine[k + 4]["p2p"], rel=1e-12)
    text = (tmp_path / "r.html").read_text()
    assert "<th>cycle</th>" in text
