"""Deliberately broken third-party plant FMUs, compiled from ``broken_plant.c`` in the tests.

:func:`build_broken_fmu` compiles the C source with ``-DBROKEN_MODE=<n>`` and packs it with
a model description written here, so each kind is a separate, honest FMI 2.0
co-simulation FMU:

=============  =========================================================================
kind           what it does at step ``fail_at_step`` (Integer parameter, default 40)
=============  =========================================================================
good           nothing: a working rigid-drive plant (roles under their own names)
error_status   ``fmi2DoStep`` logs "the internal solver diverged" and returns fmi2Error
nan            the accelerometer output becomes NaN from that step on
segfault       writes through a NULL pointer (SIGSEGV)
abort          calls ``abort()`` (SIGABRT)
exit           calls ``exit(3)``: ends the whole process, as some vendor code does on an error
hang           sleeps forever inside ``fmi2DoStep``
liar           works, but its model description declares an output ``carriage_acceleration``
               (valueReference 14) the C code does not serve (fmi2GetReal returns fmi2Error)
=============  =========================================================================

Physics (all kinds): ``J w' = tau - b w`` by explicit Euler at the communication step
``h``, ``carriage_position = r theta``, ``carriage_velocity = r w``, ``accelerometer =
S r (w_k - w_{k-1}) / h``.
"""

import os
import shutil
import subprocess
import zipfile
from pathlib import Path

__all__ = ["KINDS", "DEFAULT_FAIL_AT_STEP", "build_broken_fmu", "reference_speed"]

HERE = Path(__file__).resolve().parent
KINDS = {"good": 0, "error_status": 1, "nan": 2, "segfault": 3, "hang": 4, "abort": 5, "exit": 6, "liar": 0}
DEFAULT_FAIL_AT_STEP = 40
#: Defaults of the C code (J, r, b, S).
DEFAULTS = {"total_inertia": 6.2e-3, "pulley_radius": 0.02, "viscous_damping": 8e-3,
            "accelerometer_sensitivity": 0.10197162129779283}

_VARIABLE = """    <ScalarVariable name="{name}" valueReference="{vr}" causality="{causality}" variability="{variability}"{initial}>
      <{type}{unit}{start}/>
    </ScalarVariable>
"""


def _model_description(kind, identifier):
    rows = [
        ("motor_torque", 1, "input", "continuous", "Real", "N.m", "0.0"),
        ("motor_speed", 10, "output", "continuous", "Real", "rad/s", None),
        ("carriage_position", 11, "output", "continuous", "Real", "m", None),
        ("carriage_velocity", 12, "output", "continuous", "Real", "m/s", None),
        ("accelerometer", 13, "output", "continuous", "Real", "V", None),
    ]
    if kind == "liar":
        rows.append(("carriage_acceleration", 14, "output", "continuous", "Real", "m/s2", None))
    rows += [
        ("total_inertia", 30, "parameter", "fixed", "Real", "kg.m2", repr(DEFAULTS["total_inertia"])),
        ("pulley_radius", 31, "parameter", "fixed", "Real", "m", repr(DEFAULTS["pulley_radius"])),
        ("viscous_damping", 32, "parameter", "fixed", "Real", "N.m.s/rad", repr(DEFAULTS["viscous_damping"])),
        ("accelerometer_sensitivity", 33, "parameter", "fixed", "Real", "V.s2/m",
         repr(DEFAULTS["accelerometer_sensitivity"])),
        ("fail_at_step", 40, "parameter", "fixed", "Integer", None, str(DEFAULT_FAIL_AT_STEP)),
    ]
    variables, outputs = "", ""
    for position, (name, vr, causality, variability, kind_, unit, start) in enumerate(rows, start=1):
        variables += _VARIABLE.format(
            name=name, vr=vr, causality=causality, variability=variability, type=kind_,
            initial=' initial="calculated"' if causality == "output" else "",
            unit=f' unit="{unit}"' if unit else "", start=f' start="{start}"' if start else "")
        if causality == "output":
            outputs += f'      <Unknown index="{position}" dependencies=""/>\n'
    units = "".join(f'    <Unit name="{u}"/>\n' for u in sorted({r[5] for r in rows if r[5]}))
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{identifier}" guid="{{broken-plant-{kind}}}"
  description="Deliberately broken test plant ({kind})" generationTool="cmmvib tests (hand-written C)"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{identifier}" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions>
{units}  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.00025"/>
  <ModelVariables>
{variables}  </ModelVariables>
  <ModelStructure>
    <Outputs>
{outputs}    </Outputs>
    <InitialUnknowns>
{outputs.replace(' dependencies=""', '')}    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def build_broken_fmu(kind, out_dir):
    """Compile and pack one broken plant.

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`.
    out_dir : path-like
        Folder for ``BrokenPlant_<kind>.fmu``.

    Returns
    -------
    pathlib.Path
        The ``.fmu``.
    """
    import fmpy

    identifier = f"BrokenPlant_{kind}"
    out_dir = Path(out_dir)
    work = out_dir / f"build_{kind}"
    work.mkdir(parents=True, exist_ok=True)
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    binary = work / f"{identifier}.so"
    subprocess.run([cc, "-std=c99", "-O1", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror",
                    f"-DBROKEN_MODE={KINDS[kind]}", "-I", str(headers), str(HERE / "broken_plant.c"),
                    "-o", str(binary), "-lm"], check=True, capture_output=True, text=True)
    fmu = out_dir / f"{identifier}.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", _model_description(kind, identifier))
        zf.write(binary, f"binaries/linux64/{identifier}.so")
        zf.write(HERE / "broken_plant.c", "sources/broken_plant.c")
    return fmu


def reference_speed(torques, step_s, inertia=DEFAULTS["total_inertia"], damping=DEFAULTS["viscous_damping"]):
    """Motor speed after each step for a torque sequence: the plant's Euler recursion in Python."""
    speed, out = 0.0, []
    for tau in torques:
        speed = speed + step_s * (tau - damping * speed) / inertia
        out.append(speed)
    return out
