"""The one slave lifecycle that every co-simulation participant implements.

A *slave* is anything the master steps: an FMU (:class:`cmmvib.cosim.fmu_slave.FmuSlave`)
or a Python object (:class:`PythonSlave`). The master has no special cases: it only
uses the methods of :class:`Slave`, in this order::

    setup(start_time_ns, stop_time_ns)     once
    set_real(...)                          parameters and start values (optional)
    start()                                once: initialisation is over
    repeat, at t = start, start + step_ns, ...:
        set_real(inputs)                   inputs valid at time t
        get_real(outputs)                  outputs at time t, for the inputs just set
        do_step(t, step_ns)                advance the state from t to t + step_ns
    end()                                  once, also after a failure

Semantics (the same as FMI 2.0 co-simulation):

* ``get_real`` returns the outputs *at the current communication point*. An output
  that declares an input in :attr:`Variable.depends_on` (direct feedthrough) must
  reflect the value of that input set just before; the master orders slaves by these
  declarations (Gauss-Seidel), so a slave with feedthrough sees inputs computed at the
  same time ``t``. An output that declares no dependency may change only in
  ``do_step``.
* ``do_step(current_time_ns, step_ns)`` is called with the time the slave is at and
  must leave it at ``current_time_ns + step_ns``; after it, ``get_real`` gives the
  outputs at the new time. Time is an integer count of nanoseconds; floats only at
  the edges (``time_ns * 1e-9``).
* Variables are addressed by *index*: the position in :attr:`Slave.variables`.
  :meth:`Slave.index` turns names into indices once; the stepping loop then only
  passes index arrays. :meth:`Slave.real_port` gives a preallocated buffer bound to a
  fixed set of indices, which is how the master moves values fast.
* A slave signals failure by raising: an FMU-backed slave raises
  :class:`~cmmvib.cosim.errors.FmuError`, a Python slave any exception; the master
  marks it broken, collects the failures of the step and raises one
  :class:`~cmmvib.cosim.errors.SlaveError`. A NaN or infinite *output* is a failure
  for every kind of slave, named with its variable and time when its port reads it
  (a *local* may hold nan, "not computed", as the controller's do).

Writing a Python slave (e.g. a controller) means subclassing :class:`PythonSlave`,
declaring variables and overriding one or two hooks::

    class Gain(PythonSlave):
        def __init__(self, name, gain):
            super().__init__(name, [
                Variable("u", "input", unit="V"),
                Variable("y", "output", unit="V", depends_on=("u",)),
                Variable("gain", "parameter", unit="1", start=gain),
            ])
            self._u, self._y, self._gain = self.index("u", "y", "gain")

        def calculate_outputs(self, current_time_ns):
            self.values[self._y] = self.values[self._gain] * self.values[self._u]

:meth:`PythonSlave.calculate_outputs` computes outputs that have direct feedthrough
from the current inputs and state. It is called lazily, by ``get_real`` and by
``do_step``, whenever inputs were set or the slave stepped since its last call, so it
always runs before the ``do_step`` of the same point; it must not change internal state
(it can run more than once per point). :meth:`PythonSlave.step` advances internal state
and may set outputs without feedthrough. A discrete controller sampled at ``t`` therefore computes
``u(t)`` from ``y(t)`` in ``calculate_outputs`` and updates its estimator in ``step``;
the master holds its outputs constant until its next step (zero-order hold).
"""

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "CAUSALITIES",
    "Variable",
    "RealPort",
    "Slave",
    "PythonSlave",
]

#: The causalities a variable can have (FMI 2.0 names; ``calculatedParameter`` maps
#: to ``local`` and ``independent`` is never exposed).
CAUSALITIES = ("input", "output", "parameter", "local")


@dataclass(frozen=True)
class Variable:
    """A real-valued variable a slave exposes.

    Parameters
    ----------
    name : str
        Unique name within the slave, e.g. ``"motor_torque"``.
    causality : {"input", "output", "parameter", "local"}
        ``input``: set by the master from connections or events; ``output``: read
        by the master; ``parameter``: set before :meth:`Slave.start` (and by events
        when the slave allows it); ``local``: an internal, logged but not connectable.
    unit : str, optional
        Unit, e.g. ``"N.m"``, ``"V"``, ``"1"``; empty when unknown.
    start : float, optional
        Start (default) value.
    description : str, optional
        One line for humans.
    depends_on : tuple of str, optional
        For an output: the inputs it depends on *directly* (direct feedthrough). Empty
        means the output changes only in ``do_step``. Ignored for other causalities.
    value_reference : int, optional
        FMI value reference (FMU-backed slaves only).
    """

    name: str
    causality: str
    unit: str = ""
    start: float = 0.0
    description: str = ""
    depends_on: tuple = field(default_factory=tuple)
    value_reference: int | None = None

    def __post_init__(self):
        if self.causality not in CAUSALITIES:
            raise ValueError(
                f"variable '{self.name}': causality '{self.causality}' is not one of "
                f"{', '.join(CAUSALITIES)}"
            )
        object.__setattr__(self, "depends_on", tuple(self.depends_on))


class RealPort:
    """A preallocated buffer bound to a fixed list of a slave's variables.

    The master creates ports once and then, at every step, fills ``values`` and
    calls :meth:`write`, or calls :meth:`read` and uses ``values``. This base
    implementation goes through :meth:`Slave.set_real` / :meth:`Slave.get_real`;
    FMU-backed slaves override it with raw FMI calls on shared memory.

    Parameters
    ----------
    slave : Slave
        The slave the port belongs to.
    indices : sequence of int
        Variable indices (positions in ``slave.variables``).
    values : numpy.ndarray, optional
        Storage to use (a contiguous float64 array of ``len(indices)``, e.g. a slice
        of a larger frame the master logs in one copy); a new array by default.
    """

    def __init__(self, slave, indices, values=None):
        self.slave = slave
        self.indices = np.asarray(indices, dtype=np.intp)
        if values is None:
            values = np.zeros(len(self.indices))
        if values.dtype != np.float64 or not values.flags.c_contiguous or len(values) != len(self.indices):
            raise ValueError("port storage must be a contiguous float64 array of one value per index")
        self.values = values
        # The outputs among the port's variables, which must be finite when read (locals
        # may hold nan for "not computed"): a slice when they are consecutive, else their
        # positions; None when the port has none.
        outputs = [k for k, i in enumerate(self.indices) if slave.variables[i].causality == "output"]
        self._outputs = (slice(outputs[0], outputs[-1] + 1)
                         if outputs and outputs == list(range(outputs[0], outputs[-1] + 1))
                         else (np.array(outputs, dtype=np.intp) if outputs else None))

    def write(self):
        """Send ``values`` to the slave."""
        self.slave.set_real(self.indices, self.values)

    def read(self, time_ns=None):
        """Fetch the variables from the slave into ``values`` and return ``values``.

        ``time_ns`` is ignored: it lets the master call every operation alike.

        Raises
        ------
        ValueError
            An output (not a local) is NaN or infinite, naming it and the slave's time,
            as an FMU's port does: the next slave must not be fed a value that means
            the model diverged. (Locals may hold nan: "not computed".)
        """
        self.values[:] = self.slave.get_real(self.indices)
        self._check_outputs()
        return self.values

    def _check_outputs(self):
        outputs = self._outputs
        if outputs is None:
            return
        checked = self.values[outputs].tolist()
        if all(map(math.isfinite, checked)):
            return
        slave = self.slave
        names = [slave.variables[i].name for i in self.indices[outputs]]
        bad = [n for n, v in zip(names, checked) if not math.isfinite(v)]
        time_ns = getattr(slave, "current_time_ns", None)
        when = "" if time_ns is None else f" at t = {time_ns * 1e-9:.6f} s"
        raise ValueError(f"slave '{slave.name}' ({type(slave).__name__}) output a non-finite value for "
                         f"{', '.join(bad)}{when}; a slave's outputs must be finite")

    def native_call(self, direction):
        """The port's C function for the master's native loop, or None (the default).

        ``direction`` is ``"write"`` or ``"read"``. A port that returns a
        :class:`~cmmvib.cosim.native.NativeCall` lets the master make the call from C at
        the points where only such slaves are due (see :mod:`cmmvib.cosim.native`).
        """
        return None


class Slave:
    """Base class of every slave: the lifecycle the master relies on.

    Parameters
    ----------
    name : str
        Instance name, unique within a simulation (used in connections, logs and
        error messages).
    variables : sequence of Variable
        Everything the slave exposes, in a fixed order (the order defines indices).

    Notes
    -----
    Subclasses implement :meth:`set_real`, :meth:`get_real`, :meth:`do_step` and, if
    needed, :meth:`setup`, :meth:`start`, :meth:`end`. See the module docstring for the
    call order and the meaning of each call.
    """

    def __init__(self, name, variables):
        self.name = str(name)
        self.variables = tuple(variables)
        self._index = {}
        for position, variable in enumerate(self.variables):
            if variable.name in self._index:
                raise ValueError(f"slave '{self.name}': variable '{variable.name}' declared twice")
            self._index[variable.name] = position
        for variable in self.variables:
            if variable.causality != "output":
                continue
            for name in variable.depends_on:
                if name not in self._index or self.variables[self._index[name]].causality != "input":
                    raise ValueError(
                        f"slave '{self.name}': output '{variable.name}' depends on "
                        f"'{name}', which is not an input of this slave"
                    )

    # -- introspection -----------------------------------------------------------------
    def index(self, *names):
        """Indices of variables by name.

        Parameters
        ----------
        *names : str
            Variable names.

        Returns
        -------
        int or tuple of int
            One index for one name, a tuple otherwise.

        Raises
        ------
        KeyError
            A name is not a variable of this slave; the message lists the known ones.
        """
        try:
            found = tuple(self._index[name] for name in names)
        except KeyError as exc:
            raise KeyError(
                f"slave '{self.name}' has no variable '{exc.args[0]}'; it has: "
                f"{', '.join(self._index)}"
            ) from None
        return found[0] if len(found) == 1 else found

    def has_variable(self, name):
        """Whether the slave exposes a variable called ``name``."""
        return name in self._index

    def variable(self, name):
        """The :class:`Variable` called ``name`` (KeyError naming the slave otherwise)."""
        return self.variables[self.index(name)]

    def names_with(self, causality):
        """Names of the variables of one causality, in declaration order."""
        return [v.name for v in self.variables if v.causality == causality]

    def indices_with(self, causality):
        """Indices of the variables of one causality, in declaration order."""
        return [i for i, v in enumerate(self.variables) if v.causality == causality]

    def feedthrough_inputs(self):
        """Names of the inputs that at least one output depends on directly."""
        names = set()
        for variable in self.variables:
            if variable.causality == "output":
                names.update(variable.depends_on)
        return [n for n in self.names_with("input") if n in names]

    def assumed_dependencies(self):
        """Names of the outputs whose :attr:`Variable.depends_on` is assumed, not declared.

        An FMU output whose ``ModelStructure`` entry has no ``dependencies`` attribute (or
        that has no entry) depends directly on every input, as FMI says; the master names
        these outputs when they close an algebraic loop. Empty by default.
        """
        return ()

    def real_port(self, indices, values=None):
        """A :class:`RealPort` bound to ``indices``, optionally on given storage (see there)."""
        return RealPort(self, indices, values)

    # -- lifecycle -----------------------------------------------------------------------
    def setup(self, start_time_ns, stop_time_ns):
        """Prepare for a run from ``start_time_ns`` to ``stop_time_ns`` (int ns)."""
        self.start_time_ns = int(start_time_ns)
        self.stop_time_ns = int(stop_time_ns)

    def set_real(self, indices, values):
        """Set variables by index (inputs at the current point, or parameters)."""
        raise NotImplementedError

    def get_real(self, indices):
        """Values of variables by index, as a new float array (see module docstring)."""
        raise NotImplementedError

    def start(self):
        """End initialisation; the first ``do_step`` follows."""

    def do_step(self, current_time_ns, step_ns):
        """Advance from ``current_time_ns`` to ``current_time_ns + step_ns`` (int ns)."""
        raise NotImplementedError

    def stepper(self, step_ns):
        """A callable ``step(current_time_ns)`` equal to ``do_step(current_time_ns, step_ns)``.

        The master asks for it once after :meth:`start`; slaves may return something
        faster than the generic closure (FMU-backed slaves call the C function directly).
        """
        do_step = self.do_step

        def step(current_time_ns):
            do_step(current_time_ns, step_ns)

        return step

    def native_stepper(self, step_ns):
        """The slave's step as a C function for the master's native loop, or None (the default).

        A :class:`~cmmvib.cosim.native.NativeStep` equal to :meth:`stepper`'s callable; see
        :mod:`cmmvib.cosim.native`.
        """
        return None

    def end(self):
        """Release resources. Called once, also after a failure; must not raise."""

    def metadata(self):
        """A JSON-able description of the slave for log metadata (name, kind, versions)."""
        return {"name": self.name, "kind": type(self).__name__}


class PythonSlave(Slave):
    """A slave written in Python: values live in one float array.

    Parameters
    ----------
    name : str
        Instance name.
    variables : sequence of Variable
        Declared variables; ``values`` starts at their ``start`` values.

    Attributes
    ----------
    values : numpy.ndarray
        Current value of every variable, by index. Subclasses read inputs and
        parameters from it and write outputs and locals into it.
    current_time_ns : int
        The communication point the slave is at.

    Notes
    -----
    Override :meth:`calculate_outputs` for outputs with direct feedthrough and
    :meth:`step` for state updates (see the module docstring). ``set_real`` marks the
    outputs stale; the next ``get_real`` calls ``calculate_outputs`` once.
    """

    def __init__(self, name, variables):
        super().__init__(name, variables)
        self.values = np.array([v.start for v in self.variables], dtype=float)
        self.current_time_ns = 0
        self._outputs_stale = True

    def setup(self, start_time_ns, stop_time_ns):
        super().setup(start_time_ns, stop_time_ns)
        self.current_time_ns = int(start_time_ns)
        self._outputs_stale = True

    def set_real(self, indices, values):
        self.values[indices] = values
        self._outputs_stale = True

    def get_real(self, indices):
        if self._outputs_stale:
            self._outputs_stale = False
            self.calculate_outputs(self.current_time_ns)
        return self.values[indices]

    def do_step(self, current_time_ns, step_ns):
        if self._outputs_stale:
            self._outputs_stale = False
            self.calculate_outputs(current_time_ns)
        self.step(current_time_ns, step_ns)
        self.current_time_ns = current_time_ns + step_ns
        self._outputs_stale = True

    def real_port(self, indices, values=None):
        indices = list(indices)
        if indices and indices == list(range(indices[0], indices[0] + len(indices))):
            return _SlicePort(self, indices, values)
        return RealPort(self, indices, values)

    def calculate_outputs(self, current_time_ns):
        """Compute outputs with direct feedthrough from the current inputs.

        Must not change internal state: it may run more than once per point.

        Parameters
        ----------
        current_time_ns : int
            The communication point the inputs belong to.
        """

    def step(self, current_time_ns, step_ns):
        """Advance internal state from ``current_time_ns`` by ``step_ns`` (both int ns).

        Called after :meth:`calculate_outputs` for the same point. Outputs without
        direct feedthrough are set here to their values at the new time.
        """


class _SlicePort(RealPort):
    """Port on consecutive variables of a :class:`PythonSlave`: slice copies, no fancy indexing."""

    def __init__(self, slave, indices, values=None):
        super().__init__(slave, indices, values)
        self._slice = slice(int(self.indices[0]), int(self.indices[-1]) + 1)

    def write(self):
        slave = self.slave
        slave.values[self._slice] = self.values
        slave._outputs_stale = True

    def read(self, time_ns=None):
        slave = self.slave
        if slave._outputs_stale:
            slave._outputs_stale = False
            slave.calculate_outputs(slave.current_time_ns)
        self.values[:] = slave.values[self._slice]
        self._check_outputs()
        return self.values
