"""The master's inner loop in C (``native_loop.c``), for the points at which only FMUs are due.

A communication point of :class:`~cmmvib.cosim.master.Master` is a list of operations:
set inputs, read outputs, record for the observers, step. Where every due slave is an
FMI 2.0 or 3.0 co-simulation FMU, each operation is one call of the FMU's C functions or a copy
between buffers, and the Python around the calls costs more than the FMUs themselves (the
servo and the plant at 4000 points per simulated second). :class:`NativeLoop` compiles
those operations into a program for ``native_loop.c``, which runs many points per call in
the same order, with the same arguments to the FMUs, as the Python loop; the master keeps
the Python loop for every point at which another slave is due (the controller, every tenth
point), while an input is manipulated, when an observer cannot take the points in a
:class:`RowSink`, and where no C compiler is available.

What the pieces offer the compiler (each returns None where it cannot take part):

* :meth:`RealPort.native_call <cmmvib.cosim.slave.RealPort.native_call>`: a
  :class:`NativeCall`, the port's ``fmi2SetReal``/``fmi2GetReal`` (or ``fmi3SetFloat64``/
  ``fmi3GetFloat64``) on its buffer;
* :meth:`Slave.native_stepper <cmmvib.cosim.slave.Slave.native_stepper>`: a
  :class:`NativeStep`, the slave's ``fmi2DoStep`` (or ``fmi3DoStep``);
* every observer: a :class:`RowSink` (:meth:`Observer.sink
  <cmmvib.cosim.master.Observer.sink>`), its own buffer that both loops copy the frames
  into (the MCAP logger's block). The C loop stops after a point that fills one, and
  Python empties it, as the Python loop does after the same point. An observer that
  needs to run at each point (to read other state of the master, or to raise) offers
  none, and the master then stays in Python.

A failure inside the loop (an FMI status worse than warning, a NaN or infinite output,
an FMI 3.0 step that asks to terminate or returns early) stops it at the failing call;
:meth:`NativeLoop.run` returns the failing operation, whose ``fail(status)`` raises the
same error the Python operation raises, and the master then finishes the point's phase
in Python as it does for any failure.
"""

import ctypes
import subprocess
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np

from cmmvib.cosim.errors import BuildError

__all__ = ["SOURCE", "NativeCall", "NativeStep", "RowSink", "NativeLoop", "run_function"]

#: The C source of the loop.
SOURCE = Path(__file__).with_name("native_loop.c")

_LINK, _SET, _GET, _STEP, _SINK, _SET3, _GET3, _STEP3 = 1, 2, 3, 4, 6, 7, 8, 9
#: The status passed to ``fail`` for a read whose values are not all finite.
NON_FINITE = "non-finite"
#: The status passed to ``fail`` for an FMI 3.0 step that asked to terminate or returned early.
FLAGGED = "flagged"
# Why the C loop stopped at an operation (run[9] of native_loop.c).
_REASONS = {1: None, 2: NON_FINITE, 3: FLAGGED}
_BUGS = {4: "a sink was full when the loop copied a frame into it (its full() must empty it)",
         5: "an unknown operation in the program"}
_NOT_STEPPED = np.iinfo(np.int64).min
#: The most points one call of the loop runs.
POINTS_PER_CALL = 512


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
        further frame: it must empty the buffer in place (set ``count[0]`` to 0), never
        replace ``rows`` or ``count`` (the C loop holds their addresses).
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
    except (BuildError, OSError, subprocess.SubprocessError):  # no compiler, a library that
        return None  # does not load, a compiler that hangs: the loop is only a speed-up
    # A prototype without argument conversion: every argument is a prebuilt c_void_p.
    function = ctypes.CFUNCTYPE(None)(ctypes.cast(library.cmmvib_native_run, ctypes.c_void_p).value)
    function.argtypes = None
    fields = library.cmmvib_native_fields
    fields.restype = ctypes.c_int
    run_function.fields = fields()
    return function


def _address(array):
    return array.ctypes.data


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
    sinks : list of list of RowSink
        Per slave, the observers' sinks, in the observers' order.
    order : list of int
        The slaves in the order the master visits them (the order in which the Python loop
        records them, and so empties full sinks, at a point).
    names : list of str
        The slaves' names (for errors).
    start_ns, base_ns : int
        The run's start and base step.

    Raises
    ------
    BuildError
        No compiled loop (no C compiler): the master then stays in Python.
    ValueError
        A sink that does not fit its slave's frame, or one sink for two slaves.
    """

    def __init__(self, period, slots, frames, sinks, order, names, start_ns, base_ns):
        function = run_function()
        if function is None:
            raise BuildError("the native loop is not available (no C compiler)")
        self._function = function
        fields = run_function.fields
        self.native = np.array([slot is not None for slot in slots], dtype=np.int64)
        self._counters = (ctypes.c_int64 * (len(frames) + 1))()  # a time per stepped slave
        self._frames, self._sinks, self.steps = frames, sinks, {}
        self._check_sinks(frames, sinks, names)
        ops, first, self.operations = [], [0], []
        for slot in slots:
            for position, kind, payload in slot or ():
                for row in self._encode(kind, payload):
                    row[1] = position
                    ops.append(row + [0] * (fields - len(row)))
                    self.operations.append((position, kind, payload))
            first.append(len(ops))
        self._ops = np.array(ops or [[0] * fields], dtype=np.int64)
        self._first = np.array(first, dtype=np.int64)
        self._run = (ctypes.c_int64 * 10)(period, 0, 0, int(start_ns), int(base_ns))
        self._arguments = tuple(ctypes.c_void_p(a) for a in (
            self._ops.ctypes.data, self._first.ctypes.data, self.native.ctypes.data,
            ctypes.addressof(self._run)))
        self._stepped = list(self.steps.values())
        for _, slot in self._stepped:
            self._counters[slot] = _NOT_STEPPED
        # Full sinks are emptied in the Python loop's order: slaves as visited, then observers.
        self._emptied = [sink for number in order for sink in sinks[number]]

    @staticmethod
    def _check_sinks(frames, sinks, names):
        seen = set()
        for name, frame, own in zip(names, frames, sinks):
            for sink in own:
                rows, count = sink.rows, sink.count
                if not (isinstance(rows, np.ndarray) and rows.dtype == np.float64
                        and rows.flags.c_contiguous and rows.ndim == 2
                        and rows.shape[1] == len(frame) and rows.shape[0] >= 1):
                    raise ValueError(f"an observer's sink for slave '{name}' must be a C-contiguous "
                                     f"float64 array of (capacity, {len(frame)}), got "
                                     f"{getattr(rows, 'shape', rows)!r}")
                if not (isinstance(count, np.ndarray) and count.dtype == np.int64
                        and count.size >= 1):
                    raise ValueError(f"an observer's sink for slave '{name}' needs an int64 count "
                                     "array")
                if id(sink) in seen:
                    raise ValueError(f"an observer gives one sink for two slaves ('{name}' and "
                                     "another)")
                seen.add(id(sink))

    def _counter(self, slot):
        return ctypes.addressof(self._counters) + 8 * slot

    def _encode(self, kind, payload):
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
            if id(step) not in self.steps:
                self.steps[id(step)] = (step, 1 + len(self.steps))
            slot = self.steps[id(step)][1]
            return [[_STEP if step.fmi == 2 else _STEP3, 0, step.function, step.component,
                     step.step_ns, self._counter(slot), step.flags]]
        if kind == "record":
            frame = self._frames[payload]
            return [[_SINK, 0, _address(frame), len(frame), _address(sink.rows),
                     _address(sink.count), len(sink.rows)] for sink in self._sinks[payload]]
        raise ValueError(f"unknown native operation {kind!r}")

    def runs(self, slot):
        """Whether the loop runs ``slot`` of the period (all its slaves are native)."""
        return bool(self.native[slot])

    @property
    def done(self):
        """The points the last call completed (also after an interruption)."""
        return self._run[5]

    def run(self, first_step, steps):
        """Run points ``first_step`` .. ``first_step + steps - 1``, stopping at a Python slot.

        At most :data:`POINTS_PER_CALL` points. Returns ``(done, failure)``: the number of points
        completed, and None or ``(position, kind, payload, status)`` of the operation that
        failed in point ``first_step + done`` (an FMI status, :data:`NON_FINITE` or
        :data:`FLAGGED`). Full sinks are emptied either way.
        """
        run = self._run
        run[1] = first_step
        run[2] = steps if steps < POINTS_PER_CALL else POINTS_PER_CALL
        self._function(*self._arguments)
        try:
            counters = self._counters
            for step, slot in self._stepped:
                time_ns = counters[slot]
                if time_ns != _NOT_STEPPED:
                    step.advanced(time_ns)
                    counters[slot] = _NOT_STEPPED
        finally:  # also on Ctrl-C: the rows are the sinks' own; those of full ones go out
            if run[8]:
                for sink in self._emptied:
                    if sink.count[0] >= len(sink.rows):
                        sink.full()
        done, index = run[5], run[6]
        if index < 0:
            return done, None
        reason = run[9]
        if reason in _BUGS:
            raise RuntimeError(f"the native loop stopped: {_BUGS[reason]}")
        position, kind, payload = self.operations[index]
        return done, (position, kind, payload, _REASONS[reason] or run[7])
