"""The built-in CmmPlant made to raise what a master must refuse, for the master's tests.

The project's own FMUs never raise these, so each builder here packs a build of the plant
with a small shim as its binary (the real binary beside it, a dependency of the shim, so
that every other function is the real one's):

* :func:`build_flagging_fmu` (``flag_shim.c``): the FMI 3.0 co-simulation plant whose
  ``at_step``-th ``fmi3DoStep`` after instantiation returns with ``terminateSimulation``
  (kind ``terminate``) or ``earlyReturn`` (kind ``early_return``) set;
* :func:`build_flagging_me_fmu` (``me_flag_shim.c``): the FMI 3.0 or 2.0 model-exchange
  plant whose ``at_step``-th completed integrator step (counted from 1 after instantiation)
  asks to terminate (``completed_terminate``), or asks for Event Mode, after which the
  discrete-state update asks to terminate (``update_terminate``), defines a time event
  (``time_event``) or never stops needing another update (``no_convergence``);
* :func:`build_integer_seed_fmu` (``int_shim.c``): the FMI 3.0 co-simulation plant whose
  Int32 parameter ``noise_seed`` is declared (and served) as another FMI 3.0 integer type.
"""

import subprocess
import sys
import zipfile
from pathlib import Path

from cmmvib.cosim.errors import BuildError
from cmmvib.fmus.build import _platform_folder, c_compiler, ensure_built

__all__ = ["FLAG_KINDS", "ME_FLAG_KINDS", "INTEGER_TYPES", "build_flagging_fmu", "build_flagging_me_fmu",
           "build_integer_seed_fmu"]

HERE = Path(__file__).resolve().parent
FLAG_KINDS = {"terminate": 1, "early_return": 2}
ME_FLAG_KINDS = {"completed_terminate": 1, "update_terminate": 2, "time_event": 3, "no_convergence": 4}
#: The FMI 3.0 integer types ``int_shim.c`` serves (Int32 is the plant's own).
INTEGER_TYPES = ("Int8", "UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64")


def build_flagging_fmu(kind, at_step, out_dir):
    """The FMI 3.0 co-simulation plant raising `kind` at its `at_step`-th step.

    Returns
    -------
    pathlib.Path
        ``CmmPlant_<kind>_<at_step>.fmu`` in `out_dir`.
    """
    return _shimmed(ensure_built("CmmPlant", fmi_version=3), 3, "flag_shim.c",
                    {"FLAG_KIND": FLAG_KINDS[kind], "FLAG_AT_STEP": int(at_step)},
                    f"CmmPlant_{kind}_{at_step}", out_dir)


def build_flagging_me_fmu(kind, at_step, out_dir, fmi_version=3):
    """The model-exchange plant of `fmi_version` raising `kind` at its `at_step`-th
    completed integrator step.

    Returns
    -------
    pathlib.Path
        ``CmmPlant_me<fmi_version>_<kind>_<at_step>.fmu`` in `out_dir`.
    """
    plant = ensure_built("CmmPlant", fmi_version=fmi_version, interface="me")
    return _shimmed(plant, fmi_version, "me_flag_shim.c",
                    {"FMI_VERSION": fmi_version, "FLAG_KIND": ME_FLAG_KINDS[kind],
                     "FLAG_AT_STEP": int(at_step)},
                    f"CmmPlant_me{fmi_version}_{kind}_{at_step}", out_dir)


def build_integer_seed_fmu(type_name, out_dir):
    """The FMI 3.0 co-simulation plant whose ``noise_seed`` is a ``type_name`` parameter
    (one of :data:`INTEGER_TYPES`), set through ``fmi3Set<type_name>``.

    Returns
    -------
    pathlib.Path
        ``CmmPlant_seed_<type_name>.fmu`` in `out_dir`.
    """
    if type_name not in INTEGER_TYPES:
        raise ValueError(f"{type_name!r} is not one of {INTEGER_TYPES}")

    def declare(xml):
        old = '<Int32 name="noise_seed"'
        assert xml.count(old) == 1
        return xml.replace(old, f'<{type_name} name="noise_seed"')

    return _shimmed(ensure_built("CmmPlant", fmi_version=3), 3, "int_shim.c", {},
                    f"CmmPlant_seed_{type_name}", out_dir, edit_description=declare)


def _shimmed(plant, fmi_version, source, defines, name, out_dir, edit_description=None):
    """`plant` with the shim compiled from `source` as its binary ``CmmPlant.so``.

    The real binary goes beside it as ``CmmPlant_real_<name>.so``: a name of its own, since
    the loader takes an already loaded library of the same name (the real binary has no
    soname) for the shim's dependency, whichever folder and build it came from.
    """
    import fmpy

    if not sys.platform.startswith("linux"):  # GNU ld's flags and dladdr below
        raise BuildError(f"the flagging shims are built for Linux only, not {sys.platform}")
    folder, suffix = _platform_folder(fmi_version)
    binaries = f"binaries/{folder}"
    real_name = f"CmmPlant_real_{name}{suffix}"
    work = Path(out_dir) / f"shim_{name}"
    work.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(plant) as zf:
        real = work / real_name
        real.write_bytes(zf.read(f"{binaries}/CmmPlant{suffix}"))
        contents = {entry: zf.read(entry) for entry in zf.namelist()
                    if not entry.startswith("binaries/")}
    if edit_description is not None:
        contents["modelDescription.xml"] = edit_description(contents["modelDescription.xml"].decode()).encode()
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    shim = work / f"CmmPlant{suffix}"
    defines = dict(defines, REAL_BINARY=f'"{real_name}"')
    # --no-as-needed: the shim calls nothing of the real binary by name, and must still
    # depend on it, so that a lookup in the shim finds the real binary's other functions.
    command = [c_compiler("to build the tests' flagging shims"), "-std=c99", "-O1", "-fPIC",
               "-shared", "-Wall", "-Wextra", "-Werror",
               *[f"-D{key}={value}" for key, value in defines.items()],
               "-I", str(headers), str(HERE / source), "-o", str(shim), f"-L{work}",
               "-Wl,--no-as-needed", f"-l:{real_name}", "-Wl,-rpath,$ORIGIN", "-ldl"]
    built = subprocess.run(command, capture_output=True, text=True)
    if built.returncode != 0:
        raise BuildError(f"the flagging shim {source} did not compile:\n{built.stderr}")
    fmu = Path(out_dir) / f"{name}.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        for entry, data in contents.items():
            zf.writestr(entry, data)
        zf.write(shim, f"{binaries}/CmmPlant{suffix}")
        zf.write(real, f"{binaries}/{real_name}")
        zf.write(HERE / source, f"sources/{source}")
        zf.write(HERE / "real_library.h", "sources/real_library.h")
    return fmu
