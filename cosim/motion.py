"""The motion program: a source slave producing the reference command of each move.

The position loop of the CMM is not closed (paper, 3.1): a move is a step of the
velocity command. The program starts with a rest, then runs its moves ``cycles`` times;
each move holds ``direction * command`` [V] for ``duration`` [s] and then 0 V for
``dwell`` [s]. Every step of the command is a *motion event*: start(+X), stop(+X),
start(-X), stop(-X) for the nominal program. A speed [m/s] converts to a command [V]
through ``speed_per_volt`` (0.05 m/s per V for the built-in servo: 2.5 rad/s per V at the
motor times the 0.02 m pulley radius).

Outputs (the motion program has no inputs, so none has direct feedthrough):

``reference_command`` [V]
    The velocity command of the move, 0 at rest.
``direction`` [1]
    +1 moving in +X, -1 in -X, 0 at rest.
``move_index`` [1]
    Index of the current or last move, counting across cycles, -1 before the first.
``event_index`` [1]
    Number of motion events so far (0 before the first start).
``arm_extension`` [1]
    Arm extension of the current or last move (the first move's before it starts).
"""

from dataclasses import dataclass

import numpy as np

from cmmvib.cosim.slave import PythonSlave, Variable

__all__ = ["DEFAULT_SPEED_PER_VOLT", "Move", "MotionEvent", "MotionProgram", "MotionSlave"]

#: Carriage speed per volt of velocity command of the built-in servo [m/s per V].
DEFAULT_SPEED_PER_VOLT = 0.05


@dataclass(frozen=True)
class Move:
    """One move: a velocity-command step and the dwell after it.

    Parameters
    ----------
    direction : {+1, -1}
        +1 for +X, -1 for -X.
    command_v : float
        Magnitude of the velocity command [V] (non-negative).
    duration_s : float
        How long the command is held [s].
    dwell_s : float
        Rest after the move [s].
    arm_extension : float
        Arm extension during the move [1], 0 retracted, 1 at (0, 0, Zmax).
    """

    direction: int
    command_v: float
    duration_s: float
    dwell_s: float
    arm_extension: float = 1.0


@dataclass(frozen=True)
class MotionEvent:
    """A step of the reference command.

    Attributes
    ----------
    time_ns : int
        When the command steps.
    kind : {"start", "stop"}
        Start or stop of a move.
    direction : int
        +1 (+X) or -1 (-X).
    move_index : int
        Which move (counting across cycles).
    label : str
        ``"start(+X)"``, ``"stop(-X)"``, ...
    commanded_speed_m_per_s : float
        Speed the move commands (signed).
    duration_s : float
        Duration of the move.
    """

    time_ns: int
    kind: str
    direction: int
    move_index: int
    label: str
    commanded_speed_m_per_s: float
    duration_s: float


def _ns(seconds):
    return int(round(seconds * 1e9))


@dataclass(frozen=True)
class MotionProgram:
    """A rest, then ``moves`` repeated ``cycles`` times.

    Parameters
    ----------
    moves : tuple of Move
        The moves of one cycle.
    cycles : int
        How many times the moves are run.
    initial_rest_s : float
        Rest before the first move [s].
    speed_per_volt : float
        Carriage speed per volt of command [m/s per V].
    """

    moves: tuple
    cycles: int = 1
    initial_rest_s: float = 1.0
    speed_per_volt: float = DEFAULT_SPEED_PER_VOLT

    def segments(self):
        """``(start_ns, stop_ns, move_index, move)`` of every move, in time order."""
        time_ns = _ns(self.initial_rest_s)
        out = []
        index = 0
        for _ in range(self.cycles):
            for move in self.moves:
                start = time_ns
                stop = start + _ns(move.duration_s)
                out.append((start, stop, index, move))
                time_ns = stop + _ns(move.dwell_s)
                index += 1
        return out

    def duration_ns(self):
        """Total length of the program [ns]: rest, moves and dwells."""
        segments = self.segments()
        if not segments:
            return _ns(self.initial_rest_s)
        start, stop, _, move = segments[-1]
        return stop + _ns(move.dwell_s)

    def events(self):
        """Every :class:`MotionEvent` (start and stop of each move), in time order."""
        out = []
        for start, stop, index, move in self.segments():
            sign = "+" if move.direction > 0 else "-"
            speed = move.direction * move.command_v * self.speed_per_volt
            for kind, time_ns in (("start", start), ("stop", stop)):
                out.append(MotionEvent(time_ns, kind, move.direction, index,
                                       f"{kind}({sign}X)", speed, move.duration_s))
        return out


class MotionSlave(PythonSlave):
    """The :class:`MotionProgram` as a source slave (outputs listed in the module docstring).

    Parameters
    ----------
    program : MotionProgram
        What to play.
    name : str, optional
        Slave name, ``"motion"`` by default.
    time_shift_ns : int, optional
        Play the program this much later (earlier when negative): at time ``t`` the
        outputs are the program's at ``t - time_shift_ns`` (a recording that starts within
        the program, or whose moves came late, replayed at its own times).
    """

    OUTPUTS = (
        ("reference_command", "V", "Velocity command of the current move, 0 at rest"),
        ("direction", "1", "+1 moving in +X, -1 in -X, 0 at rest"),
        ("move_index", "1", "Index of the current or last move, -1 before the first"),
        ("event_index", "1", "Number of motion events so far"),
        ("arm_extension", "1", "Arm extension of the current or last move"),
    )

    def __init__(self, program, name="motion", time_shift_ns=0):
        super().__init__(name, [Variable(n, "output", unit=u, description=d) for n, u, d in self.OUTPUTS])
        self.program = program
        segments = program.segments()
        # Breakpoints: at each time the outputs change to a new row.
        first_extension = program.moves[0].arm_extension if program.moves else 0.0
        times = [-(2 ** 63)]
        rows = [(0.0, 0.0, -1.0, 0.0, first_extension)]
        events = 0
        for start, stop, index, move in segments:
            events += 1
            times.append(start)
            rows.append((move.direction * move.command_v, float(move.direction), float(index),
                         float(events), move.arm_extension))
            events += 1
            times.append(stop)
            rows.append((0.0, 0.0, float(index), float(events), move.arm_extension))
        shift = int(time_shift_ns)
        # a list: scalar comparisons on it are fast
        self._times = times[:1] + [time + shift for time in times[1:]]
        self._rows = np.array(rows, dtype=float)
        self._row, self._filled = 0, False

    def setup(self, start_time_ns, stop_time_ns):
        super().setup(start_time_ns, stop_time_ns)
        self._row, self._filled = 0, False

    def calculate_outputs(self, current_time_ns):
        # Time only moves forward: advance a cursor over the breakpoints.
        row, times = self._row, self._times
        if current_time_ns < times[row]:
            row = int(np.searchsorted(times, current_time_ns, side="right")) - 1
        while row + 1 < len(times) and times[row + 1] <= current_time_ns:
            row += 1
        if row != self._row or not self._filled:
            self.values[:] = self._rows[row]
            self._row, self._filled = row, True

    def metadata(self):
        return {"name": self.name, "kind": "MotionSlave",
                "speed_per_volt": self.program.speed_per_volt}
