"""The identifier's UDU^T update in C (``udls_kernel.c``), built on first use and called by ctypes.

The library is compiled like the FMUs (:func:`cmmvib.fmus.build.c_compiler`, the same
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

__all__ = ["SOURCE", "library_path", "udls_update"]

#: The C source of the kernel.
SOURCE = Path(__file__).with_name("udls_kernel.c")
# Bit-for-bit the arithmetic of the Python loops it replaced: no fused multiply-add.
_FLAGS = [*CFLAGS, "-ffp-contract=off", "-fvisibility=default"]


def library_path(cc=None):
    """Where the kernel's shared library is (or will be) in the build cache."""
    cc = cc or c_compiler("to build the identifier's kernel (ident/udls_kernel.c)")
    digest = hashlib.sha256(SOURCE.read_bytes())
    for part in (compiler_identity(cc), " ".join(_FLAGS), platform.machine(), sys.platform):
        digest.update(part.encode())
    suffix = ".dylib" if sys.platform == "darwin" else ".so"
    return cache_dir().parent / "kernels" / f"udls-{digest.hexdigest()[:16]}{suffix}"


def _build(cc, target):
    target.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=target.parent, suffix=target.suffix)
    os.close(handle)
    try:
        command = [cc, *_FLAGS, str(SOURCE), "-o", temporary, "-lm"]
        result = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
        if result.returncode != 0:
            raise BuildError(f"compiling the identifier's kernel {SOURCE} failed ({' '.join(command)}):\n"
                             f"{result.stderr.strip()}")
        os.chmod(temporary, 0o755)  # mkstemp makes it 0600: others sharing the cache load it too
        os.replace(temporary, target)
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)


@lru_cache(maxsize=None)
def _library():
    """The loaded function, or the BuildError that prevented it (asked once per process)."""
    try:
        return _load()
    except BuildError as exc:  # every estimator would otherwise run the compiler again
        return exc


def _load():
    cc = c_compiler("to build the identifier's kernel (ident/udls_kernel.c)")
    path = library_path(cc)
    if not path.is_file():
        _build(cc, path)
    library = ctypes.CDLL(str(path))
    function = library.cmmvib_udls_update
    pointer = ctypes.c_void_p
    function.argtypes = [ctypes.c_int, ctypes.c_double, ctypes.c_double, pointer, pointer,
                         pointer, ctypes.c_int, pointer, pointer, pointer, pointer]
    function.restype = ctypes.c_int
    return function


def udls_update():
    """The C function ``cmmvib_udls_update`` (arguments: see ``udls_kernel.c``), built if needed.

    Raises
    ------
    BuildError
        No C compiler, or the source does not compile (remembered for the process).
    """
    function = _library()
    if isinstance(function, BuildError):
        raise function.with_traceback(None)
    return function
