"""Build the project's FMUs from their C sources, with no manual step.

The C sources ship inside the installed package. On first use
:func:`ensure_built` compiles a model with the machine's C compiler and
packs an FMU archive (binary, model description, sources, readme); the
result is cached under a key made from the hash of every source file, the
compiler's identity and the platform, so an edited source or another
compiler builds anew and nothing stale is ever loaded.

Variants, all from the same ``model.c`` and ``config.h`` (as the Modelica
Association's Reference-FMUs do):

* FMI 2.0 co-simulation (the default): glue ``common/fmi2Functions.c``, the
  hand-written ``modelDescription.xml``;
* FMI 3.0 co-simulation: glue ``common/fmi3Functions.c``; the FMI 3.0 model
  description is generated here from the FMI 2.0 one, which stays the single
  source of variables, units, start values and dependencies;
* FMI 3.0 and FMI 2.0 model exchange (models with continuous states:
  CmmPlant): the same glue built for model exchange (``CMMVIB_INTERFACE_ME``),
  the description adding the states and derivatives listed in the model's
  ``modelExchange.xml``.

The FMI 2.0 and 3.0 standard headers are taken from FMPy (a dependency),
which ships the Modelica Association's headers unchanged.
"""

import decimal
import hashlib
import os
import re
import platform
import shutil
import subprocess
import sys
import tempfile
import zipfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from cmmvib.cosim.errors import BuildError

__all__ = ["MODELS", "FMI_VERSIONS", "INTERFACES", "FmuSources", "model_sources", "model_description_text",
           "parameter_start_values", "exclusive_minimums", "fixed_solver_step_ns", "ensure_built", "build_fmu", "cache_dir", "source_hash",
           "fmu_file_name", "c_compiler", "compiler_identity", "CFLAGS"]

#: The models this project builds, by model identifier.
MODELS = ("CmmPlant", "ServoLoop")
#: FMI versions a model can be built for.
FMI_VERSIONS = (2, 3)
#: Interfaces: ``"cs"`` co-simulation, ``"me"`` model exchange (models with continuous states).
INTERFACES = ("cs", "me")

_HERE = Path(__file__).resolve().parent
_COMMON = _HERE / "common"
#: Compiler flags: all warnings are errors, symbols hidden unless exported by the FMI headers;
#: on Linux an undefined symbol fails the link (``-z defs``), not the first load.
CFLAGS = ["-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror", "-fvisibility=hidden"] + (
    ["-Wl,-z,defs"] if sys.platform.startswith("linux") else [])


@dataclass(frozen=True)
class FmuSources:
    """The files one model variant is built from.

    Attributes
    ----------
    name : str
        Model identifier, e.g. ``"CmmPlant"``.
    model_dir : Path
        Folder with ``config.h``, ``model.c``, ``modelDescription.xml``, ``readme.md``.
    c_files : tuple of Path
        Translation units compiled into the binary.
    headers : tuple of Path
        Project headers the sources include.
    fmi_version : int
        2 or 3.
    interface : str
        ``"cs"`` or ``"me"``.
    """

    name: str
    model_dir: Path
    c_files: tuple
    headers: tuple
    fmi_version: int = 2
    interface: str = "cs"

    @property
    def model_description(self):
        """The hand-written FMI 2.0 description: the source of every variant's description."""
        return self.model_dir / "modelDescription.xml"

    @property
    def model_exchange_additions(self):
        """``modelExchange.xml``: states and derivatives the model-exchange description adds."""
        return self.model_dir / "modelExchange.xml"

    @property
    def readme(self):
        return self.model_dir / "readme.md"

    @property
    def defines(self):
        """Preprocessor definitions selecting the glue's interface (FMI 2.0: none; its
        model-exchange unit ``fmi2FunctionsME.c`` defines its own, as FMI 2.0 archives cannot
        declare one)."""
        if self.fmi_version == 2:
            return ()
        return ("CMMVIB_INTERFACE_ME",) if self.interface == "me" else ("CMMVIB_INTERFACE_CS",)

    def all_files(self):
        """Every file whose content defines the built FMU, in a fixed order: the sources,
        the descriptions, this module (which generates descriptions and packs every archive)
        and the FMI standard headers (from FMPy: another FMPy, another build)."""
        files = tuple(self.c_files) + tuple(self.headers) + (self.model_description, self.readme)
        files += (Path(__file__).resolve(),)
        if self.interface == "me":
            files += (self.model_exchange_additions,)
        return files + _fmi_headers()


def _has_continuous_states(model_dir):
    return re.search(r"^#define HAS_CONTINUOUS_STATES\b", (model_dir / "config.h").read_text(), re.M) is not None


def model_sources(name, fmi_version=2, interface="cs"):
    """Return the :class:`FmuSources` of a built-in model variant.

    Parameters
    ----------
    name : str
        One of :data:`MODELS`.
    fmi_version : {2, 3}, optional
        FMI version of the archive.
    interface : {"cs", "me"}, optional
        Co-simulation or model exchange (models with continuous states).

    Raises
    ------
    ValueError
        If ``name`` is not a built-in model or the variant does not exist.
    """
    if name not in MODELS:
        raise ValueError(f"unknown built-in FMU {name!r}; the built-in models are {', '.join(MODELS)}")
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"FMI version {fmi_version!r} is not one of {', '.join(map(str, FMI_VERSIONS))}")
    if interface not in INTERFACES:
        raise ValueError(f"interface {interface!r} is not one of {', '.join(INTERFACES)} "
                         "(co-simulation, model exchange)")
    model_dir = _HERE / name
    if interface == "me":
        if not _has_continuous_states(model_dir):
            raise ValueError(f"{name} has no continuous states (its config.h does not define "
                             "HAS_CONTINUOUS_STATES): it is built for co-simulation only")
    glue = "fmi2Functions.c" if fmi_version == 2 else "fmi3Functions.c"
    headers = (_COMMON / "model.h", _COMMON / "glue.h", model_dir / "config.h")
    if fmi_version == 2 and interface == "me":
        headers += (_COMMON / glue,)  # included by the model-exchange unit
        glue = "fmi2FunctionsME.c"
    return FmuSources(
        name=name,
        model_dir=model_dir,
        c_files=(_COMMON / glue, model_dir / "model.c"),
        headers=headers,
        fmi_version=fmi_version,
        interface=interface,
    )


def fmu_file_name(name, fmi_version=2, interface="cs"):
    """File name of a variant's archive: ``CmmPlant.fmu``, ``CmmPlant_me.fmu``, ``CmmPlant_fmi3.fmu``,
    ``CmmPlant_fmi3_me.fmu``."""
    return name + ("_fmi3" if fmi_version == 3 else "") + ("_me" if interface == "me" else "") + ".fmu"


# ---- FMI 3.0 model description, generated from the FMI 2.0 one -------------------------

def _fixed_solver_step(model_dir):
    match = re.search(r"^#define FIXED_SOLVER_STEP\s+(\S+)", (model_dir / "config.h").read_text(), re.M)
    return match.group(1)


def _outputs_depending_on_time(sources, additions, outputs):
    """The names ``modelExchange.xml`` lists under ``OutputsDependingOnTime``, checked to be
    among ``outputs`` (the model's output names)."""
    on_time = {e.get("name") for e in additions.iterfind("OutputsDependingOnTime/Output")}
    if on_time - outputs:
        raise BuildError(f"{sources.model_exchange_additions}: OutputsDependingOnTime names "
                         f"{', '.join(sorted(on_time - outputs))}, not an output of {sources.name}")
    return on_time


def _fmi3_description(sources):
    """The FMI 3.0 ``modelDescription.xml`` of a variant, as an :class:`ET.Element`.

    The conversion is mechanical: ``guid`` becomes ``instantiationToken``,
    ``ScalarVariable`` + ``Real``/``Integer`` become ``Float64``/``Int32``, an
    independent ``time`` variable (value reference 0) is added, and the
    ``ModelStructure`` refers to value references instead of indices.
    """
    root2 = ET.parse(sources.model_description).getroot()
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0",
        "modelName": root2.get("modelName"),
        "instantiationToken": root2.get("guid"),
        "description": root2.get("description"),
        "generationTool": root2.get("generationTool").replace("hand-written", "generated by fmus/build.py from the "
                                                              "hand-written FMI 2.0"),
        "version": root2.get("version"),
        "variableNamingConvention": root2.get("variableNamingConvention"),
    })
    cs2 = root2.find("CoSimulation")
    common = {"modelIdentifier": cs2.get("modelIdentifier"), "canGetAndSetFMUState": cs2.get("canGetAndSetFMUstate"),
              "canSerializeFMUState": cs2.get("canSerializeFMUstate")}
    additions = None
    if sources.interface == "me":
        additions = ET.parse(sources.model_exchange_additions).getroot()
        ET.SubElement(root, "ModelExchange", {**common, "needsCompletedIntegratorStep": "true",
                                              "providesEvaluateDiscreteStates": "false"})
    else:
        ET.SubElement(root, "CoSimulation", {
            **common,
            "canHandleVariableCommunicationStepSize": cs2.get("canHandleVariableCommunicationStepSize"),
            "fixedInternalStepSize": _fixed_solver_step(sources.model_dir),
            "hasEventMode": "false",
            "providesIntermediateUpdate": "false",
            "canReturnEarlyAfterIntermediateUpdate": "false",
        })
    units = ET.SubElement(root, "UnitDefinitions")
    unit_elements = list(root2.find("UnitDefinitions"))
    if additions is not None:
        unit_elements += list(additions.find("UnitDefinitions"))
    for unit in sorted(unit_elements, key=lambda u: u.get("name")):
        units.append(unit)
    root.append(root2.find("LogCategories"))
    root.append(root2.find("DefaultExperiment"))
    variables = ET.SubElement(root, "ModelVariables")
    ET.SubElement(variables, "Float64", {"name": "time", "valueReference": "0", "causality": "independent",
                                         "variability": "continuous", "description": "Simulation time"})
    scalars = list(root2.iter("ScalarVariable"))
    types = {"Real": "Float64", "Integer": "Int32"}
    for sv in scalars:
        kind = next(iter(sv))
        attributes = {key: sv.get(key) for key in ("name", "valueReference", "causality", "variability",
                                                   "initial", "description") if sv.get(key) is not None}
        attributes.update(kind.attrib)
        ET.SubElement(variables, types[kind.tag], attributes)
    derivatives = []
    if additions is not None:
        for element in additions.find("ModelVariables"):
            variables.append(element)
            if element.get("derivative") is not None:
                derivatives.append(element)
    structure = ET.SubElement(root, "ModelStructure")
    vr_of_index = {str(i + 1): sv.get("valueReference") for i, sv in enumerate(scalars)}
    # In model exchange an output's knowns are its inputs, the continuous states and time (the
    # importer sets those): every output depends on the states, and the outputs
    # modelExchange.xml names on time (value reference 0).
    states = sorted({int(e.get("derivative")) for e in derivatives})
    name_of_index = {str(i + 1): sv.get("name") for i, sv in enumerate(scalars)}
    on_time = set() if additions is None else _outputs_depending_on_time(
        sources, additions, {name_of_index[u.get("index")] for u in root2.find("ModelStructure").find("Outputs")})
    for unknown in root2.find("ModelStructure").find("Outputs"):
        inputs = [int(vr_of_index[i]) for i in (unknown.get("dependencies") or "").split()]
        time = {0} if name_of_index[unknown.get("index")] in on_time else set()
        dependencies = " ".join(str(vr) for vr in sorted(set(inputs) | set(states) | time))
        ET.SubElement(structure, "Output", {"valueReference": vr_of_index[unknown.get("index")],
                                            "dependencies": dependencies})
    for element in derivatives:
        ET.SubElement(structure, "ContinuousStateDerivative", {"valueReference": element.get("valueReference")})
    initial = [vr_of_index[u.get("index")] for u in root2.find("ModelStructure").find("InitialUnknowns")]
    by_vr = {v.get("valueReference"): v for v in variables}
    for element in derivatives:
        state = by_vr[element.get("derivative")]
        if state.get("initial", "calculated") != "exact" and state.get("valueReference") not in initial:
            initial.append(state.get("valueReference"))
    initial += [e.get("valueReference") for e in derivatives]
    for vr in initial:
        ET.SubElement(structure, "InitialUnknown", {"valueReference": vr})
    return root


def _fmi2_me_description(sources):
    """The FMI 2.0 model-exchange ``modelDescription.xml``: the hand-written one with
    ``ModelExchange`` instead of ``CoSimulation`` and the states and derivatives of
    ``modelExchange.xml`` appended (``derivative`` by index, ``ModelStructure/Derivatives``)."""
    root = ET.parse(sources.model_description).getroot()
    additions = ET.parse(sources.model_exchange_additions).getroot()
    cs = root.find("CoSimulation")
    me = ET.Element("ModelExchange", {
        "modelIdentifier": cs.get("modelIdentifier"), "completedIntegratorStepNotNeeded": "false",
        **{k: cs.get(k) for k in ("canGetAndSetFMUstate", "canSerializeFMUstate", "canNotUseMemoryManagementFunctions",
                                  "canBeInstantiatedOnlyOncePerProcess")}})
    for child in cs:
        me.append(child)
    position = list(root).index(cs)
    root.remove(cs)
    root.insert(position, me)
    units = root.find("UnitDefinitions")
    merged = sorted(list(units) + list(additions.find("UnitDefinitions")), key=lambda u: u.get("name"))
    for unit in list(units):
        units.remove(unit)
    units.extend(merged)
    variables = root.find("ModelVariables")
    index_of = {sv.get("valueReference"): i + 1 for i, sv in enumerate(variables.iter("ScalarVariable"))}
    derivatives = []
    for element in additions.find("ModelVariables"):
        sv = ET.SubElement(variables, "ScalarVariable", {
            key: element.get(key) for key in ("name", "valueReference", "causality", "variability", "initial",
                                              "description") if element.get(key) is not None})
        real = {"unit": element.get("unit")} if element.get("unit") else {}
        if element.get("derivative") is not None:
            real["derivative"] = str(index_of[element.get("derivative")])
            derivatives.append(len(index_of) + 1)
        ET.SubElement(sv, "Real", real)
        index_of[element.get("valueReference")] = len(index_of) + 1
    # The independent variable, declared (FMI 2.0 makes it implicit otherwise, and an implicit
    # variable has no index to list among an output's dependencies); last, so that the indices
    # above keep their numbers, and value reference 0, as in the FMI 3.0 descriptions.
    time_index = len(index_of) + 1
    ET.SubElement(ET.SubElement(variables, "ScalarVariable", {
        "name": "time", "valueReference": "0", "causality": "independent", "variability": "continuous",
        "description": "Simulation time"}), "Real")
    structure = root.find("ModelStructure")
    states = {int(sv.find("Real").get("derivative")) for sv in variables.iter("ScalarVariable")
              if sv.find("Real") is not None and sv.find("Real").get("derivative")}
    # In model exchange an output's knowns are its inputs, the continuous states and time (the
    # importer sets those): every output depends on the states, and the outputs
    # modelExchange.xml names on time.
    name_of_index = {str(i + 1): sv.get("name") for i, sv in enumerate(variables.iter("ScalarVariable"))}
    on_time = _outputs_depending_on_time(sources, additions, {name_of_index[u.get("index")]
                                                              for u in structure.find("Outputs")})
    for unknown in structure.find("Outputs"):
        inputs = {int(i) for i in (unknown.get("dependencies") or "").split()}
        time = {time_index} if name_of_index[unknown.get("index")] in on_time else set()
        unknown.set("dependencies", " ".join(str(i) for i in sorted(inputs | states | time)))
    # FMI 2.0 cannot declare the define that selects model exchange: its sources list the
    # unit that defines it (fmi2FunctionsME.c).
    for file in me.iter("File"):
        if file.get("name") == "fmi2Functions.c":
            file.set("name", "fmi2FunctionsME.c")
    derivative_element = ET.Element("Derivatives")
    for index in derivatives:
        ET.SubElement(derivative_element, "Unknown", {"index": str(index)})
    structure.insert(list(structure).index(structure.find("Outputs")) + 1, derivative_element)
    initial = structure.find("InitialUnknowns")
    listed = {int(u.get("index")) for u in initial}
    wanted = sorted(listed | states | set(derivatives))
    for unknown in list(initial):
        initial.remove(unknown)
    for index in wanted:
        ET.SubElement(initial, "Unknown", {"index": str(index)})
    return root


def _fmi3_build_description(sources):
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    configuration = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": sources.name})
    file_set = ET.SubElement(configuration, "SourceFileSet", {"language": "C99"})
    for path in sources.c_files:
        ET.SubElement(file_set, "SourceFile", {"name": path.name})
    for define in sources.defines:
        ET.SubElement(file_set, "PreprocessorDefinition", {"name": define})
    return root


def _to_bytes(root):
    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def model_description_text(sources):
    """The ``modelDescription.xml`` bytes of a variant (FMI 2.0 CS: the file itself; others: generated)."""
    if sources.fmi_version == 2:
        if sources.interface == "cs":
            return sources.model_description.read_bytes()
        return _to_bytes(_fmi2_me_description(sources))
    return _to_bytes(_fmi3_description(sources))


@lru_cache(maxsize=None)
def _parameter_start_items(name):
    root = ET.fromstring(model_sources(name).model_description.read_bytes())
    items = []
    for variable in root.iter("ScalarVariable"):
        real = variable.find("Real")
        if variable.get("causality") == "parameter" and real is not None and real.get("start"):
            items.append((variable.get("name"), float(real.get("start"))))
    return tuple(items)


def parameter_start_values(name):
    """``{parameter name: start value}`` of a built-in model, from its model description.

    The description is read once per process; each call returns a new dict, so that a caller
    may edit its copy without changing the defaults other callers read.

    Parameters
    ----------
    name : str
        One of :data:`MODELS`.
    """
    return dict(_parameter_start_items(name))


#: How ``model.c`` refuses a parameter's lower bound itself: ``SET_CHECKED(name, lo, hi, 1)``
#: and ``checkRange(comp, "name", value, lo, hi, 1)`` (CmmPlant; the last argument is
#: ``openLow``), ``positive(comp, "name", ...)`` (ServoLoop: above 0, no upper bound).
_EXCLUSIVE_MINIMUM = (
    re.compile(r"\bSET_CHECKED\(\s*(?P<name>\w+)\s*,\s*(?P<low>[^,()]+?)\s*,\s*(?P<high>[^,()]+?)\s*,\s*1\s*\)"),
    re.compile(r"\bcheckRange\(\s*comp\s*,\s*\"(?P<name>\w+)\"\s*,\s*value\s*,\s*(?P<low>[^,()]+?)\s*,"
               r"\s*(?P<high>[^,()]+?)\s*,\s*1\s*\)"),
    re.compile(r"\bpositive\(\s*comp\s*,\s*\"(?P<name>\w+)\""),
)


@lru_cache(maxsize=None)
def _exclusive_minimum_items(name):
    path = model_sources(name).model_dir / "model.c"
    items = {}
    for pattern in _EXCLUSIVE_MINIMUM:
        for match in pattern.finditer(path.read_text()):
            bounds = match.groupdict()
            try:
                low = float(bounds.get("low") or 0.0)
                high = None if bounds.get("high") is None else float(bounds["high"])
            except ValueError:
                raise ValueError(f"{path}: the bounds of '{match.group(0)}' are not numbers") from None
            items[match.group("name")] = (low, high)
    return tuple(items.items())


def exclusive_minimums(name):
    """``{parameter: (low, high)}`` of a built-in model: the parameters whose setter in its
    ``model.c`` refuses ``low`` itself, so that they take values in ``(low, high]``
    (``high`` None: no upper bound), read from that C source, the one place that says so.

    FMI 2.0 has no exclusive bound, so the model description can only say ``min="0"`` for
    a mass that must not be 0; the scenario loader refuses such values up front, naming
    the key, instead of the FMU at set-up.

    Parameters
    ----------
    name : str
        One of :data:`MODELS`.
    """
    return dict(_exclusive_minimum_items(name))


@lru_cache(maxsize=None)
def fixed_solver_step_ns(name):
    """The fixed solver step of a built-in model's co-simulation FMU [ns], from its
    ``config.h`` (``FIXED_SOLVER_STEP``): a communication step must be a whole number of
    them (the FMU refuses another at its first step).

    Parameters
    ----------
    name : str
        One of :data:`MODELS`.
    """
    text = _fixed_solver_step(model_sources(name).model_dir)
    step_ns = decimal.Decimal(text) * 10**9  # (exact: 6.25e-5 * 1e9 in floats is 62500 only by luck)
    if not (step_ns >= 1 and step_ns == step_ns.to_integral_value()):
        raise ValueError(f"{name}/config.h: FIXED_SOLVER_STEP {text} is not a whole number of nanoseconds")
    return int(step_ns)


def _fmi_header_dir():
    import fmpy

    path = Path(fmpy.__file__).resolve().parent / "c-code"
    for header in ("fmi2Functions.h", "fmi3Functions.h"):
        if not (path / header).is_file():
            raise BuildError(f"the FMI standard header {header} was not found in {path}; reinstall fmpy")
    return path


@lru_cache(maxsize=None)
def _fmi_headers():
    """The FMI 2.0 and 3.0 standard headers the glue includes (part of the cache key)."""
    folder = _fmi_header_dir()
    return tuple(sorted(folder.glob("fmi2*.h")) + sorted(folder.glob("fmi3*.h")))


def c_compiler(purpose="to build the CmmPlant and ServoLoop FMUs"):
    """The C compiler used for the FMUs and the identifier's kernel: ``$CC``, cc, gcc or clang.

    Raises
    ------
    BuildError
        If none is found (the message says what it was needed for).
    """
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise BuildError(
            f"no C compiler found (tried $CC, cc, gcc, clang): install one (e.g. apt-get install gcc) "
            f"{purpose}"
        )
    return cc



@lru_cache(maxsize=None)
def compiler_identity(cc):
    """First line of ``cc --version``: part of every build's cache key."""
    # `cc --version` is a subprocess: asked once per compiler and process, not on every
    # ensure_built call (tests and runs call it for every FMU instance).
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30, check=False)
    except OSError as exc:
        raise BuildError(f"the C compiler {cc!r} cannot be run: {exc}") from exc
    return (out.stdout or out.stderr).splitlines()[0] if (out.stdout or out.stderr) else cc


def _platform_folder(fmi_version=2):
    machine = platform.machine().lower()
    bits = "64" if sys.maxsize > 2**32 else "32"
    if sys.platform.startswith("linux"):
        system, suffix = "linux", ".so"
    elif sys.platform == "darwin":
        system, suffix = "darwin", ".dylib"
    else:
        raise BuildError(f"building FMUs on {sys.platform}/{machine} is not supported (Linux and macOS are)")
    if fmi_version == 2:
        return f"{system}{bits}", suffix
    # FMI 3.0 platform tuple: <arch>-<sys>
    arch = {"amd64": "x86_64", "arm64": "aarch64"}.get(machine, machine)
    return f"{arch}-{system}", suffix


def source_hash(name, cc=None, *, fmi_version=2, interface="cs"):
    """Hash of a model variant's sources, the compiler identity and the platform.

    Parameters
    ----------
    name : str
        Model identifier.
    cc : str, optional
        Compiler; found as :func:`ensure_built` would when omitted.
    fmi_version, interface : optional
        The variant (see :func:`model_sources`).

    Returns
    -------
    str
        16 hexadecimal digits.
    """
    sources = model_sources(name, fmi_version, interface)
    digest = hashlib.sha256()
    digest.update(f"fmi{fmi_version}-{interface}-{' '.join(sources.defines)}".encode())
    for path in sources.all_files():
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    cc = cc or c_compiler()
    digest.update(compiler_identity(cc).encode())
    digest.update(" ".join(CFLAGS).encode())
    digest.update(platform.machine().encode())
    digest.update(sys.platform.encode())
    return digest.hexdigest()[:16]


def cache_dir():
    """Folder of the FMU build cache: ``$CMMVIB_CACHE`` or ``~/.cache/cmmvib``, then ``fmus``."""
    base = os.environ.get("CMMVIB_CACHE")
    if base:
        return Path(base) / "fmus"
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "cmmvib" / "fmus"


def build_fmu(name, out_path, cc=None, *, fmi_version=2, interface="cs"):
    """Compile one model variant and write its ``.fmu`` archive.

    Parameters
    ----------
    name : str
        Model identifier (one of :data:`MODELS`).
    out_path : path-like
        The ``.fmu`` file to write (its folder must exist).
    cc : str, optional
        C compiler; ``$CC``, ``cc``, ``gcc`` or ``clang`` when omitted.
    fmi_version : {2, 3}, optional
        FMI version (default 2).
    interface : {"cs", "me"}, optional
        Co-simulation (default) or model exchange (CmmPlant).

    Returns
    -------
    Path
        ``out_path``.

    Raises
    ------
    BuildError
        When no compiler is found or compilation fails (the compiler's
        messages are included).
    """
    sources = model_sources(name, fmi_version, interface)
    cc = cc or c_compiler()
    folder, suffix = _platform_folder(fmi_version)
    out_path = Path(out_path)
    with tempfile.TemporaryDirectory(prefix=f"cmmvib-build-{name}-") as tmp:
        binary = Path(tmp) / f"{name}{suffix}"
        cmd = [cc, *CFLAGS, *[f"-D{d}" for d in sources.defines],
               "-I", str(sources.model_dir), "-I", str(_COMMON), "-I", str(_fmi_header_dir()),
               *[str(p) for p in sources.c_files], "-o", str(binary), "-lm"]
        try:
            result = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
        except OSError as exc:
            raise BuildError(f"the C compiler {cc!r} cannot be run: {exc}") from exc
        if result.returncode != 0:
            raise BuildError(
                f"building the {name} FMU failed (exit {result.returncode}):\n{' '.join(cmd)}\n"
                f"{result.stderr.strip()}"
            )
        tmp_fmu = Path(tmp) / f"{name}.fmu"
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("modelDescription.xml", model_description_text(sources))
            zf.write(binary, f"binaries/{folder}/{name}{suffix}")
            for path in sources.c_files + sources.headers:
                zf.write(path, f"sources/{path.name}")
            if fmi_version == 3:
                zf.writestr("sources/buildDescription.xml", _to_bytes(_fmi3_build_description(sources)))
            zf.write(sources.readme, "documentation/readme.md")
        shutil.copyfile(tmp_fmu, out_path)
    return out_path


def ensure_built(name, cc=None, *, fmi_version=2, interface="cs"):
    """Return the path of a built-in model variant's ``.fmu``, building it if needed.

    The archive is cached by :func:`source_hash`; concurrent callers (test
    workers, parallel runs) each build into a temporary file and rename it
    into place atomically, so a half-written FMU is never loaded.

    Parameters
    ----------
    name : str
        Model identifier (one of :data:`MODELS`).
    cc : str, optional
        C compiler to use.
    fmi_version : {2, 3}, optional
        FMI version (default 2).
    interface : {"cs", "me"}, optional
        Co-simulation (default) or model exchange (CmmPlant only).

    Returns
    -------
    Path
        The cached ``.fmu`` (FMI 2.0 co-simulation by default).
    """
    model_sources(name, fmi_version, interface)  # a clear ValueError for a variant that does not exist
    cc = cc or c_compiler()
    target_dir = cache_dir() / source_hash(name, cc, fmi_version=fmi_version, interface=interface)
    target = target_dir / fmu_file_name(name, fmi_version, interface)
    if target.is_file():
        return target
    try:
        target_dir.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{name}-", suffix=".fmu", dir=target_dir)
    except OSError as exc:
        raise BuildError(
            f"the FMU build cache {target_dir} cannot be written ({exc.strerror or exc}): set CMMVIB_CACHE "
            f"to a folder you can write (now {os.environ.get('CMMVIB_CACHE') or 'unset'}; without it the "
            "cache is $XDG_CACHE_HOME/cmmvib, or ~/.cache/cmmvib)") from exc
    os.close(fd)
    try:
        build_fmu(name, tmp_name, cc, fmi_version=fmi_version, interface=interface)
        os.replace(tmp_name, target)
    finally:
        if os.path.exists(tmp_name):
            os.unlink(tmp_name)
    return target
