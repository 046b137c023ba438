"""Every exception cmmvib raises on purpose, in one module.

Each carries an exit ``code`` that the CLI returns, and says what was wrong,
where (file, line, key, row, column, variable or FMU), and what to do.
They subclass the standard exceptions a caller would expect (a bad value is a
``ValueError``, a failing FMU a ``RuntimeError``).
"""

import os

__all__ = [
    "CmmvibError",
    "ScenarioError",
    "DataError",
    "FmuError",
    "BuildError",
    "SlaveError",
    "FmuValidationError",
    "OutputError",
    "RunInterrupted",
    "decode_utf8",
]


class CmmvibError(Exception):
    """Base of all cmmvib errors; ``code`` is the process exit code."""

    code = 1

    def add_context(self, prefix="", suffix=""):
        """Say where the error happened and what it left: the message becomes ``prefix``
        + message + ``suffix`` (the attributes and the exit code stay); returns ``self``."""
        message = self.args[0] if self.args else ""
        self.args = (f"{prefix}{message}{suffix}",) + tuple(self.args[1:])
        return self


class ScenarioError(CmmvibError, ValueError):
    """An invalid scenario file: names the file, the line and the key path."""

    code = 2

    def __init__(self, message, *, file=None, line=None, key=None):
        self.file = None if file is None else str(file)
        self.line = line
        self.key = key
        where = []
        if self.file is not None:
            where.append(self.file if line is None else f"{self.file}:{line}")
        if key:
            where.append(f"key '{key}'")
        prefix = ": ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class DataError(CmmvibError, ValueError):
    """Invalid measured data (CSV or MCAP): names the file, row and column."""

    code = 2

    def __init__(self, message, *, file=None, row=None, column=None):
        self.file = None if file is None else str(file)
        self.row = row
        self.column = column
        where = []
        if self.file is not None:
            where.append(self.file)
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column '{column}'")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class BuildError(CmmvibError, RuntimeError):
    """The C compiler failed or is missing while building an FMU."""

    code = 3


class FmuError(CmmvibError, RuntimeError):
    """An FMU returned a status worse than warning, or produced NaN/inf."""

    code = 4

    def __init__(self, message, *, fmu=None, function=None, status=None, time=None):
        self.fmu = fmu
        self.function = function
        self.status = status
        self.time = time
        super().__init__(message)


class SlaveError(CmmvibError, RuntimeError):
    """A slave (FMU or Python) failed during a step; names slave and time."""

    code = 4

    def __init__(self, message, *, slave=None, time=None, causes=()):
        self.slave = slave
        self.time = time
        self.causes = list(causes)
        super().__init__(message)


class FmuValidationError(CmmvibError, ValueError):
    """``cmmvib fmus validate`` found problems: the FMU cannot play its role as it is."""

    code = 5

    def __init__(self, message, *, problems=()):
        self.problems = list(problems)
        super().__init__(message)


class OutputError(CmmvibError, OSError):
    """A file or folder cmmvib was asked to write cannot be created: names it and why."""

    code = 2

    def __init__(self, path, reason, *, option=None):
        self.path = str(path)
        self.option = option
        what = f" ({option})" if option else ""
        super().__init__(f"cannot write '{self.path}'{what}: {reason}")

    @classmethod
    def from_os_error(cls, path, exc, *, option=None):
        """From the OSError of creating or writing ``path``."""
        return cls(path, exc.strerror or str(exc), option=option)

    @classmethod
    def make_folder(cls, path, *, option=None):
        """Create folder ``path`` (and its parents) if missing; this error if it cannot be."""
        try:
            os.makedirs(path, exist_ok=True)
        except OSError as exc:
            raise cls.from_os_error(path, exc, option=option) from None


class RunInterrupted(CmmvibError):
    """The user interrupted a run (Ctrl-C); the log up to then is kept."""

    code = 130


def decode_utf8(data, *, strip_bom=False):
    """``data`` (bytes) as UTF-8 text; a ``ValueError`` whose message says where it is not.

    The message names the line, the column (in characters) and the byte, and what to do
    (save the file as UTF-8), for the error of the caller's kind (``ScenarioError``,
    ``DataError``) to carry. A UTF-16 file (a byte-order mark ``FF FE`` / ``FE FF``) is
    named as such. ``strip_bom``: a UTF-8 byte-order mark is dropped (a spreadsheet's CSV;
    the UTF-16 message then says how to save one).
    """
    try:
        return data.decode("utf-8-sig" if strip_bom else "utf-8")
    except UnicodeDecodeError as exc:
        if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
            raise ValueError("the file is UTF-16 text, not UTF-8: save it as UTF-8"
                             + (" (in a spreadsheet: CSV UTF-8)" if strip_bom else "")) from None
        line = data.count(b"\n", 0, exc.start) + 1
        start = data.rfind(b"\n", 0, exc.start) + 1
        column = len(data[start:exc.start].decode("utf-8", "replace")) + 1
        raise ValueError(f"not UTF-8 text: byte 0x{data[exc.start]:02x} at line {line}, column {column}; "
                         "save the file as UTF-8") from None
