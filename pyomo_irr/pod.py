"""The POD–Galerkin baseline; it lives in :mod:`pyomo_irr.reduction.pod`."""

from pyomo_irr.reduction.pod import PODModel

__all__ = ["PODModel"]
