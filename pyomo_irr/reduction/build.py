"""A scenario's reduction: one mapping from the config's ``[reduction]`` section to settings.

:func:`reduction_settings` is the only place that turns a scenario into reduction settings;
:func:`build_reduced_model` (the season's reduced model) and :func:`reduction_study` (the
``reduce`` command's sweep) both start from it, so the threshold and order the study reports
are the ones the season uses.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from pyomo_irr.reduction.model import ReducedModel
from pyomo_irr.reduction.study import (
    ReductionCase,
    ReductionSettings,
    ReductionStudy,
    run_reduction_study,
)

if TYPE_CHECKING:
    from pyomo_irr.scenario import Scenario

logger = logging.getLogger(__name__)

SNAPSHOT_KS_FRACTION = 0.5
"""Snapshot fluxes are capped at this fraction of the field's smallest surface Ks."""


def reduction_settings(scenario: Scenario) -> ReductionSettings:
    """The scenario's reduction settings, from its config's ``[reduction]`` section.

    Training case: the initial head ``snapshot_head_m`` for ``snapshot_days`` under a
    constant surface flux of ``snapshot_u_m_per_s`` scaled per ring by
    ``snapshot_ring_profile`` (resampled to the field's rings; unequal rates, so that the
    rings, which the pivot waters separately, separate into clusters), with the season's mean
    transpiration and evaporation. The flux is capped at :data:`SNAPSHOT_KS_FRACTION` × the
    field's smallest surface Ks: the snapshot run has no ponding (revolution-averaged inputs
    stay below Ks, DESIGN §3). Test case of the sweep: the same input from the season's
    initial head. Clustering: the config's distance threshold (a fixed choice, added to the
    sweep 0.3 … 3.5), split by layer when ``split_layers`` is set, and by ring in the surface
    and root-zone layers when ``split_rings`` is set. The POD baseline is in the sweep.
    """
    config = scenario.config.reduction
    grid = scenario.grid
    profile = np.interp(np.linspace(0.0, 1.0, grid.nr),
                        np.linspace(0.0, 1.0, len(config.snapshot_ring_profile)),
                        config.snapshot_ring_profile)
    ks_min = float(scenario.model.saturated_conductivity()[grid.surface_nodes].min())
    u_base = min(config.snapshot_u_m_per_s, SNAPSHOT_KS_FRACTION * ks_min)
    if u_base < config.snapshot_u_m_per_s:
        logger.warning("snapshot flux capped at %.1f x the smallest surface Ks (no ponding in "
                       "the snapshot run): %.3g m/s", SNAPSHOT_KS_FRACTION, u_base)
    forcing = scenario.forcing
    train = ReductionCase(h0_m=config.snapshot_head_m,
                          u_m_per_s=tuple(float(u) for u in u_base * profile),
                          days=config.snapshot_days,
                          tp_m_per_s=float(np.mean(forcing.tp_m_per_s)),
                          ev_m_per_s=float(np.mean(forcing.ev_m_per_s)))
    return ReductionSettings(
        train_cases=(train,),
        test_case=replace(train, h0_m=scenario.config.initial.head_m),
        split_layers=config.split_layers,
        split_rings=(0, *scenario.root_layers) if config.split_rings else (),
        quantity=config.cluster_quantity,
        threshold=config.distance_threshold,
        pod=True,
    )


def build_reduced_model(scenario: Scenario) -> ReducedModel:
    """The scenario's reduced model, from a snapshot run of its full model (DESIGN §4).

    Snapshots and clustering as :func:`reduction_settings` says, fitted by its
    :class:`~pyomo_irr.reduction.clustering.ClusteringReducer` at the config's threshold.
    Splitting by ring (``split_rings``) gives every sprinkler's input a state of its own and
    constrains every ring's root zone on its own; without it a surface cluster spanning rings
    sees only the area-weighted sum of their inputs, and the optimiser can move water between
    those rings for free (it starved the outer rings of scenario 1 in one horizon).
    """
    settings = reduction_settings(scenario)
    assert settings.threshold is not None  # reduction_settings always fixes it
    reducer = settings.reducer(settings.threshold).fit(scenario.model,
                                                       settings.train_snapshots(scenario.model))
    return ReducedModel(scenario.model, reducer.labels_)


def reduction_study(scenario: Scenario) -> ReductionStudy:
    """The scenario's MSE-vs-order sweep with the clustering its season uses.

    :func:`run_reduction_study` with :func:`reduction_settings`: ``study.threshold`` is the
    config's ``distance_threshold`` and ``study.labels`` / ``study.order`` are those of
    :func:`build_reduced_model` (same snapshots, same reducer); the sweep over 0.3 … 3.5 with
    the POD baseline is beside them.
    """
    return run_reduction_study(scenario.model, reduction_settings(scenario))
