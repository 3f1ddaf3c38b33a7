"""A scenario's reduced model and its MSE-vs-order study, from one set of settings.

The config → settings mapping is :meth:`pyomo_irr.scenario.Scenario.reduction_settings`;
:func:`build_reduced_model` (the season's reduced model) and :func:`reduction_study` (the
``reduce`` command's sweep) both start from it, so the threshold and order the study reports
are the ones the season uses.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

from pyomo_irr.reduction.model import ReducedModel
from pyomo_irr.reduction.study import SCENARIO_SWEEP_ORDERS, ReductionStudy, run_reduction_study

if TYPE_CHECKING:
    from pyomo_irr.scenario import Scenario

SNAPSHOT_KS_FRACTION = 0.5
"""Snapshot fluxes are capped at this fraction of the field's smallest surface Ks."""


def build_reduced_model(scenario: Scenario) -> ReducedModel:
    """The scenario's reduced model, from a snapshot run of its full model (DESIGN §4).

    Snapshots and clustering as :meth:`~pyomo_irr.scenario.Scenario.reduction_settings` says,
    fitted by its :class:`~pyomo_irr.reduction.clustering.ClusteringReducer` at the config's
    threshold. Ring is a clustering key in every layer from the surface down to the deepest
    root layer, so every sprinkler's input reaches states of its own (the input map has rank
    ``nr``) and every ring's root zone is constrained on its own; a surface cluster spanning
    rings would see only the area-weighted sum of their inputs, and the optimiser could move
    water between those rings for free. Below the root zone ring (and layer) stay keys
    (``deep_key="ring_layer"``): a deep cluster spanning rings would carry water from a
    watered ring's column into a dry one's.
    """
    settings = scenario.reduction_settings()
    assert settings.threshold is not None  # reduction_settings always fixes it
    reducer = settings.reducer(settings.threshold).fit(scenario.model,
                                                       settings.train_snapshots(scenario.model))
    return ReducedModel(scenario.model, reducer.labels_)


def reduction_study(scenario: Scenario) -> ReductionStudy:
    """The scenario's MSE-vs-order sweep with the clustering its season uses.

    :func:`run_reduction_study` with the scenario's reduction settings: ``study.threshold`` is
    the config's ``distance_threshold`` and ``study.labels`` / ``study.order`` are those of
    :func:`build_reduced_model` (same snapshots, same reducer). Beside them, the sweep of
    the target orders :data:`~pyomo_irr.reduction.study.SCENARIO_SWEEP_ORDERS` (clamped to
    the orders the keys allow; the thresholds are the feature's own) with the POD baseline.
    """
    settings = replace(scenario.reduction_settings(), thresholds=None,
                       orders=SCENARIO_SWEEP_ORDERS)
    return run_reduction_study(scenario.model, settings)
