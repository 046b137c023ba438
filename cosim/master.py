"""The multi-rate co-simulation master: decimation, Gauss-Seidel order, events, observers.

Time is an int64 count of nanoseconds. Every slave has its own step ``step_ns``; the
master advances on the base step (the greatest common divisor of the slaves' steps) and
a slave is *due* at ``t`` when ``(t - start_time_ns) % step_ns == 0``: the servo-plant
pair every 0.25 ms, the controller every 2.5 ms (decimation 10).

One communication point ``t`` runs these phases, in this order:

1. **Events.** For every due slave, the scenario events with ``time_ns <= t`` not yet
   applied are applied now, in time order then declaration order. So *an event at time
   t takes effect at the first step of the affected slave at or after t*; an event
   between two steps of a slow slave waits for its next step.
2. **Outputs, in dependency order.** Due slaves are visited in a topological order of the
   declared direct-feedthrough dependencies (ties keep the order slaves were added): for
   each, its inputs that some output depends on directly are set from the current
   outputs of their sources, then all its outputs and locals are read. A source that is
   not due keeps the outputs of its last step (zero-order hold).
3. **Remaining inputs.** The other inputs of every due slave are set, now that every
   source has its outputs at ``t`` (so the plant gets the servo torque computed from
   the plant speed at ``t``: Gauss-Seidel, no step of delay).
4. **Observers** see the inputs and outputs of every due slave at ``t`` (one array per
   slave, see :meth:`Master.frame_names`).
5. **Steps.** Every due slave does ``do_step(t, step_ns)``.

Manipulations (libcosim style): ``override`` replaces an input's value from then on
(winning over a connection), ``bias`` adds to it, ``reset`` removes both. On a parameter,
``override`` sets it, ``bias`` adds to its current value, ``reset`` restores the value
it had before its first event. The values an input really received, manipulations
included, are what the observers see.

The points at which every due slave is an FMI 2.0 or 3.0 co-simulation FMU (nine in ten in the
built-in scenarios: the servo and the plant without the controller) run in C, many per
call (:mod:`cmmvib.cosim.native`, ``native_loop.c``): the same operations, in the same
order, with the same arguments to the FMUs, so the run is the same to the last bit
(``tests/test_cosim_native.py`` runs both loops). The master stays in Python while an
input is manipulated, where a slave cannot be called from C, when an observer cannot take
the frames in a buffer of its own (:meth:`Observer.sink`), and without a C compiler;
``Master.native = False`` keeps it in Python throughout.

A slave that raises is marked broken; the other due slaves still run their phase, the
failures of the point are collected, and one :class:`~cmmvib.cosim.errors.SlaveError`
is raised naming every failing slave and the time. An observer that raises (the MCAP
logger on a full disk) is not a failing slave: its error ends the run as it is, in
the Python loop as in the C loop. ``end()`` is called on every slave and observers are
finished in every case.
"""

import math
from dataclasses import dataclass

import numpy as np

from cmmvib.cosim.errors import BuildError, CmmvibError, ScenarioError, SlaveError

__all__ = [
    "EVENT_ACTIONS",
    "Connection",
    "Event",
    "Observer",
    "Master",
]

#: The actions an event can take on a variable.
EVENT_ACTIONS = ("override", "bias", "reset")
#: The phase of a point in which the observers see the due slaves (module docstring).
_OBSERVE = 4


@dataclass(frozen=True)
class Connection:
    """A connection from a source output to a target input, by slave and variable name."""

    source_slave: str
    source_variable: str
    target_slave: str
    target_variable: str

    @classmethod
    def parse(cls, source, target):
        """Build from ``"slave.variable"`` strings."""
        try:
            s_slave, s_var = source.split(".", 1)
            t_slave, t_var = target.split(".", 1)
        except ValueError:
            raise ValueError(
                f"connection '{source}' -> '{target}': write both ends as 'slave.variable'"
            ) from None
        return cls(s_slave, s_var, t_slave, t_var)


@dataclass(frozen=True)
class Event:
    """A timed manipulation of one input or parameter.

    Parameters
    ----------
    time_ns : int
        When it takes effect: at the first step of the slave at or after this time.
    slave : str
        Slave name.
    variable : str
        Input or parameter name.
    action : {"override", "bias", "reset"}
        See the module docstring.
    value : float, optional
        The override value or the bias; unused for ``reset``.
    """

    time_ns: int
    slave: str
    variable: str
    action: str
    value: float = 0.0


class Observer:
    """Something that only reads: it sees every slave's values at each of its steps.

    Subclasses override the three methods; the master calls :meth:`start` once before the
    first point, :meth:`observe` at every step of every slave, and :meth:`finish` once,
    also after a failure (``error`` is then the exception).
    """

    def start(self, master):
        """Called once with the master, after the slaves are set up and started."""

    def observe(self, slave_number, time_ns, values):
        """Values of slave number ``slave_number`` (see :attr:`Master.slaves`) at ``time_ns``.

        ``values`` follows ``Master.frame_names(slave_number)``: the inputs as set
        (manipulations included), then the outputs and locals. The array is reused:
        copy what you keep.
        """

    def bind(self, slave_number, values):
        """A callable ``record(time_ns)`` the master calls at each step of the slave.

        ``values`` is the slave's frame (see :meth:`observe`), updated in place before
        each call. The default calls :meth:`observe`; an observer may return something
        faster (the MCAP logger copies the frame into its block directly).
        """

        def record(time_ns):
            self.observe(slave_number, time_ns, values)

        return record

    def sink(self, slave_number, values):
        """A :class:`~cmmvib.cosim.native.RowSink` for the slave's frames, or None (the default).

        The master runs the points at which only FMUs are due in C (see
        :mod:`cmmvib.cosim.native`) only when every observer has a sink: the C loop copies
        each frame into it there and then, and stops after a point that fills it, so that
        ``sink.full()`` empties it where the Python loop would. The observer's :meth:`bind`
        callable is still what the Python loop calls, and must write into the same buffer
        (the MCAP logger's block is its sink). An observer that must run at each point, to
        read other state of the master or to be able to raise, returns None, and the master
        then stays in Python.
        """
        return None

    def finish(self, error=None):
        """Called once at the end; ``error`` is the exception that ended the run, if any."""


class _Manipulation:
    __slots__ = ("override", "bias")

    def __init__(self):
        self.override = None
        self.bias = 0.0


class Master:
    """Steps slaves at their own rates, moves values along connections, applies events.

    Examples
    --------
    >>> master = Master()                                          # doctest: +SKIP
    >>> master.add_slave(plant, step_ns=250_000)                   # doctest: +SKIP
    >>> master.add_slave(servo, step_ns=250_000)                   # doctest: +SKIP
    >>> master.connect("plant.motor_speed", "servo.motor_speed")   # doctest: +SKIP
    >>> master.connect("servo.motor_torque", "plant.motor_torque") # doctest: +SKIP
    >>> master.run(0, 1_000_000_000)                               # doctest: +SKIP
    """

    #: Run the points at which only co-simulation FMUs are due in C (:mod:`cmmvib.cosim.native`):
    #: the same operations in the same order, so the results are the same bit for bit.
    #: False (on an instance, or on the class for every master) keeps the Python loop.
    native = True

    def __init__(self):
        self.slaves = []
        self.step_ns = []
        self.connections = []
        self.events = []
        self.observers = []
        self.broken = set()
        self.time_ns = None
        #: The end of the current (or last) run [ns], set by :meth:`run` before observers start.
        self.stop_time_ns = None
        self._by_name = {}

    # -- building ------------------------------------------------------------------------
    def add_slave(self, slave, step_ns):
        """Add a slave stepped every ``step_ns`` nanoseconds (a positive int)."""
        step_ns = int(step_ns)
        if step_ns <= 0:
            raise ValueError(f"slave '{slave.name}': step must be positive, got {step_ns} ns")
        if slave.name in self._by_name:
            raise ValueError(f"a slave called '{slave.name}' was added twice")
        self._by_name[slave.name] = len(self.slaves)
        self.slaves.append(slave)
        self.step_ns.append(step_ns)
        return slave

    def slave(self, name):
        """The slave called ``name``; KeyError listing the slaves otherwise."""
        try:
            return self.slaves[self._by_name[name]]
        except KeyError:
            raise KeyError(
                f"no slave called '{name}'; slaves: {', '.join(self._by_name)}"
            ) from None

    def connect(self, source, target):
        """Connect ``"slave.output"`` to ``"slave.input"``.

        Raises
        ------
        KeyError
            An unknown slave or variable.
        ValueError
            The source is not an output, the target not an input, or the input is
            already connected.
        """
        connection = Connection.parse(source, target) if isinstance(source, str) else source
        src = self.slave(connection.source_slave).variable(connection.source_variable)
        dst = self.slave(connection.target_slave).variable(connection.target_variable)
        if src.causality != "output":
            raise ValueError(f"connection source '{source}' is a {src.causality}, not an output")
        if dst.causality != "input":
            raise ValueError(f"connection target '{target}' is a {dst.causality}, not an input")
        for existing in self.connections:
            if (existing.target_slave, existing.target_variable) == (
                connection.target_slave,
                connection.target_variable,
            ):
                raise ValueError(f"input '{target}' is connected twice")
        self.connections.append(connection)
        return connection

    def add_event(self, event):
        """Add a timed :class:`Event` (a manipulator: it only writes)."""
        if event.action not in EVENT_ACTIONS:
            raise ValueError(f"event action '{event.action}' is not one of {EVENT_ACTIONS}")
        variable = self.slave(event.slave).variable(event.variable)
        if variable.causality not in ("input", "parameter"):
            article = "an" if variable.causality[0] in "aeiou" else "a"
            raise ValueError(
                f"event on '{event.slave}.{event.variable}': only inputs and parameters "
                f"can be manipulated, and this is {article} {variable.causality}"
            )
        self.events.append(event)

    def add_observer(self, observer):
        """Add an :class:`Observer` (it only reads)."""
        self.observers.append(observer)

    # -- introspection for observers -------------------------------------------------------
    def _split_inputs(self, slave_number):
        slave = self.slaves[slave_number]
        feed = set(slave.feedthrough_inputs())
        inputs = slave.names_with("input")
        return [n for n in inputs if n in feed], [n for n in inputs if n not in feed]

    def input_names(self, slave_number):
        """Inputs of slave ``slave_number`` in frame order: feedthrough ones first."""
        early, late = self._split_inputs(slave_number)
        return early + late

    def output_names(self, slave_number):
        """Names of the outputs then locals of slave ``slave_number``."""
        slave = self.slaves[slave_number]
        return slave.names_with("output") + slave.names_with("local")

    def frame_names(self, slave_number):
        """Names of the values an observer gets for slave ``slave_number``: inputs, then
        outputs and locals (``input_names + output_names``)."""
        return self.input_names(slave_number) + self.output_names(slave_number)

    def order(self):
        """Slave numbers in the Gauss-Seidel order (topological on direct feedthrough).

        Raises
        ------
        ScenarioError
            The connections close an algebraic loop (a cycle of direct feedthrough).
        """
        count = len(self.slaves)
        before = {n: set() for n in range(count)}
        for c in self.connections:
            target = self.slaves[self._by_name[c.target_slave]]
            if c.target_variable in target.feedthrough_inputs():
                before[self._by_name[c.target_slave]].add(self._by_name[c.source_slave])
        order, placed = [], set()
        while len(order) < count:
            ready = [n for n in range(count) if n not in placed and before[n] <= placed]
            if not ready:
                raise ScenarioError(self._loop_message([n for n in range(count) if n not in placed]))
            order.append(ready[0])
            placed.add(ready[0])
        return order

    def _feedthrough_cycle(self, numbers):
        """The shortest cycle of direct feedthrough among slaves ``numbers``, as a list of
        ``(connection, output)``: each connection into an input on which ``output`` of
        the target slave depends directly (the next connection's source); None if the
        slaves only form a cycle as wholes (an input feeds some output, not the next one)."""
        inside = set(numbers)
        # From an output: the connections it feeds, each with the outputs of its target
        # that depend directly on the input it sets.
        successors = {}
        for c in self.connections:
            source, target = self._by_name[c.source_slave], self._by_name[c.target_slave]
            if source in inside and target in inside:
                outputs = [v.name for v in self.slaves[target].variables
                           if v.causality == "output" and c.target_variable in v.depends_on]
                successors.setdefault((source, c.source_variable), []).extend(
                    (c, (target, name)) for name in outputs)
        best = None
        for start in successors:  # breadth first from each output: the shortest way back
            queue, seen = [(start, [])], {start}
            for node, path in queue:  # (the queue grows as it is read)
                if best is not None and len(path) + 1 >= len(best):
                    break
                for connection, following in successors.get(node, ()):
                    step = path + [(connection, following[1])]
                    if following == start:
                        best = step
                        break
                    if following not in seen:
                        seen.add(following)
                        queue.append((following, step))
        return best

    def _loop_message(self, numbers):
        """The ScenarioError text of an algebraic loop among slaves ``numbers``: the
        connections and variables of the loop, and what to do."""
        names = ", ".join(self.slaves[n].name for n in numbers)
        cycle = self._feedthrough_cycle(numbers)
        text = f"the connections form an algebraic loop (direct feedthrough in a cycle) between slaves {names}"
        assumed = {}  # slave name -> its outputs in the loop whose dependencies are assumed
        if cycle is None:
            links = [f"{c.source_slave}.{c.source_variable} -> {c.target_slave}.{c.target_variable}"
                     for c in self.connections
                     if self._by_name[c.source_slave] in numbers and self._by_name[c.target_slave] in numbers
                     and c.target_variable in self.slaves[self._by_name[c.target_slave]].feedthrough_inputs()]
            text += f" (connections into inputs with direct feedthrough: {', '.join(links)})"
        else:
            hops = []
            for connection, output in cycle:
                target = self.slave(connection.target_slave)
                undeclared = output in target.assumed_dependencies()
                if undeclared:
                    assumed.setdefault(target.name, []).append(output)
                hops.append(f"{connection.source_slave}.{connection.source_variable} -> "
                            f"{connection.target_slave}.{connection.target_variable}, on which "
                            f"{target.name}.{output} depends directly"
                            + (" (not declared: assumed)" if undeclared else ""))
            text += ": " + "; ".join(hops)
        if not assumed:
            return text + "; break it with a slave whose outputs do not depend directly on its inputs"
        for name, outputs in assumed.items():
            every = self.slave(name).assumed_dependencies()
            text += (f". The FMU of '{name}' declares no dependencies for its output(s) {', '.join(every)} "
                     "in its ModelStructure, and FMI then takes each to depend directly on every input")
        return text + (": declare the dependencies each output has, dependencies=\"\" for one without direct "
                       "feedthrough (on its Unknown (FMI 2.0) or Output (FMI 3.0) element; pythonfmu 0.7 "
                       "writes none: see docs/third_party_fmus.md, 'Output dependencies')")

    # -- running ---------------------------------------------------------------------------
    def _prepare(self, start_time_ns):
        count = len(self.slaves)
        base = 0
        for step in self.step_ns:
            base = math.gcd(base, step)
        self.base_step_ns = base
        self.decimation = [step // base for step in self.step_ns]
        self._order = self.order()
        # One frame per slave: [feedthrough inputs | other inputs | outputs + locals];
        # ports are views on it, so an observer copies a slave's values in one go.
        self._frames, self._out_ports, self._early, self._late = [], [], [], []
        self._input_slot = []  # per slave: input name -> (early?, position in port)
        for number, slave in enumerate(self.slaves):
            early, late = self._split_inputs(number)
            outputs = self.output_names(number)
            frame = np.zeros(len(early) + len(late) + len(outputs))
            frame[: len(early) + len(late)] = [slave.variable(n).start for n in early + late]
            self._frames.append(frame)
            bounds = (0, len(early), len(early) + len(late), len(frame))
            ports = []
            for names, lo, hi in ((early, bounds[0], bounds[1]), (late, bounds[1], bounds[2]),
                                  (outputs, bounds[2], bounds[3])):
                ports.append(slave.real_port([slave.index(n) for n in names], frame[lo:hi])
                             if names else None)
            self._early.append(ports[0])
            self._late.append(ports[1])
            self._out_ports.append(ports[2])
            slots = {n: (0, k) for k, n in enumerate(early)}
            slots.update({n: (1, k) for k, n in enumerate(late)})
            self._input_slot.append(slots)
        out_pos = [{n: k for k, n in enumerate(self.output_names(i))} for i in range(count)]
        # Links: for each port, (position, source values, source position).
        self._links = [[[], []] for _ in range(count)]
        self._held = [[None, None] for _ in range(count)]
        for c in self.connections:
            target = self._by_name[c.target_slave]
            kind, position = self._input_slot[target][c.target_variable]
            source = self._by_name[c.source_slave]
            self._links[target][kind].append(
                (position, self._out_ports[source].values, out_pos[source][c.source_variable]))
        for number in range(count):
            for kind, port in enumerate((self._early[number], self._late[number])):
                if port is not None:
                    self._held[number][kind] = port.values.copy()
        # Events per slave, sorted by time (stable: declaration order within a time).
        self._events = [[] for _ in range(count)]
        for event in sorted(self.events, key=lambda e: e.time_ns):
            self._events[self._by_name[event.slave]].append(event)
        self._next_event = [0] * count
        self._manip = [[dict(), dict()] for _ in range(count)]  # per port: position -> _Manipulation
        self._touched = [[[False], [False]] for _ in range(count)]
        self._param_original = [dict() for _ in range(count)]
        self._start_time_ns = int(start_time_ns)

    def _apply_events(self, number, time_ns):
        events = self._events[number]
        slave = self.slaves[number]
        while self._next_event[number] < len(events) and events[self._next_event[number]].time_ns <= time_ns:
            event = events[self._next_event[number]]
            self._next_event[number] += 1
            variable = slave.variable(event.variable)
            if variable.causality == "parameter":
                index = slave.index(event.variable)
                current = float(slave.get_real([index])[0])
                original = self._param_original[number].setdefault(index, current)
                value = {
                    "override": event.value,
                    "bias": current + event.value,
                    "reset": original,
                }[event.action]
                slave.set_real([index], np.array([value]))
                continue
            kind, position = self._input_slot[number][event.variable]
            table = self._manip[number][kind]
            manip = table.setdefault(position, _Manipulation())
            if event.action == "override":
                manip.override = float(event.value)
            elif event.action == "bias":
                manip.bias = float(event.value)
            else:
                table.pop(position, None)
            self._touched[number][kind][0] = True

    def _make_write(self, number, kind):
        """The operation that sets one input port of a slave (links, then manipulations)."""
        port = (self._early, self._late)[kind][number]
        values, write = port.values, port.write
        links = self._links[number][kind]
        held = self._held[number][kind]
        manip = self._manip[number][kind]
        touched = self._touched[number][kind]
        connected = {position for position, _, _ in links}
        unconnected = [p for p in range(len(values)) if p not in connected]

        def write_inputs(time_ns):
            for position, source, source_position in links:
                values[position] = source[source_position]
            if touched[0]:
                # Unconnected inputs start from their held value, so a bias does not
                # accumulate and a reset restores them.
                for position in unconnected:
                    values[position] = held[position]
                for position, m in manip.items():
                    base = values[position] if m.override is None else m.override
                    values[position] = base + m.bias
                touched[0] = bool(manip)
            write()

        return write_inputs

    def _make_observe(self, number):
        frame = self._frames[number]
        calls = [o.bind(number, frame) for o in self.observers]
        if len(calls) == 1:
            return calls[0]

        def observe(time_ns):
            for call in calls:
                call(time_ns)

        return observe

    def _make_step(self, number):
        return self.slaves[number].stepper(self.step_ns[number])

    def _plan(self):
        """Per slot of the decimation period: the operations and (slave, phase) of each."""
        period = 1
        for d in self.decimation:
            period = period * d // math.gcd(period, d)
        ops = {}
        for number in range(len(self.slaves)):
            ops[number] = {
                "early": self._make_write(number, 0) if self._early[number] is not None else None,
                "read": self._out_ports[number].read if self._out_ports[number] is not None else None,
                "late": self._make_write(number, 1) if self._late[number] is not None else None,
                "observe": self._make_observe(number) if self.observers else None,
                "step": self._make_step(number),
            }
        natives = self._native_operations(ops) if self.native else None
        plans, infos, dues, slots = [], [], [], []
        for slot in range(period):
            due = [k for k in self._order if slot % self.decimation[k] == 0]
            plan, info, native = [], [], []
            for phase, names in ((2, ("early", "read")), (3, ("late",)), (_OBSERVE, ("observe",)),
                                 (5, ("step",))):
                for k in due:
                    for name in names:
                        if ops[k][name] is not None:
                            if native is not None and natives is not None:
                                operations = natives[k][name]
                                native = None if operations is None else native + [
                                    (len(plan), kind, payload) for kind, payload in operations]
                            plan.append(ops[k][name])
                            info.append((k, phase))
            plans.append(plan)
            infos.append(info)
            dues.append(due)
            slots.append(native if natives is not None else None)
        return period, plans, infos, dues, slots

    def _native_operations(self, ops):
        """Per slave and operation of :meth:`_plan`: its native form (a list of
        ``(kind, payload)`` for :class:`~cmmvib.cosim.native.NativeLoop`) or None."""
        natives = {}
        for number, slave in enumerate(self.slaves):
            step = slave.native_stepper(self.step_ns[number])
            forms = {"step": None if step is None else [("step", step)],
                     "observe": [("record", number)]}
            for kind, port in ((0, self._early[number]), (1, self._late[number])):
                call = None if port is None else port.native_call("write")
                links = [(port.values, position, source, source_position)
                         for position, source, source_position in self._links[number][kind]]
                forms[("early", "late")[kind]] = None if call is None else [
                    ("link", links), ("set", call)]
            port = self._out_ports[number]
            call = None if port is None else port.native_call("read")
            forms["read"] = None if call is None else [("get", call)]
            natives[number] = {name: forms[name] if op is not None else None
                               for name, op in ops[number].items()}
        return natives

    def _native_loop(self, period, slots, start_time_ns):
        """The compiled :class:`~cmmvib.cosim.native.NativeLoop` of the run, or None."""
        if not any(slot is not None for slot in slots):
            return None  # no point has only native slaves due, or Master.native is off
        from cmmvib.cosim.native import NativeLoop

        sinks = [[observer.sink(number, frame) for observer in self.observers]
                 for number, frame in enumerate(self._frames)]
        if any(sink is None for own in sinks for sink in own):
            return None  # an observer that must see each point as it happens
        try:
            return NativeLoop(period, slots, self._frames, sinks, self._order,
                              [slave.name for slave in self.slaves], start_time_ns,
                              self.base_step_ns)
        except BuildError:
            return None

    def _inputs_plain(self):
        """Whether no input is manipulated (the native loop only moves connected values)."""
        for tables, touched in zip(self._manip, self._touched):
            if tables[0] or tables[1] or touched[0][0] or touched[1][0]:
                return False
        return True

    def run(self, start_time_ns, stop_time_ns, progress=None):
        """Run from ``start_time_ns`` to ``stop_time_ns`` (int ns).

        Parameters
        ----------
        start_time_ns, stop_time_ns : int
            Start and stop; ``stop - start`` must be a multiple of every slave's step.
        progress : callable, optional
            Called as ``progress(fraction_done)`` about a hundred times during the run.

        Returns
        -------
        int
            The number of base steps taken.

        Raises
        ------
        SlaveError
            One or more slaves failed at a point; all of them are named. Also a slave whose
            ``setup`` or ``start`` raised (other than a cmmvib error, raised as it is).
        ScenarioError
            The timing does not fit the steps, or the connections form an algebraic loop.
        """
        start_time_ns, stop_time_ns = int(start_time_ns), int(stop_time_ns)
        for slave, step in zip(self.slaves, self.step_ns):
            if (stop_time_ns - start_time_ns) % step:
                raise ScenarioError(
                    f"the run length {(stop_time_ns - start_time_ns) * 1e-9:g} s is not a "
                    f"multiple of slave '{slave.name}''s step {step * 1e-9:g} s"
                )
        self._prepare(start_time_ns)
        self.time_ns = start_time_ns
        self.stop_time_ns = stop_time_ns
        started_observers = []
        error = None
        try:
            self._set_up(start_time_ns, stop_time_ns)
            for observer in self.observers:
                observer.start(self)
                started_observers.append(observer)
            return self._loop(start_time_ns, stop_time_ns, progress)
        except BaseException as exc:
            error = exc
            raise
        finally:
            for observer in started_observers:
                try:
                    observer.finish(error)
                except Exception:  # noqa: BLE001 - finishing must not hide the real error
                    if error is None:
                        raise
            interrupted = None
            for slave in self.slaves:
                try:
                    slave.end()
                except Exception:  # noqa: BLE001 - end() must not hide the real error
                    pass
                except BaseException as exc:  # Ctrl-C while one ends: end the others first
                    interrupted = interrupted or exc
            if interrupted is not None:
                raise interrupted

    def _set_up(self, start_time_ns, stop_time_ns):
        """``setup`` then ``start`` every slave; a slave that raises anything but a cmmvib
        error (an FMU's FmuError names its call) fails as at a point: a SlaveError naming it."""
        for method, arguments in (("setup", (start_time_ns, stop_time_ns)), ("start", ())):
            for number, slave in enumerate(self.slaves):
                try:
                    getattr(slave, method)(*arguments)
                except CmmvibError:
                    raise
                except Exception as exc:  # noqa: BLE001 - a Python slave's (a controller's) own error
                    raise self._fail([(number, exc)], start_time_ns) from exc

    def _fail(self, failures, time_ns):
        for number, _exc in failures:
            self.broken.add(number)
        names = ", ".join(self.slaves[n].name for n, _ in failures)
        # (an error without a message, MemoryError() or a bare assert's, by its type)
        details = "; ".join(f"{self.slaves[n].name}: {str(exc) or type(exc).__name__}" for n, exc in failures)
        return SlaveError(
            f"slave(s) {names} failed at t = {time_ns * 1e-9:.6f} s: {details}",
            slave=self.slaves[failures[0][0]].name,
            time=time_ns * 1e-9,
            causes=[exc for _, exc in failures],
        )

    def _loop(self, start_time_ns, stop_time_ns, progress):
        base = self.base_step_ns
        total = (stop_time_ns - start_time_ns) // base
        period, plans, infos, dues, slots = self._plan()
        native = self._native_loop(period, slots, start_time_ns)
        pending = [e.time_ns for events in self._events for e in events]
        next_event_ns = min(pending) if pending else None
        progress_every = max(1, total // 100)
        n = 0
        while n < total:
            time_ns = start_time_ns + n * base
            slot = n % period
            if (native is not None and native.runs(slot)
                    and (next_event_ns is None or time_ns < next_event_ns) and self._inputs_plain()):
                steps = total - n
                if next_event_ns is not None:  # every point it runs is before the next event
                    steps = min(steps, -(-(next_event_ns - time_ns) // base))
                if progress is not None:  # it ends at the next point that reports progress
                    steps = min(steps, -n % progress_every + 1)
                try:
                    done, failure = native.run(n, steps)
                except BaseException:  # Ctrl-C, an observer's error: its points were made
                    self.time_ns = start_time_ns + (n + max(native.done - 1, 0)) * base
                    raise
                if failure is not None:
                    self._native_failure(failure, n + done, period, plans, infos, start_time_ns)
                if done:
                    self.time_ns = start_time_ns + (n + done - 1) * base
                    n += done
                    if progress is not None and (n - 1) % progress_every == 0:
                        progress((n - 1) / total)
                    continue
            self.time_ns = time_ns
            if next_event_ns is not None and time_ns >= next_event_ns:
                next_event_ns = self._events_due(dues[slot], time_ns)
            plan = plans[slot]
            try:
                for op in plan:
                    op(time_ns)
            except Exception as exc:  # noqa: BLE001 - collected, raised below
                position = next(i for i, candidate in enumerate(plan) if candidate is op)
                if infos[slot][position][1] == _OBSERVE:
                    raise  # an observer's own error (a full disk), not a slave's: as the C loop
                raise self._fail(self._collect(plan, infos[slot], position, exc, time_ns), time_ns) from None
            if progress is not None and n % progress_every == 0:
                progress(n / total)
            n += 1
        self.time_ns = stop_time_ns
        if progress is not None:
            progress(1.0)
        return total

    def _native_failure(self, failure, n, period, plans, infos, start_time_ns):
        """Raise the SlaveError of an operation that failed in the native loop at point ``n``.

        The failing operation's own error (the one its Python form raises), then the rest
        of its phase in Python for the other slaves, as for any failure."""
        position, kind, payload, status = failure
        time_ns = start_time_ns + n * self.base_step_ns
        self.time_ns = time_ns
        slot = n % period
        try:
            if kind == "step":
                payload.fail(time_ns, status)
            else:
                payload.fail(status)
        except Exception as exc:  # noqa: BLE001 - collected, raised below
            raise self._fail(self._collect(plans[slot], infos[slot], position, exc, time_ns),
                             time_ns) from None
        raise AssertionError(f"the native {kind} failed with status {status} but raised nothing")

    def _events_due(self, due, time_ns):
        """Apply the due slaves' events up to ``time_ns``; return the next event time."""
        failures = []
        for k in due:
            try:
                self._apply_events(k, time_ns)
            except Exception as exc:  # noqa: BLE001 - collected, raised below
                failures.append((k, exc))
        if failures:
            raise self._fail(failures, time_ns)
        pending = [events[i].time_ns for events, i in zip(self._events, self._next_event)
                   if i < len(events)]
        return min(pending) if pending else None

    def _collect(self, plan, info, position, exc, time_ns):
        """After ``plan[position]`` raised: run the rest of that phase for the other
        slaves, collecting their failures too."""
        failed_slave, phase = info[position]
        failures = [(failed_slave, exc)]
        for op, (k, op_phase) in zip(plan[position + 1:], info[position + 1:]):
            if op_phase != phase or k in {f for f, _ in failures}:
                continue
            try:
                op(time_ns)
            except Exception as other:  # noqa: BLE001 - collected
                failures.append((k, other))
        return failures
