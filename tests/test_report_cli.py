"""``cmmvib report`` and ``cmmvib compare`` through click's CliRunner and the installed script."""

import html
import json
import pathlib
import shutil
import subprocess

import pytest
from click.testing import CliRunner
from support.report_logs import SHORT, ZV, cell_values, parse_page, run_short, write_scenario

from cmmvib.cli.main import cli


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli")
    result = run_short(folder, "  - {name: none, type: none}\n" + ZV)
    return folder, result


def test_report_command_writes_the_page_and_names_the_baseline(runs):
    folder, result = runs
    out = folder / "r.html"
    done = CliRunner().invoke(cli, ["report", *(str(c.log_path) for c in result.cases), "-o", str(out),
                                    "--baseline", "zv"])
    assert done.exit_code == 0, done.output
    assert f"report of 2 run(s), baseline zv: {out} (4 figures;" in done.output
    page = parse_page(out)
    assert len(page.images) == 4
    assert cell_values(page, "improvement")[("zv", "start(+X)", None)] == 0.0


def test_report_of_a_folder_in_markdown(runs):
    folder, result = runs
    out = folder / "md" / "report.md"
    done = CliRunner().invoke(cli, ["report", str(result.cases[0].log_path.parent), "-o", str(out),
                                    "--format", "md"])
    assert done.exit_code == 0, done.output
    text = out.read_text()
    assert "| none | " in text and "| zv | " in text
    assert sorted(p.name for p in (folder / "md" / "report.md_files").iterdir()) == [
        "spectrum-1.png", "timeline-1.png", "timeline-2.png", "vibration-1.png"]


def test_the_report_format_follows_the_file_name(runs, tmp_path):
    """``-o report.md`` writes Markdown without ``--format md``; a suffix that names no
    format, or another one than ``--format``, is refused before anything is read or run."""
    folder, result = runs
    log = str(result.cases[0].log_path)
    done = CliRunner().invoke(cli, ["report", log, "-o", str(tmp_path / "page.md")])
    assert done.exit_code == 0, done.output
    assert (tmp_path / "page.md").read_text().startswith("#")
    assert (tmp_path / "page.md_files").is_dir()
    for args, expected in ((["-o", str(tmp_path / "page.pdf")], "cannot tell the format from the suffix '.pdf'"),
                           (["-o", str(tmp_path / "x.md"), "--format", "html"], "is a md name but --format is html")):
        done = CliRunner().invoke(cli, ["report", log, *args])
        assert done.exit_code == 2 and expected in done.output, done.output
    done = CliRunner().invoke(cli, ["compare", str(folder / "nonexistent.yaml"), "--out", str(tmp_path / "runs"),
                                    "-o", str(tmp_path / "c.pdf")])
    assert done.exit_code == 2 and "'.pdf'" in done.output and not (tmp_path / "runs").exists()


def test_unknown_baseline_is_a_clear_error(runs):
    folder, result = runs
    done = CliRunner().invoke(cli, ["report", str(result.cases[0].log_path), "--baseline", "adaptive",
                                    "-o", str(folder / "x.html")])
    assert done.exit_code == 2
    assert "cmmvib: error: --baseline 'adaptive' matches no run; the runs are: none" in done.output


def test_compare_runs_two_scenarios_and_reports_them_together(tmp_path):
    first = write_scenario(tmp_path / "a", "  - {name: none, type: none}\n")
    second = write_scenario(tmp_path / "b", ZV, SHORT.replace("name: short", "name: shaped"))
    out = tmp_path / "compare.html"
    done = CliRunner().invoke(cli, ["compare", str(first), str(second), "--out", str(tmp_path / "runs"),
                                    "-o", str(out)])
    assert done.exit_code == 0, done.output
    assert (tmp_path / "runs" / "short" / "none.mcap").is_file()
    table = json.loads((tmp_path / "runs" / "shaped" / "j_table.json").read_text())
    page = parse_page(out)
    j = cell_values(page, "j")
    zv = next(c for c in table["cases"] if c["name"] == "zv")
    assert j[("zv", "stop(+X)", None)] == zv["j"]["stop(+X)"]
    assert "baseline none" in done.output and len(page.images) == 4
    assert "motion program" not in done.output  # the same moves: nothing to note
    # A run of other moves is compared all the same, with a note on the page and stderr.
    third = write_scenario(tmp_path / "c", ZV, SHORT.replace("name: short", "name: longer")
                           .replace("duration: 1.0, dwell: 1.0}\n    - {direction: -X",
                                    "duration: 1.5, dwell: 1.0}\n    - {direction: -X"))
    done = CliRunner().invoke(cli, ["compare", str(first), str(third), "--out", str(tmp_path / "runs"),
                                    "-o", str(out)])
    assert done.exit_code == 0, done.output
    note = ("its motion program (scenario 'longer') is not the baseline's (none, scenario 'short'): "
            "its improvements compare different moves")
    assert f"note: zv: {note}" in done.output
    assert note in html.unescape(out.read_text())


def test_compare_qualifies_labels_when_case_names_repeat(tmp_path):
    first = write_scenario(tmp_path / "a", "  - {name: none, type: none}\n")
    second = write_scenario(tmp_path / "b", "  - {name: none, type: none}\n" + ZV,
                            SHORT.replace("name: short", "name: other"))
    out = tmp_path / "labels.html"
    done = CliRunner().invoke(cli, ["compare", str(first), str(second), "--out", str(tmp_path / "runs"),
                                    "--set", "seed=3", "-o", str(out), "--baseline", "other/none"])
    assert done.exit_code == 0, done.output
    assert "report of 3 run(s), baseline other/none" in done.output
    improvement = cell_values(parse_page(out), "improvement")
    assert {k[0] for k in improvement} == {"short/none", "other/none", "other/zv"}
    assert improvement[("other/none", "start(+X)", None)] == 0.0
    assert improvement[("short/none", "start(+X)", None)] == 0.0  # same plant, same seed: same run
    assert "--set seed=3" in out.read_text()


def test_compare_with_a_failing_run_still_writes_the_report_and_exits_4(tmp_path):
    ok = write_scenario(tmp_path / "a", "  - {name: none, type: none}\n")
    bad = write_scenario(tmp_path / "b", "  - {name: bad, type: test_report_fails, parameters: {at: 1.0}}\n",
                SHORT.replace("name: short", "name: broken"))
    out = tmp_path / "compare.html"
    done = CliRunner().invoke(cli, ["compare", str(ok), str(bad), "--out", str(tmp_path / "runs"),
                                    "-o", str(out)])
    assert done.exit_code == 4
    assert "slave(s) controller failed at t = 1.000000 s" in done.output
    assert "report of 2 run(s)" in done.output
    assert "The run failed" in out.read_text()


def test_installed_console_script_reports(runs):
    folder, result = runs
    script = shutil.which("cmmvib")
    assert script, "the cmmvib console script is not installed (pip install -e .)"
    out = folder / "script.html"
    done = subprocess.run([script, "report", str(result.cases[1].log_path), "-o", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f"report of 1 run(s), baseline zv: {out}" in done.stdout
    assert len(parse_page(out).images) == 3


def test_missing_log_is_a_clear_error(tmp_path):
    done = CliRunner().invoke(cli, ["report", str(tmp_path / "nothing.mcap"), "-o", str(tmp_path / "x.html")])
    assert done.exit_code == 2
    assert done.output.strip() == f"cmmvib: error: {tmp_path / 'nothing.mcap'}: log file does not exist"


def test_run_names_logs_in_its_folder_that_it_did_not_write(runs, tmp_path):
    """``cmmvib report DIR`` reports every log in DIR, so ``cmmvib run --out DIR`` says when
    DIR holds logs of an earlier run that this one did not overwrite."""
    folder, result = runs
    scenario = write_scenario(tmp_path / "s", "  - {name: none, type: none}\n")
    out = tmp_path / "out"
    done = CliRunner().invoke(cli, ["run", str(scenario), "--out", str(out)])
    assert done.exit_code == 0, done.output
    assert "also holds logs" not in done.output
    shutil.copy(result.cases[1].log_path, out / "zv_of_another_run.mcap")
    done = CliRunner().invoke(cli, ["run", str(scenario), "--out", str(out)])
    assert done.exit_code == 0, done.output
    assert f"note: {out} also holds logs this run did not write (zv_of_another_run.mcap)" in done.output


def test_compare_never_reports_an_earlier_runs_log_as_this_ones(tmp_path):
    """A compare whose case fails before its log starts (the plant refuses a parameter)
    reports nothing, not the log an earlier compare left in the folder; one that names an
    event after the run's end is refused before running, as cmmvib run refuses it."""
    scenario = write_scenario(tmp_path / "a", "  - {name: none, type: none}\n")
    runs = str(tmp_path / "runs")
    done = CliRunner().invoke(cli, ["compare", str(scenario), "--out", runs, "-o", str(tmp_path / "c1.html")])
    assert done.exit_code == 0, done.output
    done = CliRunner().invoke(cli, ["compare", str(scenario), "--out", runs, "-o", str(tmp_path / "c2.html"),
                                    "--set", "plant.parameters.carriage_mass=1e-9"])  # (the drive too fast)
    assert done.exit_code == 4 and "carriage_mass" in done.output
    assert not (tmp_path / "c2.html").exists() and "report of" not in done.output
    done = CliRunner().invoke(cli, ["compare", str(scenario), "--out", str(tmp_path / "runs2"), "--set",
                                    "events=[{time: 100, variable: plant.disturbance_force, action: override, value: 5}]"])
    assert done.exit_code == 2 and "would never take effect" in done.output
    assert not (tmp_path / "runs2").exists()


def test_without_a_baseline_the_notes_say_nothing_was_subtracted(tmp_path):
    # metrics.baseline: none: the table of cmmvib run, the report's table note and the
    # vibration figure's caption say y is as measured, not "minus its mean"
    from support.report_logs import SHORT

    text = SHORT + "metrics: {baseline: none}\n"
    result = run_short(tmp_path, "  - {name: none, type: none}\n", text=text)
    table = (tmp_path / "out" / "j_table.md").read_text()
    assert "y = A/D accelerometer as measured (metrics.baseline: none" in table
    assert "minus its mean" not in table
    out = tmp_path / "r.md"
    done = CliRunner().invoke(cli, ["report", str(result.cases[0].log_path), "-o", str(out)])
    assert done.exit_code == 0, done.output
    page = out.read_text()
    assert "minus its mean" not in page and page.count("as measured (metrics.baseline: none") >= 2
    with_baseline = run_short(tmp_path / "b", "  - {name: none, type: none}\n")
    assert "minus its mean over the initial rest" in (tmp_path / "b" / "out" / "j_table.md").read_text()
    assert with_baseline.cases[0].metrics.baseline_used and not result.cases[0].metrics.baseline_used


def test_a_log_given_twice_is_one_run_and_the_baseline_path_may_be_spelt_any_way(runs, monkeypatch):
    folder, result = runs
    log = result.cases[1].log_path  # zv
    monkeypatch.chdir(log.parent.parent)
    out = folder / "twice.md"
    for baseline in (f"./{log.parent.name}/{log.name}", str(log.resolve()), f"{log.parent.name}/../{log.parent.name}/{log.name}"):
        done = CliRunner().invoke(cli, ["report", str(log.parent), str(log), "-o", str(out), "--baseline", baseline])
        assert done.exit_code == 0, done.output
        assert "report of 2 run(s), baseline zv" in done.output  # not 3, no "#1"
    assert "#1" not in out.read_text()


def test_labels_number_only_the_runs_still_alike():
    from cmmvib.report.runs import _assign_labels

    class Run:
        def __init__(self, case, scenario, path):
            self.case_name, self.scenario_name, self.path, self.label = case, scenario, pathlib.Path(path), ""

    runs = [Run("none", "s", "a/x/none.mcap"), Run("none", "s", "b/x/none.mcap"), Run("zv", "s", "a/x/zv.mcap")]
    _assign_labels(runs)
    assert [r.label for r in runs] == ["x/none #1", "x/none #2", "x/zv"]


def test_the_note_names_the_runs_measured_without_a_baseline():
    from cmmvib.cosim.metrics import RunMetrics
    from cmmvib.report.tables import signal_text

    class Run:
        def __init__(self, label, used):
            self.label, self.metrics = label, RunMetrics(0.05 if used else 0.0, baseline_used=used)

    assert signal_text([Run("a", True), Run("b", True)]) == "y = A/D accelerometer minus its mean over the initial rest"
    mixed = signal_text([Run("a", True), Run("raw", False)])
    assert "or as measured in runs with metrics.baseline: none (raw)" in mixed


def test_compare_refuses_an_unknown_baseline_before_running(tmp_path):
    # A typo in --baseline was found only after every scenario had run: exit 2, no report.
    first = write_scenario(tmp_path / "a", "  - {name: none, type: none}\n" + ZV)
    runs = tmp_path / "runs"
    done = CliRunner().invoke(cli, ["compare", str(first), "--out", str(runs), "--baseline", "nnone",
                                    "-o", str(tmp_path / "c.html")])
    assert done.exit_code == 2, done.output
    assert "cmmvib: error: --baseline 'nnone' matches no run; the runs are: none, zv" in done.output
    assert not runs.exists() and not (tmp_path / "c.html").exists()
    # the log a run will write names its run before it exists, however spelt
    done = CliRunner().invoke(cli, ["compare", str(first), "--out", str(runs), "--case", "zv",
                                    "--baseline", str(runs / "x" / ".." / "short" / "zv.mcap"),
                                    "-o", str(tmp_path / "c.html")])
    assert done.exit_code == 0, done.output
    assert "report of 1 run(s), baseline zv" in done.output


def test_markdown_image_links_work_in_a_folder_name_with_spaces(runs, tmp_path):
    # 'my report (v2).md' linked its PNGs as '](my report (v2)_files/...png)': a space ends a
    # Markdown link destination, so no renderer showed a single figure.
    import re
    from urllib.parse import unquote

    folder, result = runs
    out = tmp_path / "my report (v2).md"
    done = CliRunner().invoke(cli, ["report", str(result.cases[1].log_path), "-o", str(out)])
    assert done.exit_code == 0, done.output
    links = re.findall(r"^!\[[^\]]*\]\(([^)]*)\)$", out.read_text(), flags=re.MULTILINE)
    assert len(links) == 3
    for link in links:
        assert not re.search(r"[\s()<>]", link), link
        assert (tmp_path / unquote(link)).is_file(), link


def test_markdown_over_an_earlier_report_keeps_only_its_own_figures(runs, tmp_path):
    # A report of one run written over one of two left the other run's timeline-2.png in
    # report_files/: the folder, archived or sent, held a figure of another report.
    folder, result = runs
    out = tmp_path / "report.md"
    figures = tmp_path / "report.md_files"
    logs = [str(c.log_path) for c in result.cases]
    assert CliRunner().invoke(cli, ["report", *logs, "-o", str(out)]).exit_code == 0
    assert "timeline-2.png" in {p.name for p in figures.iterdir()}
    (figures / "my_notes.txt").write_text("mine")
    (figures / "photo.png").write_bytes(b"")
    done = CliRunner().invoke(cli, ["report", logs[1], "-o", str(out)])
    assert done.exit_code == 0, done.output
    assert sorted(p.name for p in figures.iterdir()) == [
        "my_notes.txt", "photo.png", "spectrum-1.png", "timeline-1.png", "vibration-1.png"]


def test_a_report_file_that_cannot_be_written_is_refused_before_running(runs, tmp_path):
    # 'cmmvib compare ... -o afile/x.html' ran every scenario, then failed with "cannot
    # write the report: File exists": the report was lost and the message was wrong.
    (tmp_path / "afile").write_text("")
    (tmp_path / "page.md_files").write_text("")
    scenario = write_scenario(tmp_path / "a", "  - {name: none, type: none}\n")
    runs_folder = tmp_path / "runs"
    for output, said in ((tmp_path / "afile" / "x.html", f"'{tmp_path / 'afile'}' is a file, not a folder"),
                         (tmp_path / "afile" / "sub" / "x.md", f"'{tmp_path / 'afile'}' is a file, not a folder"),
                         (tmp_path / "page.md", f"its figures go to the folder '{tmp_path / 'page.md_files'}', "
                                                "which is a file")):
        done = CliRunner().invoke(cli, ["compare", str(scenario), "--out", str(runs_folder), "-o", str(output)])
        assert done.exit_code == 2 and said in done.output, done.output
        assert not runs_folder.exists()
        done = CliRunner().invoke(cli, ["report", str(runs[1].cases[0].log_path), "-o", str(output)])
        assert done.exit_code == 2 and said in done.output, done.output
    done = CliRunner().invoke(cli, ["report", str(runs[1].cases[0].log_path), "-o",
                                    str(tmp_path / "new" / "deeper" / "x.html")])
    assert done.exit_code == 0, done.output  # missing folders are made


def test_a_markdown_report_through_a_link_is_checked_where_it_is_written(runs, tmp_path):
    # The report goes beside the file a symbolic link names (site/page.md, its figures in
    # site/page.md_files/), but the check before running looked beside the link: a file
    # where site/page.md_files goes passed it, and 'compare' ran every scenario, then
    # failed with "cannot write the report: File exists".
    (tmp_path / "site").mkdir()
    (tmp_path / "site" / "page.md").write_text("the earlier report")
    (tmp_path / "site" / "page.md_files").write_text("")
    link = tmp_path / "report.md"
    link.symlink_to(tmp_path / "site" / "page.md")
    said = f"its figures go to the folder '{tmp_path / 'site' / 'page.md_files'}', which is a file"
    scenario = write_scenario(tmp_path / "a", "  - {name: none, type: none}\n")
    runs_folder = tmp_path / "runs"
    done = CliRunner().invoke(cli, ["compare", str(scenario), "--out", str(runs_folder), "-o", str(link)])
    assert done.exit_code == 2 and said in done.output, done.output
    assert not runs_folder.exists()
    done = CliRunner().invoke(cli, ["report", str(runs[1].cases[0].log_path), "-o", str(link)])
    assert done.exit_code == 2 and said in done.output, done.output
    assert (tmp_path / "site" / "page.md").read_text() == "the earlier report"


def test_compare_stopped_before_its_baseline_still_reports_and_exits_4(tmp_path):
    # The first scenario's run failed, the --baseline named a later run: the comparison
    # ended with "--baseline 'none' matches no run" (exit 2), the failure and the report lost.
    bad = write_scenario(tmp_path / "b", "  - {name: bad, type: test_report_fails, parameters: {at: 1.0}}\n",
                         SHORT.replace("name: short", "name: broken"))
    ok = write_scenario(tmp_path / "a", "  - {name: none, type: none}\n")
    out = tmp_path / "c.html"
    done = CliRunner().invoke(cli, ["compare", str(bad), str(ok), "--out", str(tmp_path / "runs"),
                                    "-o", str(out), "--baseline", "none"])
    assert done.exit_code == 4, done.output
    assert "slave(s) controller failed at t = 1.000000 s" in done.output
    assert "note: the baseline 'none' did not run (the comparison stopped before it)" in done.output
    assert "report of 1 run(s), baseline bad" in done.output and "The run failed" in out.read_text()


def test_a_baseline_that_matches_several_runs_is_refused(runs, tmp_path):
    # Two folders' 'none' runs: '--baseline none' took the first one, silently.
    folder, result = runs
    other = tmp_path / "other"
    other.mkdir()
    shutil.copy(result.cases[0].log_path, other / "none.mcap")
    logs = [str(result.cases[0].log_path), str(other / "none.mcap")]
    for baseline in ("none", "none.mcap"):
        done = CliRunner().invoke(cli, ["report", *logs, "--baseline", baseline, "-o", str(tmp_path / "x.html")])
        assert done.exit_code == 2, done.output
        assert (f"--baseline '{baseline}' matches several runs (out/none, other/none); name one by its "
                "label") in done.output
    done = CliRunner().invoke(cli, ["report", *logs, "--baseline", "other/none", "-o", str(tmp_path / "x.html")])
    assert done.exit_code == 0 and "baseline other/none" in done.output, done.output


def test_the_folder_of_a_comparison_names_its_sub_folders(runs, tmp_path):
    # 'cmmvib report runs/compare', the --out of a comparison, said only "folder has no .mcap log".
    folder, result = runs
    for name in ("short", "shaped"):
        (tmp_path / "compare" / name).mkdir(parents=True)
        shutil.copy(result.cases[0].log_path, tmp_path / "compare" / name / "none.mcap")
    done = CliRunner().invoke(cli, ["report", str(tmp_path / "compare"), "-o", str(tmp_path / "x.html")])
    assert done.exit_code == 2
    assert done.output.strip() == (f"cmmvib: error: {tmp_path / 'compare'}: folder has no .mcap log; its "
                                   "sub-folders hold logs (cmmvib compare writes OUT/<scenario>/): give "
                                   f"{tmp_path / 'compare' / 'shaped'} {tmp_path / 'compare' / 'short'}")


def test_a_report_never_overwrites_an_mcap_log(runs, tmp_path):
    # 'cmmvib report victim.mcap --format html -o victim.mcap' replaced the run's log by the page.
    folder, result = runs
    victim = tmp_path / "victim.mcap"
    shutil.copy(result.cases[0].log_path, victim)
    before = victim.read_bytes()
    for args in (["--format", "html", "-o", str(victim)], ["--format", "md", "-o", str(victim)]):
        done = CliRunner().invoke(cli, ["report", str(victim), *args])
        assert done.exit_code == 2, done.output
        assert f"'{victim}' is an MCAP log: the report would overwrite it" in done.output
    assert victim.read_bytes() == before


@pytest.mark.parametrize("target, what", [
    (("short", "zv.mcap"), "the log of case 'zv'"),
    (("short", "j_table.md"), "the table of its cases"),
])
def test_compare_refuses_a_report_over_a_file_it_writes_before_running(tmp_path, target, what):
    # 'cmmvib compare s.yaml --out runs --format html -o runs/short/zv.mcap' ran the case,
    # then wrote the page over the log it had just written (the MCAP check of -o found no
    # log yet): the run's data was lost and j_table.json named an HTML file as its log.
    first = write_scenario(tmp_path / "a", "  - {name: none, type: none}\n" + ZV)
    runs = tmp_path / "runs"
    output = runs.joinpath(*target)
    done = CliRunner().invoke(cli, ["compare", str(first), "--out", str(runs), "--format",
                                    "html" if target[1].endswith(".mcap") else "md", "-o", str(output)])
    assert done.exit_code == 2, done.output
    assert f"cmmvib: error: -o '{output}' is {what} of scenario 'short', which this comparison writes" \
        in done.output, done.output
    assert not runs.exists()


@pytest.mark.parametrize("format", ["html", "md"])
def test_a_compare_stopped_before_its_baseline_says_so_on_the_page(tmp_path, format):
    # docs/report.md: "when it stopped before the run --baseline names, the report says so";
    # only the terminal did: the page, archived or mailed, showed 'baseline: bad' with no
    # word that --baseline none had been asked for.
    bad = write_scenario(tmp_path / "b", "  - {name: bad, type: test_report_fails, parameters: {at: 1.0}}\n",
                         SHORT.replace("name: short", "name: broken"))
    ok = write_scenario(tmp_path / "a", "  - {name: none, type: none}\n")
    out = tmp_path / f"c.{format}"
    done = CliRunner().invoke(cli, ["compare", str(bad), str(ok), "--out", str(tmp_path / "runs"),
                                    "-o", str(out), "--baseline", "none"])
    assert done.exit_code == 4, done.output
    said = ("bad: the baseline 'none' did not run (the comparison stopped before it): the report "
            "compares against the default baseline")
    text = out.read_text()
    assert said in (html.unescape(text) if format == "html" else text.replace("\\", ""))
    assert done.output.count("the baseline 'none' did not run") == 1, done.output
