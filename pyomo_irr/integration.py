"""Stiff integration with scipy's BDF whose numerical failures are :class:`SolverError`\\ s.

The full-model baseline integrator, the reduction's snapshot and test runs and the
scheduler's start all integrate with ``scipy.integrate.solve_ivp(method="BDF")``. A
numerical failure there is a failed integration the caller can act on (a reduction sweep
records NaN, a horizon moves on to its next attempt), not a programming error, whichever way
scipy reports it:

* a failed status (the step size fell below the spacing of the numbers);
* a singular iteration matrix (scipy's sparse LU raises ``RuntimeError``);
* a right-hand side or Jacobian that turned non-finite (scipy's dense LU raises
  ``ValueError: array must not contain infs or NaNs``);
* a non-finite state at a returned time.

Any other exception (a wrong shape, a ``KeyboardInterrupt``) passes through unchanged.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.integrate import solve_ivp

from pyomo_irr.errors import SolverError

__all__ = ["integrate_bdf"]

NON_FINITE = "infs or NaNs"
"""What scipy's (and numpy's) finiteness checks say in their ``ValueError``."""


def integrate_bdf(fun: Callable[..., ArrayLike],
                  t_span: tuple[float, float], y0: ArrayLike, *, what: str,
                  **options: Any) -> Any:
    """``solve_ivp(fun, t_span, y0, method="BDF", **options)``, its ``OdeResult`` returned.

    Parameters
    ----------
    fun, t_span, y0, **options
        As :func:`scipy.integrate.solve_ivp`.
    what : str
        What is integrated, for the message: ``f"{what} failed: …"``.

    Raises
    ------
    SolverError
        The integration failed numerically (see the module docstring).
    """
    try:
        solution = solve_ivp(fun, t_span, y0, method="BDF", **options)
    except RuntimeError as error:
        raise SolverError(f"{what} failed: {error}") from error
    except ValueError as error:
        if NON_FINITE not in str(error):
            raise
        raise SolverError(f"{what} failed: the right-hand side or its Jacobian is not finite "
                          f"({error})") from error
    if solution.status != 0:
        raise SolverError(f"{what} failed: {solution.message}")
    finite = np.isfinite(solution.y).all(axis=0)
    if not finite.all():
        raise SolverError(f"{what} failed: the state is not finite at t = "
                          f"{solution.t[np.argmin(finite)]:g} s")
    return solution
