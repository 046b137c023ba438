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
4. **Observers** see the inputs and outputs of every due slave at ``t``.
5. **Steps.** Every due slave does ``do_step(t, step_ns)``.

Manipulations (libcosim style): ``override`` replaces an input's value from then on
(winning over a connection), ``bias`` adds to it, ``reset`` removes both. On a parameter,
``override`` sets it, ``bias`` adds to its current value, ``reset`` restores the value
it had before its first event. The values an input really received, manipulations
included, are what the observers see.

A slave that raises is marked broken; the other due slaves still run their phase, the
failures of the point are collected, and one :class:`~cmmvib.cosim.errors.SlaveError`
is raised naming every failing slave and the time. ``end()`` is called on every slave
and observers are finished in every case.
"""

import math
from dataclasses import dataclass

import numpy as np

from cmmvib.cosim.errors import ScenarioError, SlaveError

__all__ = [
    "EVENT_ACTIONS",
    "Connection",
    "Event",
    "Observer",
    "Master",
]

#: The actions an event can take on a variable.
EVENT_ACTIONS = ("override", "bias", "reset")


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

    def observe(self, slave_number, time_ns, input_values, output_values):
        """Values of slave number ``slave_number`` (see :attr:`Master.slaves`) at ``time_ns``.

        ``input_values`` follow ``Master.input_names(slave_number)``, ``output_values``
        follow ``Master.output_names(slave_number)`` (outputs then locals). The arrays are
        reused: copy what you keep.
        """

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

    def __init__(self):
        self.slaves = []
        self.step_ns = []
        self.connections = []
        self.events = []
        self.observers = []
        self.broken = set()
        self.time_ns = None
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
            raise ValueError(
                f"event on '{event.slave}.{event.variable}': only inputs and parameters "
                f"can be manipulated, this is a {variable.causality}"
            )
        self.events.append(event)

    def add_observer(self, observer):
        """Add an :class:`Observer` (it only reads)."""
        self.observers.append(observer)

    # -- introspection for observers -------------------------------------------------------
    def input_names(self, slave_number):
        """Names of the inputs of slave ``slave_number``, in the order observers get them."""
        return self.slaves[slave_number].names_with("input")

    def output_names(self, slave_number):
        """Names of the outputs then locals of slave ``slave_number``."""
        slave = self.slaves[slave_number]
        return slave.names_with("output") + slave.names_with("local")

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
                loop = [self.slaves[n].name for n in range(count) if n not in placed]
                raise ScenarioError(
                    "the connections form an algebraic loop (direct feedthrough in a cycle) "
                    f"between slaves {', '.join(loop)}; break it with a slave whose outputs "
                    "do not depend directly on its inputs"
                )
            order.append(ready[0])
            placed.add(ready[0])
        return order

    # -- running ---------------------------------------------------------------------------
    def _prepare(self, start_time_ns):
        count = len(self.slaves)
        base = 0
        for step in self.step_ns:
            base = math.gcd(base, step)
        self.base_step_ns = base
        self.decimation = [step // base for step in self.step_ns]
        self._order = self.order()
        # Output ports: outputs then locals, read in phase 2.
        self._out_ports, self._out_pos = [], []
        for slave in self.slaves:
            names = slave.names_with("output") + slave.names_with("local")
            self._out_ports.append(slave.real_port([slave.index(n) for n in names]))
            self._out_pos.append({name: k for k, name in enumerate(names)})
        # Input ports: all inputs, split into early (some output depends on them
        # directly: set in phase 2) and late (set in phase 3).
        self._in_all, self._early, self._late = [], [], []
        self._links_early, self._links_late = [], []
        sources = {(c.target_slave, c.target_variable): c for c in self.connections}
        for slave in self.slaves:
            names = slave.names_with("input")
            start_values = np.array([slave.variable(n).start for n in names], dtype=float)
            self._in_all.append(start_values.copy())
            feed = set(slave.feedthrough_inputs())
            for early, ports, links in (
                (True, self._early, self._links_early),
                (False, self._late, self._links_late),
            ):
                chosen = [k for k, n in enumerate(names) if (n in feed) == early]
                if not chosen:
                    ports.append(None)
                    links.append([])
                    continue
                port = slave.real_port([slave.index(names[k]) for k in chosen])
                held = start_values[chosen]
                port.values[:] = held
                link, unconnected = [], []
                for j, k in enumerate(chosen):
                    c = sources.get((slave.name, names[k]))
                    if c is None:
                        unconnected.append(j)
                    else:
                        src = self._by_name[c.source_slave]
                        link.append((j, self._out_ports[src].values, self._out_pos[src][c.source_variable]))
                ports.append((port, chosen, np.array(chosen, dtype=np.intp), held,
                              np.array(unconnected, dtype=np.intp), [False]))
                links.append(link)
        # Events per slave, sorted by time (stable: declaration order within a time).
        self._events = [[] for _ in range(count)]
        for event in sorted(self.events, key=lambda e: e.time_ns):
            self._events[self._by_name[event.slave]].append(event)
        self._next_event = [0] * count
        self._manip = [dict() for _ in range(count)]  # input position -> _Manipulation
        self._param_original = [dict() for _ in range(count)]
        self._start_time_ns = int(start_time_ns)

    def _apply_events(self, number, time_ns):
        events = self._events[number]
        slave = self.slaves[number]
        input_names = self.input_names(number)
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
            position = input_names.index(event.variable)
            manip = self._manip[number].setdefault(position, _Manipulation())
            if event.action == "override":
                manip.override = float(event.value)
            elif event.action == "bias":
                manip.bias = float(event.value)
            else:
                self._manip[number].pop(position, None)
            for entry in (self._early[number], self._late[number]):
                if entry is not None:
                    entry[5][0] = True

    def _write_inputs(self, number, ports, links):
        entry = ports[number]
        if entry is None:
            return
        port, chosen, chosen_array, held, unconnected, touched = entry
        values = port.values
        for j, src_values, src_pos in links[number]:
            values[j] = src_values[src_pos]
        if touched[0]:
            values[unconnected] = held[unconnected]
            manip = self._manip[number]
            for j, k in enumerate(chosen):
                m = manip.get(k)
                if m is not None:
                    values[j] = (values[j] if m.override is None else m.override) + m.bias
            touched[0] = bool(manip)
        self._in_all[number][chosen_array] = values
        port.write()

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
            One or more slaves failed at a point; all of them are named.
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
        started_observers = []
        error = None
        try:
            for slave in self.slaves:
                slave.setup(start_time_ns, stop_time_ns)
            for slave in self.slaves:
                slave.start()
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
            for slave in self.slaves:
                try:
                    slave.end()
                except Exception:  # noqa: BLE001 - end() must not hide the real error
                    pass

    def _fail(self, failures, time_ns):
        for number, _exc in failures:
            self.broken.add(number)
        names = ", ".join(self.slaves[n].name for n, _ in failures)
        details = "; ".join(f"{self.slaves[n].name}: {exc}" for n, exc in failures)
        return SlaveError(
            f"slave(s) {names} failed at t = {time_ns * 1e-9:.6f} s: {details}",
            slave=self.slaves[failures[0][0]].name,
            time=time_ns * 1e-9,
            causes=[exc for _, exc in failures],
        )

    def _loop(self, start_time_ns, stop_time_ns, progress):
        base = self.base_step_ns
        total = (stop_time_ns - start_time_ns) // base
        order = self._order
        decimation = self.decimation
        slaves = self.slaves
        steps = self.step_ns
        out_ports = self._out_ports
        early, late = self._early, self._late
        links_early, links_late = self._links_early, self._links_late
        in_all = self._in_all
        observers = self.observers
        has_events = [bool(e) for e in self._events]
        progress_every = max(1, total // 100)
        write = self._write_inputs
        period = 1
        for d in decimation:
            period = period * d // math.gcd(period, d)
        schedule = [tuple(k for k in order if n % decimation[k] == 0) for n in range(period)]
        for n in range(total):
            time_ns = start_time_ns + n * base
            self.time_ns = time_ns
            due = schedule[n % period]
            failures = []
            for k in due:
                if has_events[k]:
                    try:
                        self._apply_events(k, time_ns)
                    except Exception as exc:  # noqa: BLE001 - collected, raised below
                        failures.append((k, exc))
                    if self._next_event[k] >= len(self._events[k]):
                        has_events[k] = False
            if failures:
                raise self._fail(failures, time_ns)
            for k in due:
                try:
                    write(k, early, links_early)
                    out_ports[k].read()
                except Exception as exc:  # noqa: BLE001 - collected, raised below
                    failures.append((k, exc))
            if failures:
                raise self._fail(failures, time_ns)
            for k in due:
                try:
                    write(k, late, links_late)
                except Exception as exc:  # noqa: BLE001 - collected, raised below
                    failures.append((k, exc))
            if failures:
                raise self._fail(failures, time_ns)
            for observer in observers:
                for k in due:
                    observer.observe(k, time_ns, in_all[k], out_ports[k].values)
            for k in due:
                try:
                    slaves[k].do_step(time_ns, steps[k])
                except Exception as exc:  # noqa: BLE001 - collected, raised below
                    failures.append((k, exc))
            if failures:
                raise self._fail(failures, time_ns)
            if progress is not None and n % progress_every == 0:
                progress(n / total)
        self.time_ns = stop_time_ns
        if progress is not None:
            progress(1.0)
        return total
