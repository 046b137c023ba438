"""The built-in FMI 3.0 CmmPlant made to raise an fmi3DoStep flag, for the master's tests.

:func:`build_flagging_fmu` packs the built plant with ``flag_shim.c`` as its binary (the
real binary beside it, a dependency of the shim): the FMU is the plant in every call, but
its ``at_step``-th ``fmi3DoStep`` after each instantiation (counted from 1) returns with ``terminateSimulation``
(kind ``terminate``) or ``earlyReturn`` (kind ``early_return``) set. The project's own
FMUs never raise them.
"""

import os
import shutil
import subprocess
import zipfile
from pathlib import Path

from cmmvib.fmus.build import ensure_built

__all__ = ["FLAG_KINDS", "build_flagging_fmu"]

HERE = Path(__file__).resolve().parent
FLAG_KINDS = {"terminate": 1, "early_return": 2}
_BINARIES = "binaries/x86_64-linux"


def build_flagging_fmu(kind, at_step, out_dir):
    """Compile the shim for `kind` and `at_step` and pack ``CmmPlant_<kind>_<at_step>.fmu``.

    Returns
    -------
    pathlib.Path
        The ``.fmu`` in `out_dir`.
    """
    import fmpy

    plant = ensure_built("CmmPlant", fmi_version=3)
    work = Path(out_dir) / f"flagging_{kind}_{at_step}"
    work.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(plant) as zf:
        names = zf.namelist()
        real = work / "CmmPlantReal.so"
        real.write_bytes(zf.read(f"{_BINARIES}/CmmPlant.so"))
        contents = {name: zf.read(name) for name in names if not name.startswith("binaries/")}
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    shim = work / "CmmPlant.so"
    subprocess.run([cc, "-std=c99", "-O1", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror",
                    f"-DFLAG_KIND={FLAG_KINDS[kind]}", f"-DFLAG_AT_STEP={int(at_step)}",
                    "-I", str(headers), str(HERE / "flag_shim.c"), "-o", str(shim),
                    f"-L{work}", "-Wl,--no-as-needed", "-l:CmmPlantReal.so", "-Wl,-rpath,$ORIGIN", "-ldl"],
                   check=True, capture_output=True, text=True)
    fmu = Path(out_dir) / f"CmmPlant_{kind}_{at_step}.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        for name, data in contents.items():
            zf.writestr(name, data)
        zf.write(shim, f"{_BINARIES}/CmmPlant.so")
        zf.write(real, f"{_BINARIES}/CmmPlantReal.so")
        zf.write(HERE / "flag_shim.c", "sources/flag_shim.c")
    return fmu
