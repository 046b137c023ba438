"""The controller's per-sample arithmetic in C (``controller_kernel.c``).

:class:`LawKernel` builds the same :class:`~cmmvib.controller.predictive.PredictiveLaw` as
:func:`~cmmvib.controller.predictive.predictive_law` (either law, with a state weight or
without), and with it the checks of
:meth:`~cmmvib.controller.adaptive.PredictiveCore._stability` (the model's poles by the
Schur-Cohn recursion, the spectral radius of the predicted closed loop by a QR iteration),
in one ctypes call instead of some 60 small numpy calls. The library is built on first use
like the identifier's kernel (:func:`cmmvib.ident.kernel.load_library`). The numpy
functions stay the reference, the path where the kernel does not apply (washout off, a
model not in canonical form) and the one without a compiler:
``tests/test_controller_kernel.py`` checks the kernel against them and the closed-loop
radius against LAPACK.

:func:`kalman_functions` gives the Kalman filter's measurement and time updates for a
model in observer canonical form (:class:`~cmmvib.controller.kalman.KalmanFilter` uses
them when the library builds), :func:`bounded_qp_function` the bounded QP's iteration
(:mod:`cmmvib.controller.bounded_qp`).
"""

import ctypes
from functools import lru_cache
from pathlib import Path

import numpy as np

from cmmvib.controller.predictive import PredictionMatrices, PredictiveLaw
from cmmvib.ident.kernel import load_library

__all__ = ["SOURCE", "LawKernel", "address", "bounded_qp_function", "kalman_functions", "new_array",
           "spectral_radius"]

#: The C source of the kernel.
SOURCE = Path(__file__).with_name("controller_kernel.c")


def address(array):
    """The address of a C-contiguous array's data (for a ctypes pointer argument)."""
    return array.__array_interface__["data"][0]


@lru_cache(maxsize=None)
def _buffer_type(count):
    return ctypes.c_double * count


def new_array(count):
    """``(array, address)``: a fresh zeroed float array of `count` entries and the address
    of its data, a quarter of the cost of numpy's array interface for the address."""
    buffer = _buffer_type(count)()
    return np.frombuffer(buffer), ctypes.addressof(buffer)


def spectral_radius(matrix):
    """The kernel's spectral radius of a square matrix (balancing, Hessenberg form and
    Francis double-shift QR steps, as the law's closed-loop check uses it).

    Parameters
    ----------
    matrix : array_like, shape (n, n)

    Returns
    -------
    float
        inf when an entry is not finite or the iteration does not converge.

    Raises
    ------
    cmmvib.cosim.errors.BuildError
        No C compiler, or the kernel does not compile.
    """
    matrix = np.ascontiguousarray(matrix, dtype=float)
    n = matrix.shape[0]
    if matrix.shape != (n, n):
        raise ValueError(f"spectral_radius needs a square matrix, got shape {matrix.shape}")
    function = load_library(SOURCE).cmmvib_spectral_radius
    function.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    function.restype = None
    work = np.empty(n * n + n)
    radius = np.empty(1)
    function(n, address(matrix), address(work), address(radius))
    return float(radius[0])


def bounded_qp_function():
    """The C function ``cmmvib_bounded_qp`` (the primal-dual active-set iteration of
    :mod:`cmmvib.controller.bounded_qp`; arguments: see ``controller_kernel.c``).

    Raises
    ------
    cmmvib.cosim.errors.BuildError
        No C compiler, or the kernel does not compile.
    """
    function = load_library(SOURCE).cmmvib_bounded_qp
    pointer = ctypes.c_void_p
    function.argtypes = [ctypes.c_int, pointer, pointer, pointer, pointer, pointer, pointer,
                         ctypes.c_int, pointer]
    function.restype = ctypes.c_int
    return function


def kalman_functions():
    """``(measurement, time)``: the C functions ``cmmvib_kalman_measurement`` and
    ``cmmvib_kalman_time`` (arguments: see ``controller_kernel.c``).

    Raises
    ------
    cmmvib.cosim.errors.BuildError
        No C compiler, or the kernel does not compile.
    """
    library = load_library(SOURCE)
    pointer, integer, double = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
    measurement = library.cmmvib_kalman_measurement
    measurement.argtypes = [integer, pointer, pointer, double, double, pointer, pointer, pointer]
    measurement.restype = double
    time = library.cmmvib_kalman_time
    time.argtypes = [integer, pointer, pointer, double, double, pointer, pointer, pointer, pointer]
    time.restype = None
    return measurement, time


def _system_views(buffer, n):
    """Views (A, B, E, C, w) of the law's system at the start of `buffer`, the layout
    ``cmmvib_law_build_arx`` writes and :meth:`LawKernel.build` fills (n * n + 4 n doubles)."""
    A = buffer[:n * n].reshape(n, n)
    return (A, *(buffer[n * n + i * n:n * n + (i + 1) * n] for i in range(4)))


class LawKernel:
    """The C law rebuild for one prediction horizon N_p and control horizon N_u.

    Parameters
    ----------
    horizon, control_horizon : int
        N_p and N_u, 1 <= N_u <= N_p (1: the one-move law of equation 10).
    reuse : bool, optional
        :meth:`build_arx` writes into one of two buffers per model order and law kind
        (with the travel weight or without), in turn, and returns the same law and system
        objects for a buffer each time: a result is valid until the second call after it
        (:class:`~cmmvib.controller.adaptive.PredictiveCore` keeps only its latest law).
        It saves the arrays' and the law's construction, a third of a build. Default
        False: every result is new.

    Raises
    ------
    cmmvib.cosim.errors.BuildError
        No C compiler, or the kernel does not compile.
    ValueError
        If the horizons are not 1 <= N_u <= N_p.
    """

    def __init__(self, horizon, control_horizon, reuse=False):
        self.horizon, self.control_horizon = int(horizon), int(control_horizon)
        if not 1 <= self.control_horizon <= self.horizon:
            raise ValueError(f"the kernel needs 1 <= N_u <= N_p, got N_u = {control_horizon}, "
                             f"N_p = {horizon}")
        library = load_library(SOURCE)
        pointer, integer, double = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
        self._size = library.cmmvib_law_size
        self._size.argtypes = [integer] * 4
        self._size.restype = integer
        self._work_size = library.cmmvib_law_work_size
        self._work_size.argtypes = [integer] * 3
        self._work_size.restype = integer
        self._build = library.cmmvib_law_build
        self._build.argtypes = [integer, pointer, pointer, pointer, pointer, pointer, integer,
                                integer, double, integer, integer, double, pointer, pointer,
                                pointer, pointer]
        self._build.restype = integer
        self._build_arx = library.cmmvib_law_build_arx
        self._build_arx.argtypes = [integer, pointer, pointer, double, double, integer, integer,
                                    double, integer, double, pointer, pointer, pointer, pointer]
        self._build_arx.restype = integer
        self._layouts = {}  # (n, weighted) -> (sizes, work buffer and its address)
        self.reuse = bool(reuse)
        self._slots = {}  # (m, weighted) -> [next slot, two (buffer, base, law, system)]
        self._stable = ctypes.c_int()
        self._radius = ctypes.c_double()
        self._stable_ref = ctypes.byref(self._stable)
        self._radius_ref = ctypes.byref(self._radius)

    def _layout(self, n, weighted):
        """(doubles of the system A, B, E, C, w; of the law; the work buffer, its address)."""
        layout = self._layouts.get((n, weighted))
        if layout is None:
            P, U = self.horizon, self.control_horizon
            work = np.zeros(self._work_size(n, P, U))
            layout = (n * n + 4 * n, self._size(n, P, U, int(weighted)), work, address(work))
            self._layouts[(n, weighted)] = layout
        return layout

    def build(self, A, B, E, C, weight, plant_order=None, max_radius=1.0, check=False,
              state_weight=None):
        """The law of (A, B, E, C) with weight R, and the fallback checks.

        Parameters
        ----------
        A : ndarray, shape (n, n)
        B, E, C : ndarray, shape (n,)
            Input, known-input and output vectors of the law's system.
        weight : float
            R > 0.
        plant_order : int, optional
            m: the plant model whose poles are checked is the first column of A's leading
            m x m block (the ARX coefficients of :func:`arx_to_state_space`); default n.
        max_radius : float, optional
            The radius the model's poles and the closed loop must stay inside.
        check : bool, optional
            Run the checks.
        state_weight : ndarray, shape (n,), optional
            w of :func:`~cmmvib.controller.predictive.predictive_law`.

        Returns
        -------
        tuple or None
            ``(law, model_stable, radius)``: ``model_stable`` None and ``radius`` NaN when
            not checked, radius NaN too when the model is unstable and inf when the closed
            loop is not finite or its eigenvalues did not converge. None when an input is
            not finite, the weighted output responds to the known input or the Hessian is
            not positive definite in floating point: then :func:`predictive_law` decides.
        """
        n = A.shape[0]
        weighted = state_weight is not None
        inputs, size, work, work_address = self._layout(n, weighted)
        buffer, base = new_array(inputs + size)
        views = _system_views(buffer, n)
        for view, value in zip(views, (A, B, E, C) + ((state_weight,) if weighted else ())):
            view[...] = value
        step = buffer.itemsize
        status = self._build(n, base, *(base + (n * n + i * n) * step for i in range(3)),
                             base + (n * n + 3 * n) * step if weighted else None,
                             self.horizon, self.control_horizon, float(weight),
                             1 if check else 0, n if plant_order is None else int(plant_order),
                             float(max_radius), base + inputs * step, work_address,
                             self._stable_ref, self._radius_ref)
        if status != 0:
            return None
        return self._law(buffer[inputs:], n, weight, weighted)

    def build_arx(self, model, pole, weight, max_radius=1.0, check=False, travel_weight=0.0):
        """:meth:`build` for the plant `model` (in observer canonical form) with the washout
        of pole `pole` appended, the system of
        :meth:`~cmmvib.controller.adaptive.PredictiveCore.augmented`, which the kernel
        forms itself; with `travel_weight` q > 0 the state weight ``sqrt(q)`` on the
        washout's state (the controller's ``travel_weight``).

        Returns
        -------
        tuple or None
            As :meth:`build`, with the law's system ``(A, B, E, C)`` appended.
        """
        m = model.order
        n = m + 1
        weighted = travel_weight > 0.0
        inputs, size, work, work_address = self._layout(n, weighted)
        if self.reuse:
            slots = self._slots.get((m, weighted))
            if slots is None:  # two buffers, each with its law and system views made once
                slots = [0]
                for _ in range(2):
                    buffer, base = new_array(2 * m + inputs + size)
                    law = self._law(buffer[2 * m + inputs:], n, weight, weighted)[0]
                    slots.append((buffer, base, law, _system_views(buffer[2 * m:], n)[:4]))
                self._slots[(m, weighted)] = slots
            index = slots[0]
            slots[0] = 1 - index
            buffer, base, law, system = slots[1 + index]
        else:
            buffer, base = new_array(2 * m + inputs + size)  # a, b; A, B, E, C, w; the law
        buffer[:m] = model.A[:, 0]
        buffer[m:2 * m] = model.B
        step = buffer.itemsize
        status = self._build_arx(m, base, base + m * step, float(pole), float(travel_weight),
                                 self.horizon, self.control_horizon, float(weight),
                                 1 if check else 0, float(max_radius), base + 2 * m * step,
                                 work_address, self._stable_ref, self._radius_ref)
        if status != 0:
            return None
        if not self.reuse:
            system = _system_views(buffer[2 * m:], n)[:4]
            return (*self._law(buffer[2 * m + inputs:], n, weight, weighted), system)
        law.weight = float(weight)
        stable = self._stable.value
        return law, None if stable < 0 else bool(stable), self._radius.value, system

    def _law(self, out, n, weight, weighted):
        """(law, model_stable, radius) from the kernel's output `out`."""
        P, U = self.horizon, self.control_horizon
        Q = 2 * P if weighted else P
        offset = 0

        def take(count, shape=None):
            nonlocal offset
            part = out[offset:offset + count]
            offset += count
            return part if shape is None else part.reshape(shape)

        rows = take((P + 1) * n, (P + 1, n))
        forced = take(P)
        markov = take(P)
        known = take(P)
        response = take(P * U, (P, U))
        hessian = take(U * U, (U, U))
        plan = take(U * Q, (U, Q))
        gain = take(n)
        matrices = PredictionMatrices(rows[1:], forced)
        weighted_matrices = weighted_response = None
        if weighted:
            rows_w = take((P + 1) * n, (P + 1, n))
            weighted_matrices = PredictionMatrices(rows_w[1:], take(P))
            weighted_response = take(P * U, (P, U))
        if U == 1:  # equation 10: no plan
            law = PredictiveLaw(matrices, float(weight), gain, plan[0, :P], known,
                                known_markov=markov, weighted=weighted_matrices)
        else:
            law = PredictiveLaw(matrices, float(weight), gain, plan[0, :P], known, plan,
                                response, markov, weighted_matrices, weighted_response, hessian)
        stable = self._stable.value
        model_stable = None if stable < 0 else bool(stable)
        return law, model_stable, self._radius.value
