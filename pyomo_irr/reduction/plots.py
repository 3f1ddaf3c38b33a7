"""Figures of the reduction study: MSE against order, and cluster maps of every layer."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from pyomo_irr.grid import CylindricalGrid

_PANELS = (("mse_m2", "pod_mse_m2", "MSE of heads (m²)"),
           ("theta_mse", "pod_theta_mse", "MSE of θ ((m³/m³)²)"))


def plot_sweep(sweep: pd.DataFrame, path: str | os.PathLike[str], by: str | None = None
               ) -> Path:
    """Plot MSE (log scale) against order of a :func:`reduction_sweep` table to ``path``.

    One panel for heads and, when the table has ``theta_mse``, one for θ; POD beside the
    clustering when the table has its columns. ``by`` names a column whose values get one
    clustering line each (e.g. the feature); POD is drawn once per order.
    """
    import matplotlib.pyplot as plt

    from pyomo_irr.plots import save_figure

    panels = [panel for panel in _PANELS if panel[0] in sweep]
    figure, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4), squeeze=False)
    groups = [(None, sweep)] if by is None else list(sweep.groupby(by, sort=False))
    for ax, (column, pod_column, label) in zip(axes[0], panels, strict=True):
        for name, table in groups:
            table = table.drop_duplicates("order").sort_values("order")
            ax.semilogy(table["order"], table[column], "o-",
                        label="clustering" if name is None else str(name))
        if pod_column in sweep:
            pod = sweep.drop_duplicates("order").sort_values("order")
            ax.semilogy(pod["order"], pod[pod_column], "ks--", label="POD (same order)")
        ax.set_xlabel("reduced order r")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    return save_figure(figure, path)


def plot_clusters(grid: CylindricalGrid, labels: ArrayLike, path: str | os.PathLike[str]) -> Path:
    """Cluster map of every layer on polar axes (one panel per layer), saved to ``path``."""
    import matplotlib.pyplot as plt

    from pyomo_irr.plots import save_figure

    labels = np.asarray(labels).reshape(grid.nz, grid.nr, grid.ntheta)
    theta_edges = np.linspace(0.0, 2.0 * np.pi, grid.ntheta + 1)
    r_edges = np.linspace(0.0, grid.radius_m, grid.nr + 1)
    columns = min(grid.nz, 3)
    rows = -(-grid.nz // columns)
    figure, axes = plt.subplots(rows, columns, subplot_kw={"projection": "polar"},
                                figsize=(3.2 * columns, 3.2 * rows), squeeze=False)
    r_max = int(labels.max()) + 1
    for k, ax in enumerate(axes.ravel()):
        if k >= grid.nz:
            ax.set_visible(False)
            continue
        ax.pcolormesh(theta_edges, r_edges, labels[k] % 20, cmap="tab20", vmin=0, vmax=19)
        ax.set_title(f"layer {k} (z = {grid.z[grid.layer_nodes(k)[0]]:.3f} m)", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    figure.suptitle(f"{r_max} clusters")
    return save_figure(figure, path)

