"""The HTML page: well-formed, self-contained, every figure embedded; one, three and a dozen runs."""

import base64
import io
import re
import xml.etree.ElementTree as ElementTree

import numpy as np
import pytest
from matplotlib.image import imread
from support.report_logs import ZV, cell_values, parse_page, run_short

from cmmvib.report import build_report, write_report
from cmmvib.report.figures import OVERLAY_LIMIT, amplitude_spectrum, two_step_prediction

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


AXIS_LABELS = []  # (xlabel, ylabel) of every axis of each figure of the `three` report


@pytest.fixture(scope="module")
def three(tmp_path_factory):
    import cmmvib.report.figures as figures

    folder = tmp_path_factory.mktemp("three")
    result = run_short(folder, "  - {name: none, type: none}\n" + ZV + "  - {name: adaptive, type: adaptive}\n")
    original = figures._png

    def recording(figure):
        AXIS_LABELS.append([(a.get_xlabel(), a.get_ylabel()) for a in figure.axes])
        return original(figure)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(figures, "_png", recording)
        report = build_report([c.log_path for c in result.cases])
    return folder, report, write_report(report, folder / "report.html")


def _decoded_images(parser):
    out = []
    for attrs in parser.images:
        match = re.fullmatch(r"data:image/png;base64,([A-Za-z0-9+/=]+)", attrs["src"])
        assert match, attrs["src"][:60]
        out.append(base64.b64decode(match.group(1), validate=True))
    return out


def test_page_is_well_formed_xml_and_balanced_html(three):
    _, report, path = three
    text = path.read_text(encoding="utf-8")
    root = ElementTree.fromstring(text.split("\n", 1)[1])  # after <!DOCTYPE html>
    assert root.tag == "html"
    assert len(root.findall(".//img")) == len(report.figures)
    parser = parse_page(path)
    assert parser.errors == [] and parser.stack == []


def test_every_figure_is_an_embedded_png_and_nothing_is_external(three):
    _, report, path = three
    parser = parse_page(path)
    images = _decoded_images(parser)
    assert [f.id for f in report.figures] == parser.figures
    assert len(images) == len(report.figures)
    for png, figure in zip(images, report.figures):
        assert png == figure.png and png.startswith(PNG_SIGNATURE)
        pixels = imread(io.BytesIO(png))
        assert pixels.shape[0] > 200 and pixels.shape[1] > 400
        assert np.ptp(pixels[..., :3]) > 0.5  # drawn, not a blank canvas
    assert parser.references and all(ref.startswith(("data:", "#")) for ref in parser.references), \
        parser.references
    anchors = re.findall(r' id="([^"]+)"', path.read_text())
    assert all(ref[1:] in anchors for ref in parser.references if ref.startswith("#"))
    text = path.read_text()
    assert "<script" not in text and "<link" not in text and "url(" not in text


def test_three_runs_give_overlays_timelines_and_the_adaptive_prediction(three):
    _, report, _ = three
    ids = [f.id for f in report.figures]
    # 3 runs <= OVERLAY_LIMIT: one overlay of each kind, one timeline per run, and the
    # prediction figure for the one case with an identifier.
    assert sorted(ids) == sorted(["vibration-1", "spectrum-1", "timeline-1", "timeline-2", "timeline-3",
                                  "prediction-3"])
    notes = [n for s in report.sections for n in s.notes]
    assert any("none: no model-order figure" in n for n in notes)
    assert any("zv: no model-order figure" in n for n in notes)


def test_captions_say_scenario_case_parameters_and_version(three):
    _, report, _ = three
    by_id = {f.id: f for f in report.figures}
    for figure_id in ("vibration-1", "spectrum-1"):
        caption = by_id[figure_id].caption
        for text in ("scenario short", "case none (type none)", "case zv (type zv; frequency_hz=15.0, "
                     "damping_ratio=0.015)", "case adaptive (type adaptive)", "cmmvib 0.1.0", "seed 1"):
            assert text in caption, (figure_id, text)
    assert "case zv (type zv; frequency_hz=15.0" in by_id["timeline-2"].caption


def test_adaptive_log_has_the_signals_the_report_draws(three):
    # The contract with the controller's logging (controller/slave.py): if a name changes,
    # the model-order, marker and prediction figures silently lose their data.
    _, report, _ = three
    adaptive = report.runs[2]
    for name in ("controller.model_order", "controller.y_pred_2", "controller.noise_mean",
                 "controller.detector_alarm", "controller.abrupt_change", "controller.covariance_reset",
                 "controller.fallback_code", "controller.velocity_command",
                 "controller.tested_order"):
        assert adaptive.has(name), name


def test_two_step_prediction_is_aligned_with_the_sample_it_predicts(three):
    _, report, _ = three
    adaptive = report.runs[2]
    t, measured, predicted, steps = two_step_prediction(adaptive)
    raw = adaptive.log.signal("controller.y_pred_2")[1]
    mean = np.nan_to_num(adaptive.log.signal("controller.noise_mean")[1])
    assert steps == 2 and np.isnan(predicted[:2]).all()
    np.testing.assert_array_equal(predicted[2:], raw[:-2] + mean[:-2])
    # A prediction shifted the wrong way would be visibly worse than this.
    late = t > 1.0
    error = np.sqrt(np.mean((measured[late] - predicted[late]) ** 2))
    shifted = np.sqrt(np.mean((measured[late][4:] - predicted[late][:-4]) ** 2))
    assert error < shifted


def test_amplitude_spectrum_of_a_sine_is_its_amplitude():
    t = np.arange(4000) * 0.0025
    frequency, amplitude = amplitude_spectrum(0.7 * np.sin(2 * np.pi * 15.0 * t), 0.0025)
    peak = np.argmax(amplitude)
    assert frequency[peak] == pytest.approx(15.0, abs=0.1)
    assert amplitude[peak] == pytest.approx(0.7, rel=0.01)


def test_one_run_report_has_its_own_baseline(three):
    folder, report, _ = three
    single = build_report([report.runs[1].path])
    page = parse_page(write_report(single, folder / "one.html"))
    assert single.baseline.label == "zv"
    assert set(cell_values(page, "improvement").values()) == {0.0}
    assert [f.id for f in single.figures] == ["vibration-1", "spectrum-1", "timeline-1"]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sweep")
    cases = "  - {name: none, type: none}\n" + "".join(
        f"  - {{name: zv{f}, type: zv, parameters: {{frequency_hz: {f}.0, damping_ratio: 0.015}}}}\n"
        for f in range(10, 21))
    text = ("schema_version: 1\nname: sweep\ntiming: {initial_rest: 0.25}\nmotion:\n  moves:\n"
            "    - {direction: +X, command: 2.0, duration: 0.5, dwell: 0.75}\n"
            "    - {direction: -X, command: 2.0, duration: 0.5, dwell: 0.75}\n")
    result = run_short(folder, cases, text)
    report = build_report([c.log_path for c in result.cases][::-1])  # baseline last on purpose
    return report, parse_page(write_report(report, folder / "sweep.html"))


def test_a_dozen_runs_tile_overlays_against_the_baseline(sweep):
    report, page = sweep
    assert len(report.runs) == 12 and report.baseline.label == "none"
    overlays = [f for f in report.figures if f.id.startswith("vibration-")]
    groups = -(-11 // (OVERLAY_LIMIT - 1))
    assert len(overlays) == groups == len([f for f in report.figures if f.id.startswith("spectrum-")])
    labels = [r.label for r in report.runs]
    for figure in overlays:  # each names the baseline and at most OVERLAY_LIMIT - 1 others
        shown = [label for label in labels if f"{label}: scenario" in figure.caption]
        assert "none" in shown and 2 <= len(shown) <= OVERLAY_LIMIT
    named = [label for f in overlays for label in labels if f"{label}: scenario" in f.caption and label != "none"]
    assert sorted(named) == sorted(label for label in labels if label != "none")
    j = cell_values(page, "j")
    headline = {k: v for k, v in j.items() if k[2] is None}  # the J(s) table; the rest per event
    assert len({k[0] for k in headline}) == 12 and len(headline) == 48 and len(j) == 96
    assert len(page.images) == len(report.figures) == 1 + 2 * groups + 12
    assert report.figures[0].id == "sweep-1" and "dashed lines: the baseline none" in report.figures[0].caption


def test_controller_activity_counts_and_markers_match_the_log(three):
    folder, report, path = three
    adaptive = report.runs[2]
    log = adaptive.log
    page = parse_page(path)
    _, order = log.signal("controller.model_order")
    assert cell_values(page, "order_changes")[("adaptive", "", None)] == np.sum(order[1:] != order[:-1]) > 0
    for flag in ("detector_alarm", "abrupt_change", "covariance_reset"):
        shown = cell_values(page, flag)[("adaptive", "", None)]
        assert shown == np.sum(log.signal(f"controller.{flag}")[1] > 0.5), flag  # detector_alarm: a bit code
    _, code = log.signal("controller.fallback_code")
    assert cell_values(page, "fallback_percent")[("adaptive", "", None)] == pytest.approx(
        100 * np.mean(code != 0), rel=1e-12)
    assert ("none", "", None) not in cell_values(page, "order_changes")  # dash: no identifier
    caption = next(f.caption for f in report.figures if f.id == "timeline-3")
    assert "markers: order change, detector alarms, abrupt changes, covariance resets" in caption
    assert "dashed grey: the F-test's own order" in caption
    assert ("Shaded: samples in fallback" in caption) == bool(np.any(code != 0))


def test_every_axis_carries_a_unit(three):
    _, report, _ = three
    assert len(AXIS_LABELS) == len(report.figures) == 6
    unit = re.compile(r".+ \[.+\]$")
    for axes in AXIS_LABELS:
        assert unit.match(axes[-1][0]), axes  # the bottom (or only) row names time or frequency
        assert all(unit.match(y) for x, y in axes if y), axes
        assert any(y for _, y in axes), axes


def test_the_shaded_rows_are_the_baselines_when_a_label_holds_a_parenthesis(tmp_path):
    # Rows were matched on the label up to its first " (": with the baseline 'zv (15 Hz)' no
    # row was shaded; with the baseline 'zv', the rows of 'zv (15 Hz)' were shaded as well.
    result = run_short(tmp_path, "  - {name: 'zv (15 Hz)', type: zv, parameters: {frequency_hz: 15.0, "
                                 "damping_ratio: 0.015}}\n"
                                 "  - {name: zv, type: zv, parameters: {frequency_hz: 20.0, damping_ratio: 0.015}}\n")
    for baseline in ("zv (15 Hz)", "zv"):
        report = build_report([c.log_path for c in result.cases], baseline=baseline)
        text = write_report(report, tmp_path / "r.html").read_text()
        shaded = re.findall(r'<tr class="baseline">\s*<th>([^<]*)</th>', text)
        assert shaded and set(shaded) <= {baseline, f"{baseline} (baseline)"}, shaded
        assert len(shaded) == len(report.tables)  # one row per table (one cycle)


@pytest.mark.parametrize("format", ["html", "md"])
def test_a_write_that_fails_leaves_the_earlier_report_and_no_half_page(three, tmp_path, monkeypatch, format):
    # The page was written in place: a full disk midway left a truncated report where the
    # earlier one was, which opens as if complete.
    import errno
    import pathlib

    from cmmvib.cosim.errors import DataError

    _, report, _ = three
    path = tmp_path / f"report.{format}"
    path.write_text("the earlier report")
    original = pathlib.Path.write_text

    def disk_full(self, text, *args, **kwargs):
        original(self, text[: len(text) // 2], *args, **kwargs)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pathlib.Path, "write_text", disk_full)
    with pytest.raises(DataError, match="No space left on device"):
        write_report(report, path, format)
    monkeypatch.undo()
    assert path.read_text() == "the earlier report"
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_file()) == [path.name]


def test_a_markdown_write_that_fails_leaves_the_earlier_figures_as_they_were(three, tmp_path, monkeypatch):
    # The Markdown file was written whole, but its figures in place before it: a full disk
    # at the second PNG left the earlier report's text over a folder whose first figure was
    # already this report's, and whose figures this one lacks were already deleted.
    import errno
    import pathlib

    from cmmvib.cosim.errors import DataError

    _, report, _ = three
    path = tmp_path / "report.md"
    write_report(report, path, "md")
    folder = tmp_path / "report.md_files"
    path.write_text("the earlier report")
    for png in folder.iterdir():
        png.write_bytes(b"earlier " + png.name.encode())
    (folder / "prediction-9.png").write_bytes(b"a figure of the earlier report only")
    before = sorted((p.name, p.read_bytes()) for p in folder.iterdir())
    original, calls = pathlib.Path.write_bytes, []

    def disk_full(self, data):
        calls.append(self.name)
        if len(calls) == 2:
            original(self, data[: len(data) // 2])
            raise OSError(errno.ENOSPC, "No space left on device")
        return original(self, data)

    monkeypatch.setattr(pathlib.Path, "write_bytes", disk_full)
    with pytest.raises(DataError, match="No space left on device"):
        write_report(report, path, "md")
    monkeypatch.undo()
    assert path.read_text() == "the earlier report"
    assert sorted((p.name, p.read_bytes()) for p in folder.iterdir()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md", "report.md_files"]


@pytest.mark.parametrize("format", ["html", "md"])
def test_a_report_written_through_a_symbolic_link_replaces_the_file_it_names(three, tmp_path, format):
    # The page, written to a temporary file and renamed, replaced the link itself: a
    # report.html linked to the page a web server shows became a file of its own, and the
    # page the link named kept the earlier report.
    _, report, _ = three
    (tmp_path / "site").mkdir()
    target = tmp_path / "site" / f"page.{format}"
    target.write_text("the earlier report")
    link = tmp_path / f"report.{format}"
    link.symlink_to(target)
    write_report(report, link, format)
    assert link.is_symlink() and link.resolve() == target
    assert target.read_text().startswith("<!DOCTYPE html>" if format == "html" else "# cmmvib report")
    if format == "md":  # the figures go beside the file the links are relative to
        assert sorted(p.name for p in (tmp_path / "site" / "page.md_files").iterdir()) == sorted(
            f"{figure.id}.png" for figure in report.figures)


def test_a_report_to_a_fifo_is_written_into_it_and_its_check_does_not_wait(three, tmp_path):
    # '-o /dev/stdout' (a pipe) hung forever: the check that -o is no MCAP log opened the
    # pipe to read its first bytes; and the page, renamed into place, would have replaced
    # the FIFO by a file instead of writing into it.
    import os
    import threading

    from cmmvib.cli.report import _output_and_format

    _, report, _ = three
    fifo = tmp_path / "stream"
    os.mkfifo(fifo)
    checked = threading.Thread(target=_output_and_format, args=(str(fifo), "html"), daemon=True)
    checked.start()
    checked.join(timeout=2.0)
    waited = checked.is_alive()
    if waited:  # (stuck opening the FIFO to read: release it)
        os.close(os.open(fifo, os.O_WRONLY))
    assert not waited, "the -o check waited for input on the FIFO"
    received = []
    reader = threading.Thread(target=lambda: received.append(fifo.read_bytes()), daemon=True)
    reader.start()
    write_report(report, fifo, "html")
    reader.join(timeout=5.0)
    assert received and received[0].startswith(b"<!DOCTYPE html>")
    assert fifo.is_fifo() and sorted(p.name for p in tmp_path.iterdir()) == ["stream"]


def test_a_markdown_report_to_a_stream_is_refused_and_leaves_no_figure_folder(three, tmp_path):
    # '--format md -o /dev/stdout' wrote its PNGs into /dev/stdout_files/ (made in /dev, as
    # root) and a FIFO's into <fifo>_files/, while the text, read from the stream and kept
    # anywhere, linked them relative to itself: to nothing.
    import os
    import threading

    from click.testing import CliRunner

    from cmmvib.cli.main import cli
    from cmmvib.cosim.errors import DataError

    _, report, _ = three
    fifo = tmp_path / "stream"
    os.mkfifo(fifo)
    reader = threading.Thread(target=lambda: [fifo.read_bytes() for _ in range(2)], daemon=True)
    reader.start()  # (so that a write into the FIFO ends instead of waiting for a reader)
    try:
        with pytest.raises(DataError, match="no regular file"):
            write_report(report, fifo, "md")
        done = CliRunner().invoke(cli, ["report", str(report.runs[0].path), "--format", "md", "-o", str(fifo)])
        assert done.exit_code == 2 and "no regular file" in done.output and "--format html" in done.output, \
            done.output
        assert fifo.is_fifo() and sorted(p.name for p in tmp_path.iterdir()) == ["stream"]
    finally:
        while reader.is_alive():  # (release the reader waiting for a writer)
            try:
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))  # (ENXIO: no reader yet)
            except OSError:
                pass
            reader.join(timeout=0.2)

@pytest.mark.parametrize("format", ["html", "md"])
def test_a_report_written_again_keeps_its_file_permissions(three, tmp_path, format):
    # Written to a temporary file and renamed over the report, the page got the umask's
    # permissions: a report kept private (chmod 600) became readable by all when rebuilt.
    import stat

    _, report, _ = three
    path = write_report(report, tmp_path / f"report.{format}", format)
    files = [path] + (sorted((tmp_path / "report.md_files").iterdir()) if format == "md" else [])
    for file in files:
        file.chmod(0o604)  # (no umask gives this one)
    write_report(report, path, format)
    assert {file.name: oct(stat.S_IMODE(file.stat().st_mode)) for file in files} == {
        file.name: oct(0o604) for file in files}


def test_markdown_reports_of_one_stem_keep_their_own_figure_folders(three, tmp_path):
    # x.md and x.markdown both put their PNGs in x_files/: writing x.markdown (one run) after
    # x.md (three) replaced x.md's vibration-1.png by its own and deleted timeline-2.png,
    # timeline-3.png and prediction-3.png, which x.md still linked to.
    from urllib.parse import unquote

    _, report, _ = three
    alone = build_report([report.runs[0].path])
    assert len(alone.figures) < len(report.figures)
    written = {name: (write_report(built, tmp_path / name, "md"), built)
               for name, built in (("x.md", report), ("x.markdown", alone))}
    folders = set()
    for path, built in written.values():
        links = re.findall(r"^!\[[^\]]*\]\(([^)]*)\)$", path.read_text(), flags=re.MULTILINE)
        assert len(links) == len(built.figures)
        for link, figure in zip(links, built.figures):
            png = tmp_path / unquote(link)
            assert png.name == f"{figure.id}.png" and png.read_bytes() == figure.png, link
            folders.add(png.parent)
        assert sorted(p.name for p in png.parent.iterdir()) == sorted(f"{f.id}.png" for f in built.figures)
    assert len(folders) == 2
