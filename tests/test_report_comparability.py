"""Runs whose numbers cannot be compared with the baseline's: no improvement, or a note."""

import html

import pytest
from support.report_logs import SHORT, ZV, cell_values, parse_page, run_short

from cmmvib.report import build_report, write_report

LABELS = ("start(+X)", "stop(+X)", "start(-X)", "stop(-X)")


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    folder = tmp_path_factory.mktemp("comparability")
    return folder, run_short(folder / "none", "  - {name: none, type: none}\n").cases[0].log_path


@pytest.mark.parametrize("change, said", [
    ("metrics: {samples: 128}\n", "its J(s) is over 128 samples at 400 Hz"),
    ("timing: {initial_rest: 0.5, controller_step: 0.00125}\n", "its J(s) is over 256 samples at 800 Hz"),
    ("metrics: {baseline: none}\n", "metrics.baseline none, the baseline's (none) over 256 samples at "
                                    "400 Hz, metrics.baseline initial_rest"),
])
def test_a_j_of_another_window_or_rate_gets_no_improvement(baseline, change, said):
    # J(s) over 128 samples, or over 256 samples at 800 Hz (0.32 s instead of 0.64 s), is
    # not the baseline's quantity: the shaper's "improvement" was shown as 61-81 %.
    folder, none_log = baseline
    text = SHORT.replace("timing: {initial_rest: 0.5}\n", "") + change
    if "timing" not in change:
        text += "timing: {initial_rest: 0.5}\n"
    tag = str(abs(hash(change)))
    shaped = run_short(folder / tag, ZV, text).cases[0].log_path
    report = build_report([none_log, shaped])
    page = parse_page(write_report(report, folder / f"{tag}.html"))
    improvement = cell_values(page, "improvement")
    assert all(improvement[("zv", label, None)] is None for label in LABELS)
    assert all(improvement[("none", label, None)] == 0.0 for label in LABELS)
    assert all(cell_values(page, "j")[("zv", label, None)] > 0 for label in LABELS)  # J itself stays
    assert any(said in n and "no improvement is shown" in n for n in report.runs[1].notes)
    assert said in html.unescape((folder / f"{tag}.html").read_text())


def test_the_same_j_definition_keeps_the_improvement(baseline):
    folder, none_log = baseline
    shaped = run_short(folder / "same", ZV).cases[0].log_path
    report = build_report([none_log, shaped])
    assert report.runs[1].improvement_refused == ""
    assert not any("J(s) is over" in n for n in report.runs[1].notes)


def test_moves_at_another_speed_are_another_motion_program(baseline):
    # Half the commanded speed at the same times: the uncontrolled run showed +75 %
    # "improvement" in every column against the uncontrolled baseline, without a word.
    folder, none_log = baseline
    slow = run_short(folder / "slow", "  - {name: slow, type: none}\n",
                     SHORT.replace("command: 2.0", "command: 1.0")).cases[0].log_path
    report = build_report([none_log, slow])
    assert any("its motion program (scenario 'short') is not the baseline's" in n
               for n in report.runs[1].notes), report.runs[1].notes
    same = run_short(folder / "same_moves", "  - {name: other, type: none}\n").cases[0].log_path
    assert not any("motion program" in n for n in build_report([none_log, same]).runs[1].notes)


def test_the_move_time_title_says_the_runs_speed_fraction(baseline):
    # metrics.speed_fraction: 0.9 measures the time to 90 % of the speed; the table's title
    # said 95 % whatever the runs used.
    folder, none_log = baseline
    ninety = run_short(folder / "ninety", "  - {name: ninety, type: none}\n",
                       SHORT + "metrics: {speed_fraction: 0.9}\n").cases[0].log_path
    from cmmvib.report.runs import load_runs
    from cmmvib.report.tables import all_tables

    titles = {t.id: t.title for t in all_tables(load_runs([ninety]), 0)}
    assert titles["move-time"] == "Move time: time to 90 % of the commanded speed [s]"
    titles = {t.id: t.title for t in all_tables(load_runs([none_log, ninety]), 0)}
    assert titles["move-time"] == "Move time: time to 90/95 % of the commanded speed [s]"
