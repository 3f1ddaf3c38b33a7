"""The Pyomo solver plugin ``SolverFactory("cyipopt_nl")`` and its options (a ``ConfigDict``).

One solve: Pyomo's NL writer → :func:`~pyomo_irr.solvers.nl.lift_nl` → compiled NLP from
:data:`~pyomo_irr.solvers.compiled.compiled_nlp_cache` → an IPOPT backend
(:mod:`~pyomo_irr.solvers.backends`) → the solution mapped back in Pyomo's convention
(:mod:`~pyomo_irr.solvers.solution`) → a :class:`pyomo.opt.SolverResults`.
"""

from __future__ import annotations

import io
import logging
import time
from dataclasses import dataclass
from typing import Any, Literal

from pyomo.common.config import Bool, ConfigDict, ConfigValue, In, PositiveInt
from pyomo.core.base.block import BlockData
from pyomo.core.base.objective import Objective, maximize, minimize
from pyomo.opt import SolverFactory, SolverResults, SolverStatus, TerminationCondition
from pyomo.repn.plugins.nl_writer import NLWriter

from pyomo_irr.errors import InputError, SolverError
from pyomo_irr.solvers.backends import BACKENDS, IpoptOutcome, IpoptRun, run_backend
from pyomo_irr.solvers.compiled import CompiledNLPCache, choose_graph, compiled_nlp_cache
from pyomo_irr.solvers.nl import LiftedNL, lift_nl
from pyomo_irr.solvers.solution import NLPSolution, Scaling, starting_point, to_pyomo_solution
from pyomo_irr.solvers.statuses import LOADABLE_STATUSES, Statuses, classify

logger = logging.getLogger(__name__)

#: IPOPT's ``print_level`` used with ``tee=True`` when the caller did not set one.
TEE_PRINT_LEVEL = 5


def _threads(value: Any) -> int | None:
    """A thread count (an int ≥ 1) or ``None``."""
    return None if value is None else int(PositiveInt(value))


def _declare_config() -> ConfigDict:
    """The options of ``cyipopt_nl``, each declared once with its domain and default."""
    config = ConfigDict(description="Options of SolverFactory('cyipopt_nl')")
    config.declare("backend", ConfigValue(
        default="casadi", domain=In(sorted(BACKENDS)),
        description="IPOPT build: CasADi's bundled IPOPT via casadi.nlpsol ('casadi') or "
        "cyipopt-wheels' via cyipopt.Problem ('cyipopt'); both evaluate the same CasADi graph."))
    config.declare("ad_graph", ConfigValue(
        default="auto", domain=In(["auto", "SX", "MX"]),
        description="CasADi expression type that is differentiated: SX (scalar graph, fastest "
        "evaluation) up to SX_MAX_EXPRESSION_LINES lines of NL expression, MX above."))
    config.declare("blas_threads", ConfigValue(
        default=1, domain=_threads,
        description="Threads of the OpenBLAS inside CasADi's IPOPT (MUMPS' dense kernels) "
        "during a solve; None leaves the library's own count (one per core)."))
    config.declare("raise_on_failure", ConfigValue(
        default=False, domain=Bool,
        description="Raise pyomo_irr.errors.SolverError (loading nothing) when the "
        "termination condition is not optimal, instead of reporting it in the results."))
    config.declare("tee", ConfigValue(
        default=False, domain=Bool,
        description="Stream IPOPT's log (print_level 5 unless set); otherwise quiet."))
    config.declare("load_solutions", ConfigValue(
        default=True, domain=Bool,
        description="Load the point IPOPT stopped at into the model (statuses ok and "
        "warning; nothing for error statuses)."))
    config.declare("options", ConfigDict(
        implicit=True,
        description="IPOPT options (tol, max_iter, print_level, mu_strategy, linear_solver, "
        "max_cpu_time, warm_start_init_point, ...); backend, ad_graph, blas_threads and "
        "raise_on_failure may also be given here."))
    return config


#: Declaration of the options; each solver object holds a copy as ``config``.
CONFIG = _declare_config()

#: Options of this bridge that may also appear among the IPOPT options.
_BRIDGE_OPTIONS = ("backend", "ad_graph", "blas_threads", "raise_on_failure")


def _configured(base: ConfigDict, values: dict[str, Any], where: str) -> ConfigDict:
    """A copy of ``base`` with ``values`` set, bad names or values raising ``InputError``."""
    unknown = sorted(set(values) - set(CONFIG))
    if unknown:
        raise InputError(f"unknown keyword(s) {unknown} for {where}", column=unknown[0])
    config = base()
    for name, value in values.items():
        try:
            config[name] = value
        except ValueError as error:
            allowed = CONFIG.get(name).domain_name()
            raise InputError(f"{name}={value!r} is not valid ({allowed})",
                             column=name) from error
    return config


@dataclass
class _SolveRecord:
    """What one solve produced, for the results: sizes, outcome, solution, timings."""

    model: BlockData
    config: ConfigDict
    lifted: LiftedNL
    outcome: IpoptOutcome
    solution: NLPSolution
    statuses: Statuses
    objective: float
    timing: dict[str, Any]


@SolverFactory.register(
    "cyipopt_nl",
    doc="IPOPT (cyipopt-wheels or CasADi's build) on Pyomo's NL file with CasADi derivatives, "
    "compiled once per model structure (pyomo_irr)",
)
class CyIpoptNLSolver:
    """Pyomo solver ``cyipopt_nl``: NL writer → CasADi derivatives → IPOPT.

    Use it as Pyomo's ``ipopt``::

        opt = SolverFactory("cyipopt_nl", backend="casadi")
        opt.options["tol"] = 1e-8
        results = opt.solve(model, tee=False)
        model.dual[model.some_constraint]

    Parameters
    ----------
    backend : {"casadi", "cyipopt"}, default="casadi"
        IPOPT build: CasADi's bundled IPOPT via ``casadi.nlpsol`` or cyipopt-wheels' via
        ``cyipopt.Problem``. Both evaluate the same CasADi graph.
    ad_graph : {"auto", "SX", "MX"}, default="auto"
        CasADi expression type that is differentiated: SX (scalar graph, fastest evaluation)
        up to :data:`~pyomo_irr.solvers.compiled.SX_MAX_EXPRESSION_LINES` lines of NL
        expression, MX above.
    blas_threads : int or None, default=1
        Threads of the OpenBLAS inside CasADi's IPOPT (MUMPS' dense kernels) during a solve,
        restored afterwards; ``None`` leaves the library's own count (one per core). One was
        the faster on the scenarios' horizons (30 and 72 states; :func:`~pyomo_irr.solvers.
        backends.casadi_blas_threads`); cyipopt-wheels' OpenBLAS has one thread.
    raise_on_failure : bool, default=False
        Raise :class:`pyomo_irr.errors.SolverError` (without loading anything) when the
        termination condition is not optimal, instead of reporting it in the results.
    tee, load_solutions : bool, default=False, True
        Defaults of the :meth:`solve` keywords.
    options : dict, optional
        IPOPT options (``tol``, ``max_iter``, ``print_level``, ``mu_strategy``,
        ``linear_solver``, ``max_cpu_time``, ``warm_start_init_point``, …); the four
        options above may also be given here.

    Attributes
    ----------
    config : pyomo.common.config.ConfigDict
        This object's options (a copy of :data:`CONFIG`); :meth:`solve` merges its keywords
        into a copy of it.
    options : pyomo.common.config.ConfigDict
        ``config.options``, the IPOPT options (``opt.options["tol"] = 1e-8``).

    Notes
    -----
    *Caching.* The compiled functions are stored in
    :data:`~pyomo_irr.solvers.compiled.compiled_nlp_cache` under the hash of the NL
    structure: the NL text with every expression constant and linear coefficient lifted out,
    plus the sparsity pattern of the linear parts. Anything that changes only numbers —
    mutable Param values, values of fixed Vars, variable and constraint bounds, initial
    values — reuses them. Adding/removing components, fixing or unfixing a variable,
    activating a constraint, or a data value that makes the NL writer drop a term (a
    coefficient that becomes exactly 0) changes the structure and triggers a rebuild. With
    the casadi backend the IPOPT options are part of the ``nlpsol`` object, so a change of
    options constructs a new one (the derivative functions are reused).

    *Failures.* A non-optimal solve never raises unless ``raise_on_failure``. With
    ``load_solutions=True`` the point IPOPT stopped at is loaded for statuses ``ok`` and
    ``warning`` (infeasible, iteration or time limit), with a logged warning for the latter,
    as Pyomo's ``ModelSolutions.load_from`` does (stale flags included: variables that are
    not in the NL file stay stale); nothing is loaded for ``error`` statuses. Ctrl-C during
    IPOPT raises ``KeyboardInterrupt`` from :meth:`solve`, with either backend.

    *Warm start.* The primal start is the variables' current values. With the IPOPT option
    ``warm_start_init_point="yes"`` the multipliers start from the model's ``dual``,
    ``ipopt_zL_in`` and ``ipopt_zU_in`` suffixes when they exist (any direction; values in
    Pyomo's sign convention).

    *Results.* A :class:`pyomo.opt.SolverResults` with ``solver.status``,
    ``solver.termination_condition``, ``solver.message`` (IPOPT's status name),
    ``solver.iterations``, ``solver.objective_value`` (model sense),
    ``solver.wallclock_time`` (whole call, s), ``solver.backend``, and the dict
    ``solver.timing`` (also ``results.timing``) with ``nl_write_s`` (Pyomo NL writer),
    ``nl_lift_s`` (splitting structure/data), ``ad_build_s`` (CasADi import and derivative
    build, 0 when reused), ``ipopt_s`` (IPOPT including callbacks), ``load_s``, ``total_s`` and
    ``reused_build`` (bool); ``problem.sense``, ``problem.upper_bound`` (minimise) or
    ``problem.lower_bound`` (maximise) hold the objective of a loadable point;
    ``results.solution_status`` is the :class:`~pyomo.opt.SolutionStatus` and
    ``results.nlp_solution`` the values (:class:`~pyomo_irr.solvers.solution.NLPSolution`).
    """

    name = "cyipopt_nl"

    def __init__(self, **keywords: Any) -> None:
        self.config = CONFIG()
        self.cache: CompiledNLPCache = compiled_nlp_cache
        # SolverFactory turns an exception raised here into an unusable UnknownSolver with a
        # vague message, so a bad keyword is raised by the first solve() or available().
        self._invalid: InputError | None = None
        try:
            self.config = _configured(
                CONFIG, {key: value for key, value in keywords.items() if value is not None},
                "SolverFactory('cyipopt_nl')")
        except InputError as error:
            self._invalid = error

    @property
    def options(self) -> ConfigDict:
        """The IPOPT options of this object (``config.options``)."""
        return self.config.options

    # -- legacy solver interface -------------------------------------------------------------
    def available(self, exception_flag: bool = True) -> bool:
        """Whether the configured backend's IPOPT loads (cyipopt, or CasADi's ipopt plugin).

        Raises
        ------
        pyomo_irr.errors.InputError
            The object was created with an unknown keyword or a bad option value.
        pyomo_irr.errors.SolverError
            When it does not and ``exception_flag`` is true.
        """
        if self._invalid is not None:
            raise self._invalid
        backend = BACKENDS[self.config.backend]
        if backend.available():
            return True
        if exception_flag:
            raise SolverError(f"cyipopt_nl: backend {backend.name!r} needs "
                              f"{backend.requirement}, which does not load")
        return False

    def license_is_valid(self) -> bool:
        """True (open-source solver)."""
        return True

    def warm_start_capable(self) -> bool:
        """True: the current variable values are the primal start."""
        return True

    def version(self) -> tuple[int, ...]:
        """Version of cyipopt-wheels' IPOPT as a tuple, e.g. ``(3, 14, 11)``."""
        import cyipopt

        return tuple(cyipopt.IPOPT_VERSION)

    def __enter__(self) -> CyIpoptNLSolver:
        return self

    def __exit__(self, *exc_info: object) -> Literal[False]:
        return False

    @property
    def build_count(self) -> int:
        """Derivative builds so far in the shared cache (see
        :class:`~pyomo_irr.solvers.compiled.CompiledNLPCache`)."""
        return self.cache.builds

    # -- solve -------------------------------------------------------------------------------
    def _call_config(self, options: dict[str, Any] | None,
                     keywords: dict[str, Any]) -> ConfigDict:
        """This call's options: ``self.config``, then bridge options found among the
        instance's and the call's IPOPT options, then the call's keywords (later wins)."""
        ipopt_options = {**self.config.options.value(), **(options or {})}
        values = {name: ipopt_options.pop(name) for name in _BRIDGE_OPTIONS
                  if name in ipopt_options}
        values.update({key: value for key, value in keywords.items() if value is not None})
        config = _configured(self.config, values, "cyipopt_nl.solve")
        config.options = ipopt_options
        return config

    def _run_settings(self, options: dict[str, Any] | None,
                      keywords: dict[str, Any]) -> tuple[Any, Any, dict[str, Any]]:
        """This call's config, its available backend and the IPOPT options it runs with."""
        config = self._call_config(options, keywords)
        backend = BACKENDS[config.backend]
        if not backend.available():
            raise SolverError(f"{self.name}: backend {backend.name!r} needs "
                              f"{backend.requirement}, which does not load")
        ipopt_options = config.options.value()
        ipopt_options.setdefault("print_level", TEE_PRINT_LEVEL if config.tee else 0)
        if not config.tee:
            ipopt_options.setdefault("sb", "yes")
        return config, backend, ipopt_options

    def solve(self, model: BlockData, options: dict[str, Any] | None = None,
              **keywords: Any) -> SolverResults:
        """Solve ``model`` and return a :class:`pyomo.opt.SolverResults`.

        Parameters
        ----------
        model : pyomo.core.base.block.BlockData
            A concrete model with at most one active objective; pyomo.dae sets must be
            discretised.
        options : dict, optional
            IPOPT and bridge options for this call only, over ``self.options``.
        **keywords
            Per-call values of the constructor's options (``tee``, ``load_solutions``,
            ``backend``, ``ad_graph``, ``blas_threads``, ``raise_on_failure``); ``None`` keeps
            the object's.

        Returns
        -------
        pyomo.opt.SolverResults
            See the class notes for the fields.

        Raises
        ------
        pyomo_irr.errors.InputError
            An unknown keyword or option value (given here or to the constructor), or a model
            the bridge cannot express (no free variable, several objectives, external
            functions).
        pyomo_irr.errors.SolverError
            The backend's IPOPT does not load, or ``raise_on_failure=True`` and a non-optimal
            termination.
        KeyboardInterrupt
            The user pressed Ctrl-C during the solve.
        """
        tic_total = time.perf_counter()
        if self._invalid is not None:
            raise self._invalid
        config, backend, ipopt_options = self._run_settings(options, keywords)
        if len(list(model.component_data_objects(Objective, active=True))) > 1:
            raise InputError("cyipopt_nl solves one objective; deactivate the others",
                             column="objective")

        tic = time.perf_counter()
        stream = io.StringIO()
        info = NLWriter().write(model, stream, symbolic_solver_labels=False,
                                linear_presolve=False)
        nl_write_s = time.perf_counter() - tic
        if not info.variables:
            raise InputError("no free variable appears in the active constraints or objective")
        tic = time.perf_counter()
        lifted = lift_nl(stream.getvalue())
        del stream
        nl_lift_s = time.perf_counter() - tic

        nlp, symbolic_s = self.cache.compiled(lifted, choose_graph(config.ad_graph, lifted))
        scales = Scaling.from_writer(info, lifted.n_variables, lifted.n_constraints)
        warm_start_duals = str(ipopt_options.get("warm_start_init_point", "no")) == "yes"
        start = starting_point(model, info, lifted, scales, warm_start_duals)
        outcome = run_backend(backend, IpoptRun(nlp, lifted, start, ipopt_options, self.cache,
                                                config.blas_threads))

        solution = to_pyomo_solution(outcome, info, lifted, scales)
        statuses = classify(outcome.status_name)
        if config.raise_on_failure and statuses.termination != TerminationCondition.optimal:
            raise SolverError(
                f"cyipopt_nl ({config.backend}): IPOPT stopped with "
                f"{outcome.status_name} after {outcome.iterations} iterations"
            )
        tic = time.perf_counter()
        if config.load_solutions:
            _load(model, solution, statuses, outcome.status_name)
        load_s = time.perf_counter() - tic

        objective = -outcome.objective if lifted.maximise else outcome.objective
        objective /= scales.objective
        timing = {
            "nl_write_s": nl_write_s,
            "nl_lift_s": nl_lift_s,
            "ad_build_s": symbolic_s + outcome.build_s,
            "ipopt_s": outcome.ipopt_s,
            "load_s": load_s,
            "total_s": time.perf_counter() - tic_total,
            "reused_build": symbolic_s == 0.0 and outcome.build_s == 0.0,
        }
        return _results(_SolveRecord(model, config, lifted, outcome, solution, statuses,
                                     objective, timing))


def _load(model: BlockData, solution: NLPSolution, statuses: Statuses,
          status_name: str) -> None:
    """Load ``solution`` if its status is loadable (warning for a non-optimal point)."""
    if statuses.solver_status not in LOADABLE_STATUSES:
        logger.warning("cyipopt_nl: IPOPT stopped with %s; nothing loaded into model %r",
                       status_name, model.name)
        return
    if statuses.solver_status == SolverStatus.warning:
        logger.warning(
            "Loading a SolverResults object with a warning status into "
            "model.name=%r; termination condition: %s (IPOPT: %s)",
            model.name, statuses.termination, status_name)
    solution.load_into(model)


def _results(record: _SolveRecord) -> SolverResults:
    """Assemble the :class:`~pyomo.opt.SolverResults` of one solve."""
    lifted, outcome, statuses = record.lifted, record.outcome, record.statuses
    backend = record.config.backend
    results = SolverResults()
    results.problem.name = record.model.name
    results.problem.number_of_variables = lifted.n_variables
    results.problem.number_of_constraints = lifted.n_constraints
    results.problem.number_of_objectives = 1
    results.problem.sense = maximize if lifted.maximise else minimize
    if statuses.solver_status in LOADABLE_STATUSES:
        if lifted.maximise:
            results.problem.lower_bound = record.objective
        else:
            results.problem.upper_bound = record.objective
    results.solver.name = f"cyipopt_nl ({backend})"
    results.solver.backend = backend
    results.solver.status = statuses.solver_status
    results.solver.termination_condition = statuses.termination
    results.solver.message = outcome.status_name
    results.solver.iterations = outcome.iterations
    results.solver.objective_value = record.objective
    results.solver.wallclock_time = record.timing["total_s"]
    results.solver.timing = record.timing
    results.timing = record.timing
    results.solution_status = statuses.solution_status
    results.nlp_solution = record.solution
    return results
