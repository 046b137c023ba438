"""Scenario text and run helpers shared by the third-party, mapping, isolation and validate tests."""

import zipfile

from click.testing import CliRunner

from cmmvib.cli.main import cli

__all__ = ["SMALL", "BROKEN_PLANT_YAML", "FINE_STEP_S", "write_scenario", "run_cli", "edited_fmu"]

FINE_STEP_S = 0.00025

#: 0.75 s: a rest, one move of 0.25 s and a dwell (3000 fine steps).
SMALL = """\
schema_version: 1
name: small
timing: {initial_rest: 0.25}
motion:
  moves:
    - {direction: +X, command: 2.0, duration: 0.25, dwell: 0.25}
logging: {block_steps: 16}
"""

#: The broken plants use the role names; they have no arm-extension input.
BROKEN_PLANT_YAML = """\
plant:
  fmu: {fmu}
  isolate: {isolate}
  step_timeout: {timeout}
  mapping: {{arm_extension: null}}
  parameters: {{fail_at_step: {fail_at}}}
"""


def write_scenario(tmp_path, text, name="scenario.yaml"):
    """Write a scenario file and return its path."""
    path = tmp_path / name
    path.write_text(text)
    return path


def run_cli(*args):
    """``cmmvib ARGS`` in-process (CliRunner); returns the click result."""
    return CliRunner().invoke(cli, [str(a) for a in args])


def edited_fmu(source, path, *edits):
    """A copy of the FMU ``source`` at ``path`` whose ``modelDescription.xml`` has each
    ``(old, new)`` of ``edits`` replaced (each must occur); returns ``path``."""
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                for old, new in edits:
                    assert old in text, f"{old!r} is not in the model description of {source}"
                    text = text.replace(old, new)
                data = text.encode()
            zout.writestr(item, data)
    return path


def fmu_without_binaries(source, path, extra=None):
    """A copy of the FMU ``source`` at ``path`` without its ``binaries/`` folder (an archive
    for another platform, or none), plus the members ``extra`` ``{name: bytes}``; returns
    ``path``."""
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(path, "w") as zout:
        for item in zin.infolist():
            if not item.filename.startswith("binaries/"):
                zout.writestr(item, zin.read(item.filename))
        for name, data in (extra or {}).items():
            zout.writestr(name, data)
    return path
