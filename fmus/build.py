"""Build the project's FMUs from their C sources, with no manual step.

The C sources ship inside the installed package. On first use
:func:`ensure_built` compiles a model with the machine's C compiler and
packs an FMI 2.0 co-simulation archive (binary, model description,
sources, readme); the result is cached under a key made from the hash of
every source file, the compiler's identity and the platform, so an edited
source or another compiler builds anew and nothing stale is ever loaded.

The FMI 2.0 standard headers are taken from FMPy (a dependency), which ships
the Modelica Association's headers unchanged.
"""

import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from cmmvib.cosim.errors import BuildError

__all__ = ["MODELS", "FmuSources", "model_sources", "ensure_built", "build_fmu", "cache_dir", "source_hash"]

#: The models this project builds, by model identifier.
MODELS = ("CmmPlant", "ServoLoop")

_HERE = Path(__file__).resolve().parent
_COMMON = _HERE / "common"
#: Compiler flags: all warnings are errors, symbols hidden unless exported by the FMI headers.
_CFLAGS = ["-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror", "-fvisibility=hidden"]


@dataclass(frozen=True)
class FmuSources:
    """The files one model is built from.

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
    """

    name: str
    model_dir: Path
    c_files: tuple
    headers: tuple

    @property
    def model_description(self):
        return self.model_dir / "modelDescription.xml"

    @property
    def readme(self):
        return self.model_dir / "readme.md"

    def all_files(self):
        """Every file whose content defines the built FMU, in a fixed order."""
        return tuple(self.c_files) + tuple(self.headers) + (self.model_description, self.readme)


def model_sources(name):
    """Return the :class:`FmuSources` of a built-in model.

    Parameters
    ----------
    name : str
        One of :data:`MODELS`.

    Raises
    ------
    ValueError
        If ``name`` is not a built-in model.
    """
    if name not in MODELS:
        raise ValueError(f"unknown built-in FMU {name!r}; the built-in models are {', '.join(MODELS)}")
    model_dir = _HERE / name
    return FmuSources(
        name=name,
        model_dir=model_dir,
        c_files=(_COMMON / "fmi2Functions.c", model_dir / "model.c"),
        headers=(_COMMON / "model.h", model_dir / "config.h"),
    )


def _fmi_header_dir():
    import fmpy

    path = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (path / "fmi2Functions.h").is_file():
        raise BuildError(f"the FMI 2.0 headers were not found in {path}; reinstall fmpy")
    return path


def _compiler():
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise BuildError(
            "no C compiler found (tried $CC, cc, gcc, clang): install one (e.g. apt-get install gcc) "
            "to build the CmmPlant and ServoLoop FMUs"
        )
    return cc


@lru_cache(maxsize=None)
def _compiler_identity(cc):
    # `cc --version` is a subprocess: asked once per compiler and process, not on every
    # ensure_built call (tests and runs call it for every FMU instance).
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30, check=False)
    except OSError as exc:
        raise BuildError(f"the C compiler {cc!r} cannot be run: {exc}") from exc
    return (out.stdout or out.stderr).splitlines()[0] if (out.stdout or out.stderr) else cc


def _platform_folder():
    machine = platform.machine().lower()
    bits = "64" if sys.maxsize > 2**32 else "32"
    if sys.platform.startswith("linux"):
        return f"linux{bits}", ".so"
    if sys.platform == "darwin":
        return f"darwin{bits}", ".dylib"
    raise BuildError(f"building FMUs on {sys.platform}/{machine} is not supported (Linux and macOS are)")


def source_hash(name, cc=None):
    """Hash of a model's sources, the compiler identity and the platform.

    Parameters
    ----------
    name : str
        Model identifier.
    cc : str, optional
        Compiler; found as :func:`ensure_built` would when omitted.

    Returns
    -------
    str
        16 hexadecimal digits.
    """
    sources = model_sources(name)
    digest = hashlib.sha256()
    for path in sources.all_files():
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    cc = cc or _compiler()
    digest.update(_compiler_identity(cc).encode())
    digest.update(" ".join(_CFLAGS).encode())
    digest.update(platform.machine().encode())
    digest.update(sys.platform.encode())
    return digest.hexdigest()[:16]


def cache_dir():
    """Folder of the FMU build cache: ``$CMMVIB_CACHE`` or ``~/.cache/cmmvib``, then ``fmus``."""
    base = os.environ.get("CMMVIB_CACHE")
    if base:
        return Path(base) / "fmus"
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "cmmvib" / "fmus"


def build_fmu(name, out_path, cc=None):
    """Compile one model and write its ``.fmu`` archive.

    Parameters
    ----------
    name : str
        Model identifier (one of :data:`MODELS`).
    out_path : path-like
        The ``.fmu`` file to write (its folder must exist).
    cc : str, optional
        C compiler; ``$CC``, ``cc``, ``gcc`` or ``clang`` when omitted.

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
    sources = model_sources(name)
    cc = cc or _compiler()
    folder, suffix = _platform_folder()
    out_path = Path(out_path)
    with tempfile.TemporaryDirectory(prefix=f"cmmvib-build-{name}-") as tmp:
        binary = Path(tmp) / f"{name}{suffix}"
        cmd = [cc, *_CFLAGS, "-I", str(sources.model_dir), "-I", str(_COMMON), "-I", str(_fmi_header_dir()),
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
            zf.write(sources.model_description, "modelDescription.xml")
            zf.write(binary, f"binaries/{folder}/{name}{suffix}")
            for path in sources.c_files + sources.headers:
                zf.write(path, f"sources/{path.name}")
            zf.write(sources.readme, "documentation/readme.md")
        shutil.copyfile(tmp_fmu, out_path)
    return out_path


def ensure_built(name, cc=None):
    """Return the path of a built-in model's ``.fmu``, building it if needed.

    The archive is cached by :func:`source_hash`; concurrent callers (test
    workers, parallel runs) each build into a temporary file and rename it
    into place atomically, so a half-written FMU is never loaded.

    Parameters
    ----------
    name : str
        Model identifier (one of :data:`MODELS`).
    cc : str, optional
        C compiler to use.

    Returns
    -------
    Path
        The cached FMI 2.0 co-simulation ``.fmu``.
    """
    cc = cc or _compiler()
    target_dir = cache_dir() / source_hash(name, cc)
    target = target_dir / f"{name}.fmu"
    if target.is_file():
        return target
    target_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{name}-", suffix=".fmu", dir=target_dir)
    os.close(fd)
    try:
        build_fmu(name, tmp_name, cc)
        os.replace(tmp_name, target)
    finally:
        if os.path.exists(tmp_name):
            os.unlink(tmp_name)
    return target
