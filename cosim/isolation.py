"""Crash isolation: run an FMU in its own process, so its crash or hang cannot take the run down.

:class:`IsolatedSlave` implements the :class:`~cmmvib.cosim.slave.Slave` lifecycle in
the parent (the master's process) and runs an in-process
:class:`~cmmvib.cosim.fmu_slave.FmuSlave` in a child process (``python -m
cmmvib.cosim.isolation``, started at :meth:`~IsolatedSlave.setup`). A segfault, an
``abort()``, an exit or a call that does not return within ``step_timeout_s`` in the
FMU's code ends the child, never the parent: the parent raises
:class:`~cmmvib.cosim.errors.FmuError` naming the FMU, the call, the step number and
time, and what happened (the signal, the exit code or the timeout); the master then
fails the run the usual way and the MCAP log is finalised with everything up to the
last completed point.

Exchange, designed for one round trip per step:

* The child builds the slave with the same constructor as the runner
  (:func:`make_fmu_slave`: FMI 2.0 or 3.0, co-simulation or model exchange through
  its integrator), so every kind of FMU can be isolated.
* Values live in shared memory (an anonymous file mapped by both processes): one
  float64 slot per input (direct-feedthrough inputs first) and per output and local.
  Ports in the parent copy into and out of those slots; the child's FMU ports read and
  write them directly (no serialisation of values).
* Commands go through a pipe as 13-byte headers (a command letter, an int64, a payload
  length), replies as 5 bytes. A step is ``S t``: the child sets every input from shared
  memory, calls ``doStep``, reads every output and local into shared memory and
  answers. The parent's next read of outputs is then a copy from shared memory.
* An output read needs a round trip of its own only when an input it depends on
  directly (declared in the model description) changed since the last exchange.
* Errors raised by the child's :class:`FmuSlave` (an error status, a non-finite
  output) travel back pickled and are raised in the parent as they would have been in
  process, at the same call: an output read failing after a step is reported at the
  master's next read, as in process.

The child ignores SIGINT (the parent handles Ctrl-C and ends it) and writes no core
file; on Linux it is killed when its parent dies, even by SIGKILL, so a child hung in its
FMU is never left behind (``PR_SET_PDEATHSIG``). Cost per step: ``benchmarks/bench_isolation.py``.
"""

import mmap
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import tempfile

import numpy as np

from cmmvib.cosim.errors import CmmvibError, FmuError
from cmmvib.cosim.slave import RealPort, Slave

__all__ = ["DEFAULT_STEP_TIMEOUT_S", "DEFAULT_START_TIMEOUT_S", "MAX_TIMEOUT_S", "IsolatedSlave", "make_fmu_slave"]

#: Longest wall time one call into an isolated FMU may take [s] (scenario key
#: ``step_timeout``): a communication step of a stiff third-party model can take long,
#: a hang is detected after this.
DEFAULT_STEP_TIMEOUT_S = 10.0
#: Longest wall time for the child to start, load the FMU and instantiate it [s].
DEFAULT_START_TIMEOUT_S = 60.0
#: The longest timeout a call can have [s]: ``poll`` waits a C int of milliseconds (24.8 days).
MAX_TIMEOUT_S = (2**31 - 1) / 1000.0

_HEADER = struct.Struct("<cqI")   # command, int64 argument, payload length
_REPLY = struct.Struct("<cI")     # status, payload length
_OK, _ERROR, _DEFERRED = b"K", b"E", b"D"


def make_fmu_slave(name, path, parameters=None):
    """The in-process FMU slave for an FMU file: the one construction the runner, the
    isolated child and the validator share.

    Parameters
    ----------
    name : str
        Instance name.
    path : str or pathlib.Path
        The ``.fmu`` file (FMI 2.0 or 3.0, co-simulation or model exchange).
    parameters : mapping of str to float, optional
        Parameters by name.

    Returns
    -------
    FmuSlave
        The subclass that fits the FMU.

    Raises
    ------
    FmuError
        The FMU cannot be used (see :class:`~cmmvib.cosim.fmu_slave.FmuSlave`).
    """
    from cmmvib.cosim.fmu_slave import FmuSlave

    return FmuSlave(name, path, parameters)


def _read_exact(fd, count):
    data = b""
    while len(data) < count:
        chunk = os.read(fd, count - len(data))
        if not chunk:
            raise EOFError
        data += chunk
    return data


def _error_payload(exc):
    fields = {k: getattr(exc, k, None) for k in ("fmu", "function", "status", "time")}
    return pickle.dumps({"type": type(exc).__name__, "message": str(exc), "fields": fields})


class _InputPort(RealPort):
    """Parent side: inputs into shared memory; marks outputs stale if a feedthrough input changed."""

    def __init__(self, slave, indices, values=None):
        super().__init__(slave, indices, values)
        self._slots = slave._slots_of(self.indices)
        self._view = slave._view_of(self._slots)
        self._feed = any(i in slave._feedthrough for i in self.indices)
        self._mine = memoryview(self.values).cast("B")
        self._theirs = None if self._view is None else memoryview(self._view).cast("B")

    def write(self):
        slave = self.slave
        if self._view is None:
            if self._feed and not np.array_equal(slave._shared[self._slots], self.values):
                slave._stale = True
            slave._shared[self._slots] = self.values
        elif self._feed:
            if self._theirs != self._mine:
                self._view[:] = self.values
                slave._stale = True
        else:
            self._view[:] = self.values


class _OutputPort(RealPort):
    """Parent side: outputs and locals from shared memory, exchanged once per step."""

    def __init__(self, slave, indices, values=None):
        super().__init__(slave, indices, values)
        self._slots = slave._slots_of(self.indices)
        self._view = slave._view_of(self._slots)

    def read(self, time_ns=None):
        slave = self.slave
        if slave._pending is not None or slave._stale:
            slave._refresh()
        if self._view is None:
            self.values[:] = slave._shared[self._slots]
        else:
            self.values[:] = self._view
        return self.values


class IsolatedSlave(Slave):
    """An FMU slave running in a child process.

    Parameters
    ----------
    name : str
        Instance name.
    path : str or pathlib.Path
        The ``.fmu`` file.
    parameters : mapping of str to float, optional
        As for :class:`~cmmvib.cosim.fmu_slave.FmuSlave`.
    step_timeout_s : float, optional
        Longest wall time of one call (a step, a read, initialisation) [s].
    start_timeout_s : float, optional
        Longest wall time to start the child and instantiate the FMU [s].

    Raises
    ------
    FmuError
        As :class:`FmuSlave` (missing file, unsupported FMU, unknown parameter), read in
        the parent before any process is started; and at run time when the child
        reports an FMU error, crashes or exceeds the timeout.
    """

    def __init__(self, name, path, parameters=None, step_timeout_s=DEFAULT_STEP_TIMEOUT_S,
                 start_timeout_s=DEFAULT_START_TIMEOUT_S):
        # Parent-side description: reads the model description only, loads no binary.
        self.description = make_fmu_slave(name, path, parameters)
        super().__init__(name, self.description.variables)
        self.path = self.description.path
        self.parameters = dict(parameters or {})
        self.step_timeout_s = float(step_timeout_s)
        self.start_timeout_s = float(start_timeout_s)
        feed = set(self.feedthrough_inputs())
        inputs = self.names_with("input")
        self._input_order = [self.index(n) for n in inputs if n in feed] + \
                            [self.index(n) for n in inputs if n not in feed]
        self._output_order = [self.index(n) for n in self.names_with("output") + self.names_with("local")]
        self._feedthrough = {self.index(n) for n in feed}
        self._slot = {index: k for k, index in enumerate(self._input_order + self._output_order)}
        self._process = None
        self._mmap = None
        self._shared = None
        self._stale = True
        self._pending = None
        self._steps = 0
        self._time_ns = 0
        self._step_ns = None
        self._prefix = getattr(self.description, "function_prefix", "fmi2")

    # -- helpers -------------------------------------------------------------------------
    def parameter_names(self):
        """Names of every parameter that can be set by name (see FmuSlave)."""
        return self.description.parameter_names()

    def assumed_dependencies(self):
        """Outputs whose direct dependencies the FMU does not declare (see FmuSlave)."""
        return self.description.assumed_dependencies()

    def time_s(self):
        """The slave's current time in seconds (for messages)."""
        return self._time_ns * 1e-9

    def _slots_of(self, indices):
        try:
            return np.array([self._slot[int(i)] for i in indices], dtype=np.intp)
        except KeyError as exc:
            raise ValueError(f"slave '{self.name}': variable '{self.variables[exc.args[0]].name}' is not "
                             "an input, output or local: a port cannot carry it") from None

    def _view_of(self, slots):
        if self._shared is None:
            raise RuntimeError(f"slave '{self.name}': ports exist only after setup()")
        if len(slots) and (np.diff(slots) == 1).all():
            return self._shared[slots[0]: slots[-1] + 1]
        return None if len(slots) else self._shared[0:0]

    def real_port(self, indices, values=None):
        indices = np.asarray(indices, dtype=np.intp)
        if self._shared is None:
            self._allocate()
        if all(int(i) in self._slot and int(i) not in set(self._output_order) for i in indices):
            return _InputPort(self, indices, values)
        return _OutputPort(self, indices, values)

    def _allocate(self):
        size = 8 * max(1, len(self._slot))
        directory = "/dev/shm" if os.path.isdir("/dev/shm") else None
        self._shm_file = tempfile.TemporaryFile(prefix=f"cmmvib-{self.name}-", dir=directory)
        self._shm_file.truncate(size)
        self._mmap = mmap.mmap(self._shm_file.fileno(), size)
        self._shared = np.frombuffer(self._mmap, dtype=np.float64, count=len(self._slot))
        for index, slot in self._slot.items():
            self._shared[slot] = self.variables[index].start

    def _what(self, function):
        return (f"FMU '{self.name}' ({self.path.name}, isolated process"
                + (f" {self._process.pid}" if self._process is not None else "") + f") in {function}")

    def _where(self):
        return f"at step {self._steps} (t = {self.time_s():.6f} s)"

    def _call(self, command, argument=0, payload=b"", function="", timeout_s=None):
        """Send one command and wait for its reply; returns the reply payload."""
        if self._process is None:
            raise FmuError(f"{self._what(function)}: the isolated process is not running "
                           "(it ended after an earlier failure)", fmu=self.name, function=function,
                           status="not running", time=self.time_s())
        timeout_s = self.step_timeout_s if timeout_s is None else timeout_s
        try:
            os.write(self._command_fd, _HEADER.pack(command, argument, len(payload)) + payload)
            if not self._poll.poll(timeout_s * 1000.0):
                error = FmuError(
                    f"{self._what(function)} {self._where()}: no answer within {timeout_s:g} s (the "
                    "FMU hangs or is far too slow); the process was killed. Raise the slave's "
                    "'step_timeout' if the model is just slow", fmu=self.name, function=function,
                    status="timeout", time=self.time_s())
                self._kill()
                raise error
            status, length = _REPLY.unpack(_read_exact(self._reply_fd, _REPLY.size))
            data = _read_exact(self._reply_fd, length) if length else b""
        except (EOFError, OSError):  # the child is gone (EOF, broken pipe)
            raise self._crashed(function) from None
        if status == _OK:
            return data
        error = self._rebuild(data)
        if status == _DEFERRED:
            self._pending = error
            return b""
        raise error

    def _rebuild(self, data):
        info = pickle.loads(data)
        if info["type"] == "FmuError":
            return FmuError(info["message"], **info["fields"])
        return FmuError(f"{self._what('the isolated process')}: {info['type']}: {info['message']}",
                        fmu=self.name, function=info["fields"].get("function"), time=self.time_s())

    def _crashed(self, function):
        process = self._process
        try:
            code = process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            process.kill()
            code = process.wait()
        if code < 0:
            try:
                name = signal.Signals(-code).name
            except ValueError:
                name = f"signal {-code}"
            what = f"was killed by signal {-code} ({name})"
            hint = "a crash in the FMU's code"
        else:
            what = f"exited with code {code}"
            hint = "the FMU's code ended the process"
        error = FmuError(f"{self._what(function)} {self._where()}: the process {what}: {hint}; "
                         "the run stops here", fmu=self.name, function=function,
                         status=f"crashed ({name if code < 0 else code})", time=self.time_s())
        self._close()
        return error

    def _kill(self):
        if self._process is not None:
            self._process.kill()
            self._process.wait()
        self._close()

    def _close(self):
        for fd in ("_command_fd", "_reply_fd"):
            if getattr(self, fd, None) is not None:
                try:
                    os.close(getattr(self, fd))
                except OSError:
                    pass
                setattr(self, fd, None)
        self._process = None

    def _refresh(self):
        if self._pending is not None:
            error, self._pending = self._pending, None
            raise error
        self._call(b"F", function=f"{self._prefix}GetReal")
        self._stale = False
        if self._pending is not None:
            error, self._pending = self._pending, None
            raise error

    # -- lifecycle -----------------------------------------------------------------------
    def setup(self, start_time_ns, stop_time_ns):
        super().setup(start_time_ns, stop_time_ns)
        self._time_ns = int(start_time_ns)
        if self._shared is None:
            self._allocate()
        command_r, command_w = os.pipe()
        reply_r, reply_w = os.pipe()
        shm_fd = self._shm_file.fileno()
        try:
            self._process = subprocess.Popen(
                [sys.executable, "-m", "cmmvib.cosim.isolation", str(command_r), str(reply_w), str(shm_fd),
                 str(os.getpid())],
                pass_fds=(command_r, reply_w, shm_fd), stdin=subprocess.DEVNULL, close_fds=True)
        finally:
            os.close(command_r)
            os.close(reply_w)
        self._command_fd, self._reply_fd = command_w, reply_r
        self._poll = select.poll()
        self._poll.register(reply_r, select.POLLIN | select.POLLHUP | select.POLLERR)
        config = {"name": self.name, "path": str(self.path), "parameters": self.parameters,
                  "inputs": self._input_order, "outputs": self._output_order,
                  "start_time_ns": int(start_time_ns), "stop_time_ns": int(stop_time_ns)}
        self._call(b"I", payload=pickle.dumps(config), function=f"{self._prefix}Instantiate",
                   timeout_s=max(self.start_timeout_s, self.step_timeout_s))
        self._stale = True

    def start(self):
        self._call(b"T", function=f"{self._prefix}ExitInitializationMode")
        self._stale = False  # the child fetched the outputs after initialisation

    def set_real(self, indices, values):
        indices = [int(i) for i in np.atleast_1d(indices)]
        values = [float(v) for v in np.atleast_1d(values)]
        for index, value in zip(indices, values):
            if index in self._slot and index not in set(self._output_order):
                self._shared[self._slot[index]] = value
        self._call(b"P", payload=pickle.dumps((indices, values)), function=f"{self._prefix}SetReal")
        self._stale = True

    def get_real(self, indices):
        indices = [int(i) for i in np.atleast_1d(indices)]
        data = self._call(b"G", payload=pickle.dumps(indices), function=f"{self._prefix}GetReal")
        if self._pending is not None:
            error, self._pending = self._pending, None
            raise error
        return np.array(pickle.loads(data), dtype=float)

    def do_step(self, current_time_ns, step_ns):
        self.stepper(step_ns)(current_time_ns)

    def stepper(self, step_ns):
        step_ns = int(step_ns)
        if step_ns != self._step_ns:
            self._call(b"Z", step_ns, function=f"{self._prefix}DoStep")
            self._step_ns = step_ns
        call, function = self._call, f"{self._prefix}DoStep"

        def step(current_time_ns):
            self._time_ns = current_time_ns
            self._steps += 1
            call(b"S", current_time_ns, function=function)
            self._time_ns = current_time_ns + step_ns
            self._stale = False

        return step

    def end(self):
        process = self._process
        if process is not None:
            try:
                try:
                    self._call(b"X", function=f"{self._prefix}Terminate", timeout_s=min(5.0, self.step_timeout_s))
                except Exception:  # noqa: BLE001 - end() must not raise
                    pass
                process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pass
            finally:  # also on a second Ctrl-C while it ends: a hung child is never left behind
                if process.poll() is None:
                    process.kill()
                    process.wait()
                self._close()
        self._shared = None
        if self._mmap is not None:
            try:
                self._mmap.close()
            except BufferError:  # ports still hold views; the mapping goes with them
                pass
            self._mmap = None
        if getattr(self, "_shm_file", None) is not None:
            self._shm_file.close()
            self._shm_file = None

    def metadata(self):
        data = dict(self.description.metadata())
        data["kind"] = "IsolatedSlave"
        data["isolated"] = {"inner": type(self.description).__name__, "step_timeout_s": self.step_timeout_s}
        return data


# -- the child -------------------------------------------------------------------------------
def _die_with_parent(parent_pid):
    """Linux: the kernel kills this child when its parent dies, even by SIGKILL (a child hung in
    an FMU's call never reads the closed pipe that otherwise tells it; review: a parent killed
    while the child hung left it running for good). ``PR_SET_PDEATHSIG`` acts when the thread
    that started the child ends: the runner starts and ends its children in one thread."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent_pid:  # the parent died before the call: nobody to serve
        os._exit(0)


def _child(command_fd, reply_fd, shm_fd, parent_pid=None):
    """Serve one FMU: read commands, answer each (runs in the child process)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_pid is not None:
        _die_with_parent(parent_pid)
    try:
        import resource

        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    except (ImportError, ValueError, OSError):
        pass
    shared_map = None
    slave = in_port = out_port = stepper = None

    def reply(status, payload=b""):
        os.write(reply_fd, _REPLY.pack(status, len(payload)) + payload)

    while True:
        try:
            command, argument, length = _HEADER.unpack(_read_exact(command_fd, _HEADER.size))
            payload = _read_exact(command_fd, length) if length else b""
        except EOFError:  # the parent is gone
            break
        try:
            if command == b"S":
                if in_port is not None:
                    in_port.write()
                stepper(argument)
                try:
                    if out_port is not None:
                        out_port.read()
                except (CmmvibError, Exception) as exc:  # noqa: BLE001 - reported at the next read
                    reply(_DEFERRED, _error_payload(exc))
                    continue
                reply(_OK)
            elif command == b"F":
                if in_port is not None:
                    in_port.write()
                if out_port is not None:
                    out_port.read()
                reply(_OK)
            elif command == b"I":
                config = pickle.loads(payload)
                count = len(config["inputs"]) + len(config["outputs"])
                shared_map = mmap.mmap(shm_fd, 8 * max(1, count))
                shared = np.frombuffer(shared_map, dtype=np.float64, count=count)
                slave = make_fmu_slave(config["name"], config["path"], config["parameters"])
                slave.setup(config["start_time_ns"], config["stop_time_ns"])
                n_in = len(config["inputs"])
                if n_in:
                    in_port = slave.real_port(config["inputs"], shared[:n_in])
                if config["outputs"]:
                    out_port = slave.real_port(config["outputs"], shared[n_in:])
                reply(_OK)
            elif command == b"T":
                slave.start()
                try:
                    if in_port is not None:
                        in_port.write()
                    if out_port is not None:
                        out_port.read()
                except (CmmvibError, Exception) as exc:  # noqa: BLE001 - reported at the first read
                    reply(_DEFERRED, _error_payload(exc))
                    continue
                reply(_OK)
            elif command == b"Z":
                stepper = slave.stepper(argument)
                reply(_OK)
            elif command == b"P":
                indices, values = pickle.loads(payload)
                slave.set_real(indices, values)
                reply(_OK)
            elif command == b"G":
                if in_port is not None:
                    in_port.write()
                reply(_OK, pickle.dumps([float(v) for v in slave.get_real(pickle.loads(payload))]))
            elif command == b"X":
                if slave is not None:
                    slave.end()
                    slave = None
                reply(_OK)
                break
            else:
                reply(_ERROR, _error_payload(RuntimeError(f"unknown command {command!r}")))
        except Exception as exc:  # noqa: BLE001 - every failure goes back to the parent
            reply(_ERROR, _error_payload(exc))
    if slave is not None:
        slave.end()
    del in_port, out_port
    if shared_map is not None:
        try:
            shared_map.close()
        except BufferError:
            pass


if __name__ == "__main__":
    _child(int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]) if len(sys.argv) > 4 else None)
