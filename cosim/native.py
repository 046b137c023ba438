"""The master's inner loop in C (``native_loop.c``), for the points at which only FMUs are due.

A communication point of :class:`~cmmvib.cosim.master.Master` is a list of operations:
set inputs, read outputs, record for the observers, step. Where every due slave is an
FMI 2.0 or 3.0 co-simulation FMU, each operation is one call of the FMU's C functions or a copy
between buffers, and the Python around the calls costs more than the FMUs themselves (the
servo and the plant at 4000 points per simulated second). :class:`NativeLoop` compiles
those operations into a program for ``native_loop.c``, which runs many points per call in
the same order, with the same arguments to the FMUs, as the Python loop; the master keeps
the Python loop for every point at which another slave is due (the controller, every tenth
point), while an input is manipulated, and where no C compiler is available.

What the pieces offer the compiler (each returns None where it cannot take part):

* :meth:`RealPort.native_call <cmmvib.cosim.slave.RealPort.native_call>`: a
  :class:`NativeCall`, the port's ``fmi2SetReal``/``fmi2GetReal`` (or ``fmi3SetFloat64``/
  ``fmi3GetFloat64``) on its buffer;
* :meth:`Slave.native_stepper <cmmvib.cosim.slave.Slave.native_stepper>`: a
  :class:`NativeStep`, the slave's ``fmi2DoStep`` (or ``fmi3DoStep``);
* an observer may offer a :class:`RowSink` (:meth:`Observer.sink
  <cmmvib.cosim.master.Observer.sink>`), its own buffer the loop copies the frames into
  (the MCAP logger's block); every other observer gets the points replayed one by one
  after each call, in the order of the Python loop.

A failure inside the loop (an FMI status worse than warning, a NaN or infinite output)
stops it at the failing call; :meth:`NativeLoop.run` hands the recorded rows to the
observers and returns the failing operation, whose ``fail(status)`` raises the same
error the Python operation raises. The master then finishes the point's phase in Python
as it does for any failure.
"""

import ctypes
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np

from cmmvib.cosim.errors import BuildError

__all__ = ["SOURCE", "NativeCall", "NativeStep", "RowSink", "NativeLoop", "run_function"]

#: The C source of the loop.
SOURCE = Path(__file__).with_name("native_loop.c")

_LINK, _SET, _GET, _STEP, _RECORD, _SINK, _SET3, _GET3, _STEP3 = 1, 2, 3, 4, 5, 6, 7, 8, 9
#: The status of a read whose values are not all finite.
NON_FINITE = -1
#: The status of an FMI 3.0 step that asked to terminate or returned early (its flags).
FLAGGED = -2
_NOT_STEPPED = np.iinfo(np.int64).min
#: Rows of each slave's record buffer: the most points one call runs.
ROWS = 512


@dataclass(frozen=True)
class NativeCall:
    """One port's FMU function, for the native loop.

    Attributes
    ----------
    function, component, vrs, values : int
        Addresses: ``fmi2SetReal`` or ``fmi2GetReal``, the FMU instance, the value
        references (``unsigned int``) and the port's values (``double``).
    count : int
        Number of values.
    fail : callable
        ``fail(status)`` raises the error the port's Python method raises for an FMI
        status (or, for a read, :data:`NON_FINITE`).
    fmi : {2, 3}
        The FMI version of the function (``fmi3SetFloat64`` and ``fmi3GetFloat64`` take
        the number of values as a last argument).
    """

    function: int
    component: int
    vrs: int
    count: int
    values: int
    fail: Callable[[int], None]
    fmi: int = 2


@dataclass(frozen=True)
class NativeStep:
    """A slave's ``fmi2DoStep``, for the native loop.

    Attributes
    ----------
    function, component : int
        Addresses of ``fmi2DoStep`` and of the FMU instance.
    step_ns : int
        The communication step.
    advanced : callable
        ``advanced(time_ns)`` tells the slave it is now at ``time_ns`` (after a step the
        loop made).
    fail : callable
        ``fail(time_ns, status)`` raises the slave's error for a step from ``time_ns``
        that returned ``status`` (:data:`FLAGGED`: the flags at ``flags``).
    fmi : {2, 3}
        The FMI version of ``function``.
    flags : int
        FMI 3.0: the address of the step's output arguments (event handling needed,
        terminate, early return: three C ``bool``; the last successful time, a double
        at offset 8), which ``fmi3DoStep`` writes.
    """

    function: int
    component: int
    step_ns: int
    advanced: Callable[[int], None]
    fail: Callable[[int, int], None]
    fmi: int = 2
    flags: int = 0


@dataclass(frozen=True, eq=False)
class RowSink:
    """An observer's buffer for one slave's frames, written by the Python loop and the C loop alike.

    Attributes
    ----------
    rows : numpy.ndarray, shape (capacity, width)
        C-contiguous float64: row ``count[0]`` receives the next frame.
    count : numpy.ndarray, shape (1,)
        int64: the rows filled.
    full : callable
        ``full()``, called once the buffer is full (``count[0] == capacity``), before any
        further frame: it must empty the buffer (set ``count[0]`` to 0).
    """

    rows: np.ndarray
    count: np.ndarray
    full: Callable[[], None]


@lru_cache(maxsize=None)
def run_function():
    """``cmmvib_native_run`` from ``native_loop.c`` (built on first use), or None without a compiler."""
    from cmmvib.ident.kernel import load_library

    try:
        library = load_library(SOURCE)
    except BuildError:
        return None
    # A prototype without argument conversion: every argument is a prebuilt c_void_p.
    function = ctypes.CFUNCTYPE(None)(ctypes.cast(library.cmmvib_native_run, ctypes.c_void_p).value)
    function.argtypes = None
    fields = library.cmmvib_native_fields
    fields.restype = ctypes.c_int
    run_function.fields = fields()
    return function


def _address(array):
    return array.ctypes.data


class _Record:
    """The frames of one slave recorded for the observers that see points one by one."""

    def __init__(self, frame, points, slot):
        self.frame = frame
        self.rows = np.zeros((ROWS, len(frame)))
        self.times = np.zeros(ROWS, dtype=np.int64)
        self.slot = slot  # the row count is the loop's counters[slot]
        self.points = points  # record(time_ns) callables, replayed in journal order


class NativeLoop:
    """The compiled program of one run's native points.

    Parameters
    ----------
    period : int
        Slots in the decimation period.
    slots : list
        Per slot, None where the slot needs Python, else its operations in plan order,
        each ``(position, kind, payload)``: ``("link", [(target array, index, source array,
        index), ...])``, ``("set" | "get", NativeCall)``, ``("step", NativeStep)``,
        ``("record", slave number)``.
    frames : list of numpy.ndarray
        Each slave's frame (what the record operations copy).
    recorders : callable
        ``recorders(slave_number)`` gives ``(sinks, points)`` for a slave: the observers'
        :class:`RowSink` objects, and the ``record(time_ns)`` callables of the observers
        without one, which get the points one by one after each call, in the order the
        Python loop would make them (the slave's frame is filled with each point's row
        first, and given back its current values after).
    start_ns, base_ns : int
        The run's start and base step.

    Raises
    ------
    BuildError
        No compiled loop (no C compiler): the master then stays in Python.
    """

    def __init__(self, period, slots, frames, recorders, start_ns, base_ns):
        function = run_function()
        if function is None:
            raise BuildError("the native loop is not available (no C compiler)")
        self._function = function
        fields = run_function.fields
        self.native = np.array([slot is not None for slot in slots], dtype=np.int64)
        # The loop's counters: a row count per recorded slave and a time per stepped one.
        self._counters = (ctypes.c_int64 * (2 * len(frames) + 1))()
        self._journal = np.zeros(1 + ROWS * len(frames), dtype=np.int64)
        self.records, self.steps, self.sinks, self._observed = {}, {}, [], {}
        ops, first, self.operations = [], [0], []
        for slot in slots:
            for position, kind, payload in slot or ():
                for row in self._encode(kind, payload, frames, recorders):
                    row[1] = position
                    ops.append(row + [0] * (fields - len(row)))
                    self.operations.append((position, kind, payload))
            first.append(len(ops))
        self._ops = np.array(ops or [[0] * fields], dtype=np.int64)
        self._first = np.array(first, dtype=np.int64)
        self._run = (ctypes.c_int64 * 9)(period, 0, 0, int(start_ns), int(base_ns))
        self._arguments = tuple(ctypes.c_void_p(a) for a in (
            self._ops.ctypes.data, self._first.ctypes.data, self.native.ctypes.data,
            ctypes.addressof(self._run)))
        self._stepped = [(step, slot) for step, slot in self.steps.values()]
        for _, slot in self._stepped:
            self._counters[slot] = _NOT_STEPPED

    def _counter(self, slot):
        return ctypes.addressof(self._counters) + 8 * slot

    def _encode(self, kind, payload, frames, recorders):
        if kind == "link":
            return [[_LINK, 0, _address(target) + 8 * i, _address(source) + 8 * j]
                    for target, i, source, j in payload]
        if kind in ("set", "get"):
            call = payload
            code = {("set", 2): _SET, ("get", 2): _GET, ("set", 3): _SET3, ("get", 3): _GET3}
            return [[code[kind, call.fmi], 0, call.function, call.component, call.vrs,
                     call.count, call.values]]
        if kind == "step":
            step = payload
            slot = self.steps.setdefault(id(step), (step, 1 + len(frames) + len(self.steps)))[1]
            return [[_STEP if step.fmi == 2 else _STEP3, 0, step.function, step.component,
                     step.step_ns, self._counter(slot), step.flags]]
        if kind == "record":
            number = payload
            if number not in self._observed:
                self._observed[number] = recorders(number)
            sinks, points = self._observed[number]
            frame = frames[number]
            ops = [[_SINK, 0, _address(frame), len(frame), _address(sink.rows),
                    _address(sink.count), len(sink.rows)] for sink in sinks]
            self.sinks.extend(sink for sink in sinks if sink not in self.sinks)
            if points:
                record = self.records.setdefault(number, _Record(frame, points, 1 + number))
                ops.append([_RECORD, 0, _address(frame), len(frame), _address(record.rows),
                            self._counter(record.slot), _address(record.times),
                            _address(self._journal), number])
            return ops
        raise ValueError(f"unknown native operation {kind!r}")

    def runs(self, slot):
        """Whether the loop runs ``slot`` of the period (all its slaves are native)."""
        return bool(self.native[slot])

    def run(self, first_step, steps):
        """Run points ``first_step`` .. ``first_step + steps - 1``, stopping at a Python slot.

        At most :data:`ROWS` points. Returns ``(done, failure)``: the number of points
        completed, and None or ``(position, kind, payload, status)`` of the operation that
        failed in point ``first_step + done`` (the rows recorded before it are handed to
        the observers either way).
        """
        run = self._run
        run[1] = first_step
        run[2] = steps if steps < ROWS else ROWS
        self._function(*self._arguments)
        counters = self._counters
        for step, slot in self._stepped:
            time_ns = counters[slot]
            if time_ns != _NOT_STEPPED:
                step.advanced(time_ns)
                counters[slot] = _NOT_STEPPED
        if run[8]:  # a sink is full: empty it before the next frame
            for sink in self.sinks:
                if sink.count[0] >= len(sink.rows):
                    sink.full()
        if self.records:
            self._replay_points()
        done, index = run[5], run[6]
        if index < 0:
            return done, None
        position, kind, payload = self.operations[index]
        return done, (position, kind, payload, run[7])

    def _replay_points(self):
        """Give the points recorded by the last call to the observers that see them one by
        one, in the order they were made, through the frames (which then get back what
        the loop left in them); empty the buffers."""
        journal = self._journal
        entries = int(journal[0])
        if not entries:
            return
        current = {number: record.frame.copy() for number, record in self.records.items()}
        cursor = dict.fromkeys(self.records, 0)
        for number in journal[1:1 + entries].tolist():
            record = self.records[number]
            row = cursor[number]
            cursor[number] = row + 1
            if record.points:
                record.frame[:] = record.rows[row]
                time_ns = int(record.times[row])
                for point in record.points:
                    point(time_ns)
        for number, record in self.records.items():
            record.frame[:] = current[number]
            self._counters[record.slot] = 0
        journal[0] = 0
