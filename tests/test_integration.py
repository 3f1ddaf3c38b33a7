"""Tests of :func:`pyomo_irr.integration.integrate_bdf`: scipy BDF's numerical failures,
however scipy reports them, are SolverErrors naming what was integrated; anything else passes
through."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import OptimizeResult

from pyomo_irr import integration
from pyomo_irr.errors import SolverError
from pyomo_irr.integration import integrate_bdf


def decay(_: float, y: np.ndarray) -> np.ndarray:
    return -y


def test_a_smooth_problem_returns_scipys_result() -> None:
    solution = integrate_bdf(decay, (0.0, 1.0), [1.0], rtol=1e-8, atol=1e-10, what="decay")
    assert solution.y[0, -1] == pytest.approx(np.exp(-1.0), rel=1e-6)


def test_a_right_hand_side_that_turns_nan_is_a_solver_error() -> None:
    """NaN from the start: scipy's LU of its finite-difference Jacobian raises ValueError."""
    with pytest.raises(SolverError, match="element 3 failed: the right-hand side or its "
                                          "Jacobian is not finite"):
        integrate_bdf(lambda _, y: np.full_like(y, np.nan), (0.0, 1.0), [1.0, 2.0],
                      what="element 3")


def test_a_non_finite_state_with_a_success_status_is_a_solver_error(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The returned states are checked, not only scipy's status."""
    def nan_at_the_end(*args: object, **kwargs: object) -> OptimizeResult:
        return OptimizeResult(t=np.array([0.0, 0.5, 1.0]), y=np.array([[1.0, 0.6, np.nan]]),
                         status=0, message="The solver successfully reached the end.")

    monkeypatch.setattr(integration, "solve_ivp", nan_at_the_end)
    with pytest.raises(SolverError, match="^run failed: the state is not finite at t = 1 s$"):
        integrate_bdf(decay, (0.0, 1.0), [1.0], what="run")


def test_a_singular_factorisation_and_a_failed_status_are_solver_errors(
        monkeypatch: pytest.MonkeyPatch) -> None:
    def singular(*args: object, **kwargs: object) -> None:
        raise RuntimeError("Factor is exactly singular")

    monkeypatch.setattr(integration, "solve_ivp", singular)
    with pytest.raises(SolverError, match="^run failed: Factor is exactly singular$"):
        integrate_bdf(decay, (0.0, 1.0), [1.0], what="run")
    monkeypatch.undo()
    # y' = y², y(0) = 1 blows up at t = 1: the step size falls below the numbers' spacing
    with pytest.raises(SolverError, match="^blow-up failed: Required step size"):
        integrate_bdf(lambda _, y: y ** 2, (0.0, 2.0), [1.0], what="blow-up",
                      jac=lambda _, y: np.array([[2.0 * y[0]]]))


def test_programming_errors_pass_through() -> None:
    with pytest.raises(ValueError, match="shape") as caught:
        integrate_bdf(lambda _, y: np.ones(3), (0.0, 1.0), [1.0, 2.0], what="wrong shape")
    assert not isinstance(caught.value, SolverError)
    def missing_key(_: float, y: np.ndarray) -> np.ndarray:
        raise KeyError("tp")

    with pytest.raises(KeyError):
        integrate_bdf(missing_key, (0.0, 1.0), [1.0], what="missing key")
