"""SOURCE_DATE_EPOCH: the same logs give the same report, byte for byte."""

import pytest
from support.report_logs import run_short

from cmmvib.cosim.errors import DataError
from cmmvib.report import build_report, write_report


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    folder = tmp_path_factory.mktemp("reproducible")
    return folder, run_short(folder, "  - {name: none, type: none}\n").cases[0].log_path


def test_source_date_epoch_makes_the_stamp_and_the_files_reproducible(log, monkeypatch):
    # The "Made by cmmvib ..., <UTC time>" stamp was the time of the run of `cmmvib report`,
    # so a report rebuilt from the same logs (CI artifacts, archived reports) never matched.
    folder, path = log
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")  # 2023-11-14 22:13:20 UTC
    written = []
    for attempt in (1, 2):
        report = build_report([path])
        assert report.generated.endswith(", 2023-11-14 22:13 UTC"), report.generated
        written.append((write_report(report, folder / f"{attempt}" / "r.html").read_bytes(),
                        write_report(report, folder / f"{attempt}" / "r.md", "md").read_bytes(),
                        sorted((p.name, p.read_bytes()) for p in (folder / f"{attempt}" / "r.md_files").iterdir())))
    assert b"2023-11-14 22:13 UTC" in written[0][0] and b"2023-11-14 22:13 UTC" in written[0][1]
    assert written[0] == written[1]


def test_a_malformed_source_date_epoch_is_an_error_naming_it(log, monkeypatch):
    _, path = log
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "yesterday")
    with pytest.raises(DataError, match="SOURCE_DATE_EPOCH is 'yesterday'"):
        build_report([path])


@pytest.mark.parametrize("value, code", [("yesterday", 2), ("", 0)])
def test_the_command_line_with_a_malformed_or_empty_source_date_epoch_has_no_traceback(value, code):
    # numpy.f2py (imported through scipy by the sub-commands) reads SOURCE_DATE_EPOCH with
    # int(): "yesterday", or an empty value, ended every cmmvib command, --help included,
    # in a ValueError traceback before the report's own check could say what was wrong.
    import os
    import subprocess
    import sys

    env = dict(os.environ, SOURCE_DATE_EPOCH=value)
    done = subprocess.run([sys.executable, "-m", "cmmvib.cli.main", "report", "--help"], env=env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == code, done.stderr
    assert "Traceback" not in done.stderr, done.stderr
    if code:
        assert done.stderr == ("cmmvib: error: SOURCE_DATE_EPOCH is 'yesterday': expected a whole number "
                               "of seconds since 1970-01-01 UTC (unset it for the current time)\n")
    else:
        assert "Usage: " in done.stdout
