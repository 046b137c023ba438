"""The built wheel installs everything under the one ``cmmvib`` namespace.

A fresh virtual environment gets the wheel built from this checkout; its
site-packages must then hold ``cmmvib`` and its dist-info and nothing else
(nothing generic such as ``cli`` or ``cosim``), every subpackage must import
from there, and the installed console script must work from a folder outside
the checkout. The dependencies come from the environment running the tests,
without downloading anything: a folder of links to every entry of its
site-packages folders (``site.getsitepackages()``, the base interpreter's too
for a virtualenv made with ``--system-site-packages``, and the user site) except
cmmvib's own, put on the new environment's path by a ``.pth`` line. Leaving
cmmvib out matters: ``cmmvib`` is a namespace package, so a second ``cmmvib``
folder on the path would quietly supply any subpackage the wheel lacks.
``system_site_packages`` would not do either: from inside a virtualenv it
exposes the base interpreter's packages, not the virtualenv's.
"""

import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    import shutil

    out = tmp_path_factory.mktemp("wheel")
    # build from a clean copy: a stale build/ folder in the checkout must not leak into the wheel
    source = tmp_path_factory.mktemp("source") / "cmmvib"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(".git", "build", "dist", "*.egg-info", "__pycache__",
                                                                 ".pytest_cache", "out", "runs"))
    done = subprocess.run([sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(out),
                           str(source)], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
    wheels = list(out.glob("cmmvib-*.whl"))
    assert len(wheels) == 1
    return wheels[0]


def test_wheel_has_only_the_cmmvib_namespace(wheel):
    with zipfile.ZipFile(wheel) as zf:
        tops = {n.split("/")[0] for n in zf.namelist()}
    assert tops == {"cmmvib", f"{wheel.name.split('-')[0]}-{wheel.name.split('-')[1]}.dist-info"}
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
    assert "cmmvib/fmus/CmmPlant/model.c" in names
    assert "cmmvib/fmus/common/fmi2Functions.c" in names
    assert "cmmvib/ident/udls_kernel.c" in names  # the identifier's kernel builds on first use
    assert "cmmvib/controller/controller_kernel.c" in names  # and the controller's
    assert "cmmvib/cosim/native_loop.c" in names  # and the master's inner loop


def _link_dependencies(folder):
    """A folder linking every entry of this interpreter's site-packages folders but cmmvib's."""
    import site as site_module

    folder.mkdir()
    sources = list(site_module.getsitepackages())
    if site_module.ENABLE_USER_SITE:
        sources.append(site_module.getusersitepackages())
    for source in map(Path, sources):
        if not source.is_dir():
            continue
        for entry in source.iterdir():
            name = entry.name
            if (name.startswith(("cmmvib", "__editable__")) or name.endswith(".pth") or name == "__pycache__"
                    or (folder / name).exists()):
                continue  # cmmvib's own (installed or editable) and path hooks stay out; first one wins
            (folder / name).symlink_to(entry)
    return folder


def test_wheel_in_a_fresh_virtualenv(wheel, tmp_path):
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(system_site_packages=False, with_pip=False, symlinks=True).create(env_dir)
    python = env_dir / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    assert not any(site.iterdir())  # a fresh environment: nothing in it yet
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps",
                    "--no-index", "--quiet", str(wheel)], check=True, capture_output=True, text=True)
    # only now the dependencies (with them visible, pip would find the running
    # environment's own cmmvib, a non-editable install in .ci/run, and install nothing)
    dependencies = _link_dependencies(tmp_path / "dependencies")
    (site / "_test_dependencies.pth").write_text(f"{dependencies}\n")
    dist_info = "-".join(wheel.name.split("-")[:2]) + ".dist-info"
    installed = {p.name for p in site.iterdir()} - {"_test_dependencies.pth"}
    assert installed == {"cmmvib", dist_info}
    with zipfile.ZipFile(wheel) as zf:
        subpackages = sorted({n.split("/")[1] for n in zf.namelist() if n.startswith("cmmvib/") and n.count("/") >= 2})
    assert {"cli", "cosim", "controller", "ident", "fmus", "report", "calibrate", "scenarios"} <= set(subpackages)
    # where each subpackage is imported from: the folder of its package
    probe = ("import importlib\n"
             f"for name in {subpackages!r}:\n"
             "    print(list(importlib.import_module('cmmvib.' + name).__path__)[0])\n")
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    out = subprocess.run([str(env_dir / "bin" / "cmmvib"), "--version"], cwd=outside, check=True,
                         capture_output=True, text=True).stdout
    assert "cmmvib, version" in out
    where = subprocess.run([str(python), "-c", probe], cwd=outside, check=True, capture_output=True,
                           text=True).stdout.split()
    assert len(where) == len(subpackages) and all(w.startswith(str(site)) for w in where), where
    # the main job runs on its built-in default (the paper's scenario), from anywhere
    run = subprocess.run([str(env_dir / "bin" / "cmmvib"), "run", "--out", str(tmp_path / "run")], cwd=outside,
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert "# J(s) table: paper_table2" in run.stdout
    assert (tmp_path / "run" / "j_table.json").is_file() and (tmp_path / "run" / "none.mcap").stat().st_size > 0
