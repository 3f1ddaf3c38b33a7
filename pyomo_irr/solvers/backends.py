"""The two IPOPT builds that solve a compiled NLP: cyipopt-wheels' and CasADi's bundled one.

Both evaluate the same CasADi functions (:mod:`pyomo_irr.solvers.compiled`) and speak IPOPT's
own multiplier convention (:math:`\\lambda`, :math:`z_L \\ge 0`, :math:`z_U \\ge 0` of
``min f``, scaled space); :mod:`pyomo_irr.solvers.solution` converts to Pyomo's.

* ``casadi``: :func:`casadi.nlpsol` with the derivative functions as its ``grad_f``/``jac_g``/
  ``hess_lag`` options, the compiled ``f`` and ``g`` as its problem
  (:func:`~pyomo_irr.solvers.compiled.nlpsol_problem`) and ``no_nlp_grad`` (no gradient of
  the Lagrangian in ``x`` and ``p``, which it would build for multipliers this bridge does
  not read), so a new ``nlpsol`` for new IPOPT options builds nothing (CasADi 3.8.2's
  IPOPT 3.14.19 + MUMPS). MUMPS' dense kernels call the OpenBLAS the wheel bundles
  (``libcasadi-tp-openblas``), which starts a thread per core; each run holds it to
  :attr:`IpoptRun.blas_threads` (:func:`casadi_blas_threads`).
* ``cyipopt``: :class:`cyipopt.Problem` (cyipopt-wheels' IPOPT 3.14.11) with the same
  functions as callbacks, evaluated through CasADi's zero-copy buffer interface.

*Ctrl-C.* CasADi turns a ``KeyboardInterrupt`` raised during its solve into IPOPT's
``NonIpopt_Exception_Thrown`` and returns; cyipopt stores an exception raised in a callback,
stops IPOPT and raises it after the solve. Both runs therefore go through
:func:`_interrupts_recorded`, which notes a SIGINT turned into ``KeyboardInterrupt`` during
the run; :func:`run_backend` raises ``KeyboardInterrupt`` again when one arrived, so that a
caller never mistakes an interrupted solve for a failed one.
"""

from __future__ import annotations

import functools
import importlib
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from types import FrameType
from typing import Any, cast

import casadi
import numpy as np
import threadpoolctl

from pyomo_irr.errors import InputError
from pyomo_irr.solvers.compiled import CompiledNLP, CompiledNLPCache, CyipoptFunctions
from pyomo_irr.solvers.nl import FloatArray, IntArray, LiftedNL
from pyomo_irr.solvers.statuses import IPOPT_RETURN_STATUS


@dataclass
class IpoptStart:
    """Starting point of one IPOPT run in IPOPT's convention (scaled space)."""

    x: FloatArray
    lam_g: FloatArray
    z_lower: FloatArray
    z_upper: FloatArray


@dataclass
class IpoptRun:
    """Everything one IPOPT run needs: the compiled NLP, its data, start, options and cache,
    and the threads of the IPOPT build's BLAS during the run (the plugins' ``blas_threads``;
    ``None``: as the library has them)."""

    nlp: CompiledNLP
    data: LiftedNL
    start: IpoptStart
    ipopt_options: dict[str, Any]
    cache: CompiledNLPCache
    blas_threads: int | None


@dataclass
class IpoptOutcome:
    """What one IPOPT run returned, in IPOPT's convention for ``min f`` (scaled space)."""

    x: FloatArray
    lam_g: FloatArray
    z_lower: FloatArray
    z_upper: FloatArray
    objective: float
    status_name: str
    iterations: int
    build_s: float
    ipopt_s: float


@dataclass
class _InterruptRecord:
    """Whether a SIGINT became a ``KeyboardInterrupt`` during a run."""

    interrupted: bool = False


@contextmanager
def _interrupts_recorded() -> Iterator[_InterruptRecord]:
    """Record SIGINTs whose handler raises ``KeyboardInterrupt`` while the block runs.

    The current handler stays in charge (it is called and may raise); only its
    ``KeyboardInterrupt`` is noted. Signal handlers can only be set from the main thread:
    elsewhere (and with SIGINT ignored or at its OS default) nothing is recorded.
    """
    record = _InterruptRecord()
    previous = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or not callable(previous):
        yield record
        return
    chained: Callable[[int, FrameType | None], Any] = previous

    def recording_handler(signum: int, frame: FrameType | None) -> None:
        try:
            chained(signum, frame)
        except KeyboardInterrupt:
            record.interrupted = True
            raise

    signal.signal(signal.SIGINT, recording_handler)
    try:
        yield record
    finally:
        signal.signal(signal.SIGINT, previous)


class _BufferedFunction:
    """Evaluate a one-output CasADi function into a preallocated NumPy array, without copies.

    Calling a :class:`casadi.Function` with NumPy arguments converts every argument to a
    ``DM`` (tens of ms for a long parameter vector); the buffer interface reads the arrays in
    place, which is what keeps the cyipopt callbacks cheap.
    """

    def __init__(self, function: casadi.Function,
                 constant_arguments: dict[int, FloatArray]) -> None:
        buffer, self._evaluate = function.buffer()
        # CasADi's stubs know only set_arg(index, pointer, size), not the buffer overload.
        self._buffer = cast(Any, buffer)
        self._arguments = dict(constant_arguments)  # keeps the arrays alive
        for index, array in self._arguments.items():
            self._buffer.set_arg(index, array.data)
        self.output = np.zeros(function.nnz_out(0))
        self._buffer.set_res(0, self.output.data)

    def __call__(self, *varying_arguments: tuple[int, Any]) -> FloatArray:
        for index, array in varying_arguments:
            array = np.ascontiguousarray(array, dtype=float)
            self._arguments[index] = array
            self._buffer.set_arg(index, array.data)
        self._evaluate()
        return self.output


class _CyipoptProblem:
    """cyipopt callback object evaluating compiled CasADi functions at fixed parameters."""

    def __init__(self, callbacks: CyipoptFunctions, parameters: FloatArray) -> None:
        constant = {1: np.ascontiguousarray(parameters, dtype=float)}
        self._f, self._grad_f, self._g, self._jac_g, self._hess = (
            _BufferedFunction(function, constant) for function in
            (callbacks.f, callbacks.grad_f, callbacks.g, callbacks.jac_g, callbacks.hess))
        self._jac_structure = callbacks.jac_structure
        self._hess_structure = callbacks.hess_structure
        self.iterations = 0

    def objective(self, x: FloatArray) -> float:
        return float(self._f((0, x))[0])

    def gradient(self, x: FloatArray) -> FloatArray:
        return self._grad_f((0, x))

    def constraints(self, x: FloatArray) -> FloatArray:
        return self._g((0, x))

    def jacobian(self, x: FloatArray) -> FloatArray:
        return self._jac_g((0, x))

    def jacobianstructure(self) -> tuple[IntArray, IntArray]:
        return self._jac_structure

    def hessian(self, x: FloatArray, lagrange: FloatArray, obj_factor: float) -> FloatArray:
        return self._hess((0, x), (2, np.array([obj_factor])), (3, lagrange))

    def hessianstructure(self) -> tuple[IntArray, IntArray]:
        return self._hess_structure

    def intermediate(self, alg_mod: int, iter_count: int, *_progress: float) -> bool:
        self.iterations = int(iter_count)
        return True


def _add_ipopt_option(problem: Any, name: str, value: Any) -> None:
    """Set one IPOPT option on a :class:`cyipopt.Problem`.

    cyipopt picks IPOPT's setter by the Python type, so an ``int`` for a real option
    (``max_cpu_time=20``) or an integral ``float`` for an integer option (``max_iter=100.0``)
    would be refused; each is retried in the other type, as CasADi's interface accepts both.

    Raises
    ------
    InputError
        Naming the option, when IPOPT refuses every form of the value.
    """
    forms = [value]
    if isinstance(value, int) and not isinstance(value, bool):
        forms.append(float(value))
    elif isinstance(value, float) and value.is_integer():
        forms.append(int(value))
    for form in forms:
        try:
            problem.add_option(name, form)
            return
        except TypeError:
            continue
    raise InputError(f"IPOPT rejected option {name}={value!r}", column=name)


def _solve_cyipopt(run: IpoptRun) -> IpoptOutcome:
    """Solve with cyipopt-wheels' IPOPT through :class:`cyipopt.Problem`."""
    import cyipopt

    derivatives, build_s = run.cache.derivatives(run.nlp)
    data, start = run.data, run.start
    callbacks = _CyipoptProblem(derivatives.cyipopt, data.parameters)
    problem = cyipopt.Problem(
        n=run.nlp.n_variables, m=run.nlp.n_constraints, problem_obj=callbacks,
        lb=data.x_lower, ub=data.x_upper, cl=data.g_lower, cu=data.g_upper,
    )
    for name, value in run.ipopt_options.items():
        _add_ipopt_option(problem, name, value)
    tic = time.perf_counter()
    x, info = problem.solve(start.x, lagrange=start.lam_g, zl=start.z_lower, zu=start.z_upper)
    ipopt_s = time.perf_counter() - tic
    return IpoptOutcome(
        x=np.asarray(x), lam_g=np.asarray(info["mult_g"]),
        z_lower=np.asarray(info["mult_x_L"]), z_upper=np.asarray(info["mult_x_U"]),
        objective=float(info["obj_val"]),
        status_name=IPOPT_RETURN_STATUS.get(int(info["status"]), "Internal_Error"),
        iterations=callbacks.iterations, build_s=build_s, ipopt_s=ipopt_s,
    )


def _casadi_solver(run: IpoptRun) -> tuple[casadi.Function, float]:
    """The ``casadi.nlpsol`` object for ``run``'s IPOPT options, built if missing (and the
    build time, s: derivatives plus the ``nlpsol`` construction)."""
    nlp, ipopt_options = run.nlp, run.ipopt_options
    options_key = tuple(sorted((name, str(value)) for name, value in ipopt_options.items()))
    solver = nlp.nlpsol_by_options.get(options_key)
    derivatives, build_s = run.cache.derivatives(nlp)
    if solver is not None:
        return solver, build_s
    tic = time.perf_counter()
    quiet = ipopt_options.get("print_level", 0) == 0
    try:
        solver = casadi.nlpsol(
            "cyipopt_nl", "ipopt", derivatives.problem,
            {"ipopt": dict(ipopt_options), "print_time": not quiet, "error_on_fail": False,
             "calc_lam_p": False, "no_nlp_grad": True, **derivatives.nlpsol},
        )
    except RuntimeError as error:
        reasons = [line for line in str(error).splitlines() if "IPOPT option" in line]
        if not reasons:
            raise
        raise InputError(f"IPOPT rejected an option ({reasons[0].split(': ', 1)[-1]})",
                         column="options") from error
    nlp.nlpsol_by_options[options_key] = solver
    run.cache.builds += 1
    return solver, build_s + time.perf_counter() - tic


class _ParameterVector:
    """The last parameter array given to :func:`casadi.nlpsol` and its ``casadi.DM``.

    The lifted parameter vector is long (scenario 2's horizon: 816 843 numbers, about 0.1 s to
    convert to a ``DM``) and a persistent re-solve passes the same array every time, so the
    conversion is kept with the array it was made from (held, so its identity stays valid;
    lifted arrays are never written in place). The pair is replaced in one assignment, so
    threads sharing it never see one array with another's conversion.
    """

    def __init__(self) -> None:
        self._entry: tuple[FloatArray | None, casadi.DM] = (None, casadi.DM())

    def __call__(self, parameters: FloatArray) -> casadi.DM:
        array, converted = self._entry
        if array is not parameters:
            converted = casadi.DM(parameters)
            self._entry = (parameters, converted)
        return converted


_casadi_parameters = _ParameterVector()


class _CasadiOpenBLASController(threadpoolctl.OpenBLASController):
    """threadpoolctl's OpenBLAS controller for the copy CasADi's wheel bundles, whose file
    name (``libcasadi-tp-openblas.so``) none of threadpoolctl's own prefixes matches."""

    filename_prefixes = ("libcasadi-tp-openblas",)


threadpoolctl.register(_CasadiOpenBLASController)


@contextmanager
def casadi_blas_threads(threads: int | None) -> Iterator[None]:
    """Hold the OpenBLAS of CasADi's IPOPT to ``threads`` threads inside the block (``None``:
    leave it), restoring its count afterwards.

    The wheel's OpenBLAS starts one thread per core, and its idle threads wait by spinning in
    ``sched_yield``. The horizon NLPs gain nothing from a second thread on the 2-core machine:
    on scenario 2's 72-state horizon one thread took 279–286 ms an IPOPT
    iteration against 442–475 ms for two, alternated in one process, and the season's
    system time fell from 105 to 8.5 s (docs/solvers.md).
    """
    if threads is None:
        yield
        return
    with _casadi_blas().limit(limits=threads):
        yield


@functools.cache
def _casadi_blas() -> threadpoolctl.ThreadpoolController:
    """The OpenBLAS of CasADi's IPOPT plugin, found once (a scan of the loaded libraries takes
    about 15 ms): called after an ``nlpsol`` exists, so the plugin and its BLAS are loaded
    (and stay loaded). Empty for a CasADi build without that library."""
    return threadpoolctl.ThreadpoolController().select(
        prefix=_CasadiOpenBLASController.filename_prefixes[0])


def _solve_casadi(run: IpoptRun) -> IpoptOutcome:
    """Solve with CasADi's bundled IPOPT through :func:`casadi.nlpsol`."""
    solver, build_s = _casadi_solver(run)
    data, start = run.data, run.start
    tic = time.perf_counter()
    with casadi_blas_threads(run.blas_threads):
        solution = solver(
            x0=start.x, p=_casadi_parameters(data.parameters), lbx=data.x_lower,
            ubx=data.x_upper, lbg=data.g_lower, ubg=data.g_upper, lam_g0=start.lam_g,
            lam_x0=start.z_upper - start.z_lower,
        )
    ipopt_s = time.perf_counter() - tic
    stats = solver.stats()
    lam_x = solution["lam_x"].full().ravel()
    return IpoptOutcome(
        x=solution["x"].full().ravel(), lam_g=solution["lam_g"].full().ravel(),
        z_lower=np.maximum(-lam_x, 0.0), z_upper=np.maximum(lam_x, 0.0),
        objective=float(solution["f"]), status_name=stats.get("return_status", "Internal_Error"),
        iterations=_casadi_iterations(stats), build_s=build_s, ipopt_s=ipopt_s,
    )


def _casadi_iterations(stats: dict[str, Any]) -> int:
    """Iterations of a ``casadi.nlpsol`` run: 0 when IPOPT never started (an option it
    rejected, a linear solver it could not load), where CasADi's ``iter_count`` is left
    unset (any number) and its ``iterations`` history is missing."""
    return int(stats.get("iter_count", 0)) if "iterations" in stats else 0


def _cyipopt_available() -> bool:
    """True if cyipopt (cyipopt-wheels) imports."""
    try:
        importlib.import_module("cyipopt")
    except ImportError:
        return False
    return True


def _casadi_ipopt_available() -> bool:
    """True if CasADi's IPOPT plugin loads."""
    try:
        return bool(casadi.has_nlpsol("ipopt"))
    except RuntimeError:
        return False


@dataclass(frozen=True)
class IpoptBackend:
    """One IPOPT build: how to run it and how to tell whether it is installed."""

    name: str
    solve: Callable[[IpoptRun], IpoptOutcome]
    available: Callable[[], bool]
    requirement: str


#: ``backend`` option value → the IPOPT build it runs.
BACKENDS: dict[str, IpoptBackend] = {
    "casadi": IpoptBackend("casadi", _solve_casadi, _casadi_ipopt_available,
                           "CasADi's IPOPT plugin (casadi.has_nlpsol('ipopt'))"),
    "cyipopt": IpoptBackend("cyipopt", _solve_cyipopt, _cyipopt_available,
                            "the cyipopt module (pip package cyipopt-wheels)"),
}


def run_backend(backend: IpoptBackend, run: IpoptRun) -> IpoptOutcome:
    """Run IPOPT with ``backend``; raise ``KeyboardInterrupt`` if the user interrupted it.

    Raises
    ------
    KeyboardInterrupt
        A SIGINT (Ctrl-C) arrived during the run, even when the IPOPT build caught it and
        returned a status.
    """
    with _interrupts_recorded() as record:
        outcome = backend.solve(run)
    if record.interrupted:
        raise KeyboardInterrupt(f"IPOPT ({backend.name}) interrupted after "
                                f"{outcome.iterations} iterations")
    return outcome
