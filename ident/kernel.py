"""The project's C kernels, built on first use and called by ctypes.

Three kernels: the identifier's UDU^T update (``udls_kernel.c``, :func:`udls_update`), the
controller's per-sample arithmetic (``controller/controller_kernel.c``,
:mod:`cmmvib.controller.kernel`) and the master's inner loop (``cosim/native_loop.c``,
:mod:`cmmvib.cosim.native`).
Each library is compiled like the FMUs (:func:`cmmvib.fmus.build.c_compiler`, the same
flags) into the build cache, ``$CMMVIB_CACHE/kernels`` (default
``~/.cache/cmmvib/kernels``), under a name that hashes the source, the compiler and the
platform, so that an edited source or another compiler builds afresh. Several processes
may build at once: each writes its own temporary file and renames it into place.
"""

import ctypes
import hashlib
import os
import platform
import subprocess
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

from cmmvib.cosim.errors import BuildError
from cmmvib.fmus.build import CFLAGS, c_compiler, cache_dir, compiler_identity

__all__ = ["SOURCE", "library_path", "load_library", "udls_update"]

#: The C source of the identifier's kernel.
SOURCE = Path(__file__).with_name("udls_kernel.c")
# Bit-for-bit the arithmetic of the Python loops it replaced: no fused multiply-add.
# -O3 (the last -O wins) vectorises the kernels' element-wise loops, such as the rows of
# the law's matrix products and the QR step's reflections: a fifth off the closed-loop
# check. It keeps IEEE arithmetic: without -ffast-math GCC does not reassociate, and the
# sums it vectorises it folds in their sequential order, so the results stay bit for bit
# those of -O2.
_FLAGS = [*CFLAGS, "-O3", "-ffp-contract=off", "-fvisibility=default"]


def _purpose(source):
    return f"to build the kernel {source.parent.name}/{source.name}"


def library_path(cc=None, source=None):
    """Where a kernel's shared library is (or will be) in the build cache.

    `source` defaults to the identifier's kernel, :data:`SOURCE`.
    """
    source = Path(source or SOURCE)
    cc = cc or c_compiler(_purpose(source))
    digest = hashlib.sha256(source.read_bytes())
    for part in (compiler_identity(cc), " ".join(_FLAGS), platform.machine(), sys.platform):
        digest.update(part.encode())
    suffix = ".dylib" if sys.platform == "darwin" else ".so"
    stem = source.stem.removesuffix("_kernel")
    return cache_dir().parent / "kernels" / f"{stem}-{digest.hexdigest()[:16]}{suffix}"


def _build(cc, target, source=None):
    source = Path(source or SOURCE)
    target.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=target.parent, suffix=target.suffix)
    os.close(handle)
    try:
        command = [cc, *_FLAGS, str(source), "-o", temporary, "-lm"]
        result = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
        if result.returncode != 0:
            raise BuildError(f"compiling the kernel {source} failed ({' '.join(command)}):\n"
                             f"{result.stderr.strip()}")
        os.chmod(temporary, 0o755)  # mkstemp makes it 0600: others sharing the cache load it too
        os.replace(temporary, target)
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)


@lru_cache(maxsize=None)
def _library(source):
    """The loaded library, or the BuildError that prevented it (asked once per process)."""
    try:
        cc = c_compiler(_purpose(source))
        path = library_path(cc, source)
        if not path.is_file():
            _build(cc, path, source)
        return ctypes.CDLL(str(path))
    except BuildError as exc:  # every user would otherwise run the compiler again
        return exc


def load_library(source):
    """The kernel built from the C file `source`, as a :class:`ctypes.CDLL` (built if needed).

    Raises
    ------
    BuildError
        No C compiler, or the source does not compile (remembered for the process).
    """
    library = _library(Path(source))
    if isinstance(library, BuildError):
        raise library.with_traceback(None)
    return library


def udls_update():
    """The C function ``cmmvib_udls_update`` (arguments: see ``udls_kernel.c``), built if needed.

    Raises
    ------
    BuildError
        No C compiler, or the source does not compile (remembered for the process).
    """
    function = load_library(SOURCE).cmmvib_udls_update
    pointer = ctypes.c_void_p
    function.argtypes = [ctypes.c_int, ctypes.c_double, ctypes.c_double, pointer, pointer,
                         pointer, ctypes.c_int, pointer, pointer, pointer, pointer]
    function.restype = ctypes.c_int
    return function
