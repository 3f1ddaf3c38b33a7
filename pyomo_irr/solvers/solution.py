r"""IPOPT's multipliers ↔ Pyomo's sign convention, scaling, and loading a solution into a model.

Sign convention (the one Pyomo's ``ipopt`` shows, set by IPOPT's AMPL driver
``AmplTNLP::finalize_solution`` [1]_ and passed through unchanged by Pyomo's SOL reader
``pyomo.contrib.solver.solvers.asl_sol_reader``): every multiplier is the derivative of the
optimal objective value with respect to the bound it belongs to,

.. math::

    \mathrm{dual}_i = \frac{\partial f^*}{\partial b_i}, \qquad
    z^L_j = \frac{\partial f^*}{\partial x^L_j}, \qquad
    z^U_j = \frac{\partial f^*}{\partial x^U_j},

with :math:`b_i` the active bound of constraint :math:`i`. In terms of IPOPT's own multipliers
(:math:`\lambda`, :math:`z_L \ge 0`, :math:`z_U \ge 0` of :math:`\min \sigma f` with
:math:`\sigma = +1` to minimise and :math:`-1` to maximise):
``dual = -σ λ``, ``ipopt_zL_out = σ z_L``, ``ipopt_zU_out = -σ z_U``. So when minimising an
active ``≥`` constraint has a positive dual, an active ``≤`` one a negative dual,
``ipopt_zL_out ≥ 0`` and ``ipopt_zU_out ≤ 0``; maximising flips all three signs. With the NL
writer's scaling (variables :math:`s_x`, constraints :math:`s_c`, objective :math:`s_f`) the
values are ``dual·s_c/s_f`` and ``z·s_x/s_f``.

References
----------
.. [1] IPOPT, ``src/Apps/AmplSolver/AmplTNLP.cpp`` (sign of the multipliers written to the
   SOL file).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from pyomo.core.base.block import BlockData
from pyomo.core.base.suffix import Suffix
from pyomo.core.expr import value as pyomo_value
from pyomo.core.staleflag import StaleFlagManager

from pyomo_irr.solvers.backends import IpoptOutcome, IpoptStart
from pyomo_irr.solvers.nl import FloatArray, LiftedNL


@dataclass
class NLPSolution:
    """Primal and dual values of one solve, unscaled and in Pyomo's ipopt sign convention.

    Attributes
    ----------
    variables, constraints : list
        Pyomo ``VarData`` and ``ConstraintData`` in NL order.
    eliminated_vars : list of (VarData, expression)
        Variables the NL writer eliminated, evaluated after the others are loaded.
    primal : numpy.ndarray, shape (n,)
        Variable values.
    duals : numpy.ndarray, shape (m,)
        :math:`\\partial f^* / \\partial b_i` for each constraint.
    z_lower, z_upper : numpy.ndarray, shape (n,)
        :math:`\\partial f^* / \\partial x^L_j` (``ipopt_zL_out``) and
        :math:`\\partial f^* / \\partial x^U_j` (``ipopt_zU_out``).
    """

    variables: list[Any]
    constraints: list[Any]
    eliminated_vars: list[tuple[Any, Any]]
    primal: FloatArray
    duals: FloatArray
    z_lower: FloatArray
    z_upper: FloatArray

    def load_into(self, model: BlockData) -> None:
        """Set variable values and fill the model's import suffixes that exist.

        As Pyomo's ``ModelSolutions.load_from``: every variable is marked stale first, the
        loaded ones become fresh (so variables the NL file did not contain, including fixed
        ones, are left stale), and the flag then advances lazily.

        Parameters
        ----------
        model : pyomo.core.base.block.BlockData
            The model that was solved; suffixes ``dual``, ``ipopt_zL_out`` and
            ``ipopt_zU_out`` are filled when they exist with import enabled.
        """
        StaleFlagManager.mark_all_as_stale()
        for var, value in zip(self.variables, self.primal.tolist(), strict=True):
            var.set_value(value, skip_validation=True)
        for var, expression in self.eliminated_vars:
            var.set_value(float(pyomo_value(expression)), skip_validation=True)
        for name, components, values in (
            ("dual", self.constraints, self.duals),
            ("ipopt_zL_out", self.variables, self.z_lower),
            ("ipopt_zU_out", self.variables, self.z_upper),
        ):
            suffix = model_suffix(model, name)
            if suffix is not None and suffix.import_enabled():
                suffix.update(zip(components, values.tolist(), strict=True))
        StaleFlagManager.mark_all_as_stale(delayed=True)


def model_suffix(model: BlockData, name: str) -> Suffix | None:
    """The model's top-level :class:`~pyomo.core.base.suffix.Suffix` called ``name``."""
    component = model.component(name)
    return component if isinstance(component, Suffix) else None


@dataclass(frozen=True)
class Scaling:
    """Scaling factors of the NL writer (all 1 for an unscaled model)."""

    variables: FloatArray
    constraints: FloatArray
    objective: float

    @classmethod
    def from_writer(cls, info: Any, n_var: int, n_con: int) -> Scaling:
        """From the NL writer's ``info.scaling`` (``None`` when the model has no
        ``scaling_factor`` suffix)."""
        if info.scaling is None:
            return cls(np.ones(n_var), np.ones(n_con), 1.0)
        objective_scale = info.scaling.objectives[0] if info.scaling.objectives else 1.0
        return cls(np.asarray(info.scaling.variables, dtype=float),
                   np.asarray(info.scaling.constraints, dtype=float), float(objective_scale))


def starting_point(model: BlockData, info: Any, lifted: LiftedNL, scales: Scaling,
                   warm_start_duals: bool) -> IpoptStart:
    """Initial primal (from the NL file) and, if asked, multipliers from the model's suffixes.

    Multipliers are converted from Pyomo's convention (module docstring) to IPOPT's.
    """
    sign = -1.0 if lifted.maximise else 1.0
    n_var, n_con = lifted.n_variables, lifted.n_constraints
    start = IpoptStart(x=lifted.x_initial.copy(), lam_g=np.zeros(n_con),
                       z_lower=np.zeros(n_var), z_upper=np.zeros(n_var))
    if not warm_start_duals:
        return start
    obj_scale = scales.objective
    sources = (("dual", "lam_g", info.constraints, -sign * obj_scale / scales.constraints),
               ("ipopt_zL_in", "z_lower", info.variables, sign * obj_scale / scales.variables),
               ("ipopt_zU_in", "z_upper", info.variables, -sign * obj_scale / scales.variables))
    for suffix_name, key, components, factor in sources:
        suffix = model_suffix(model, suffix_name)
        if suffix is not None and len(suffix):
            values = np.array([suffix.get(component, 0.0) or 0.0 for component in components])
            setattr(start, key, values * factor)
    start.z_lower = np.maximum(start.z_lower, 0.0)
    start.z_upper = np.maximum(start.z_upper, 0.0)
    return start


def to_pyomo_solution(outcome: IpoptOutcome, info: Any, lifted: LiftedNL,
                      scales: Scaling) -> NLPSolution:
    """Unscale the IPOPT outcome and convert multipliers to Pyomo's sign convention."""
    sign = -1.0 if lifted.maximise else 1.0
    return NLPSolution(
        variables=list(info.variables),
        constraints=list(info.constraints),
        eliminated_vars=list(info.eliminated_vars),
        primal=outcome.x / scales.variables,
        duals=-sign * outcome.lam_g * scales.constraints / scales.objective,
        z_lower=sign * outcome.z_lower * scales.variables / scales.objective,
        z_upper=-sign * outcome.z_upper * scales.variables / scales.objective,
    )
