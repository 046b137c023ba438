"""The report renders in a real browser: headless Chromium loads every image; a screenshot is kept.

Needs Debian's ``chromium`` (``apt-get install chromium``; ``.ci/run`` installs it). The
screenshot goes to ``$CMMVIB_ARTIFACTS/report.png``, default ``.ci-artifacts/report.png``
at the top of the repository.
"""

import json
import os
import pathlib
import re
import shutil
import struct
import subprocess

import numpy as np
import pytest
from matplotlib.image import imread
from support.report_logs import ZV, run_short

from cmmvib.report import build_report, write_report

ROOT = pathlib.Path(__file__).resolve().parents[1]

# Written into the page copy that is checked: on load, each image's state goes into the DOM,
# which --dump-dom prints. The control image is broken on purpose: it must report 0.
CHECK = """
<img id="control-broken" src="data:image/png;base64,AAAA" alt="control"/>
<script>
window.addEventListener("load", function () {
  var out = [];
  document.querySelectorAll("img").forEach(function (img) {
    out.push({id: img.id, complete: img.complete, width: img.naturalWidth, height: img.naturalHeight});
  });
  var pre = document.createElement("pre");
  pre.id = "image-check";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>
"""


def _chromium():
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    pytest.fail("headless Chromium is needed to check that the report renders, and neither "
                "'chromium' nor 'chromium-browser' is on PATH: install Debian's chromium "
                "(apt-get install chromium; .ci/run does it)")


def _browse(tmp_path, *arguments):
    command = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
               f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=10000", *arguments]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def _png_size(png):
    return struct.unpack(">II", png[16:24])


def _artifact_path():
    folder = pathlib.Path(os.environ.get("CMMVIB_ARTIFACTS") or ROOT / ".ci-artifacts")
    folder.mkdir(parents=True, exist_ok=True)
    return folder / "report.png"


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    folder = tmp_path_factory.mktemp("chromium")
    result = run_short(folder, "  - {name: none, type: none}\n" + ZV)
    report = build_report([c.log_path for c in result.cases])
    return folder, report, write_report(report, folder / "report.html")


def test_chromium_loads_every_image_of_the_report(page):
    folder, report, path = page
    checked = folder / "check.html"
    checked.write_text(path.read_text(encoding="utf-8").replace("</body>", CHECK + "</body>"),
                       encoding="utf-8")
    dom = _browse(folder, "--dump-dom", checked.as_uri())
    match = re.search(r'<pre id="image-check">(.*?)</pre>', dom, re.S)
    assert match, "the check script did not run: " + dom[-500:]
    images = json.loads(match.group(1).replace("&quot;", '"'))
    control = [i for i in images if i["id"] == "control-broken"]
    assert control == [{"id": "control-broken", "complete": True, "width": 0, "height": 0}]
    shown = [i for i in images if i["id"] != "control-broken"]
    assert len(shown) == len(report.figures) >= 4
    for image, figure in zip(shown, report.figures):
        assert image["complete"] and (image["width"], image["height"]) == _png_size(figure.png), figure.id


def test_chromium_screenshot_is_kept_and_not_blank(page, capsys):
    folder, _, path = page
    artifact = _artifact_path()
    if artifact.exists():
        artifact.unlink()
    _browse(folder, f"--screenshot={artifact}", "--window-size=1280,3600", path.as_uri())
    pixels = imread(artifact)[..., :3]
    assert pixels.shape[:2] == (3600, 1280)
    ink = np.any(pixels < 0.9, axis=2)
    assert 0.02 < ink.mean() < 0.6  # text, tables and plots, neither blank nor a black page
    colour = np.ptp(pixels, axis=2) > 0.3  # plot lines are coloured, text is grey
    assert colour.sum() > 500
    with capsys.disabled():
        print(f"\nreport screenshot (CI artifact): {artifact}")


def test_missing_chromium_fails_with_the_install_hint(monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(pytest.fail.Exception, match="install Debian's chromium"):
        _chromium()
