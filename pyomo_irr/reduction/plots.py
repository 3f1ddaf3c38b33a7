"""Figures of the reduction study: MSE against order, and cluster maps of every layer."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from pyomo_irr.grid import CylindricalGrid


def plot_sweep(sweep: pd.DataFrame, path: str | os.PathLike[str]) -> Path:
    """Plot MSE (log scale) against order of a :func:`reduction_sweep` table to ``path``."""
    import matplotlib.pyplot as plt

    from pyomo_irr.plots import save_figure

    table = sweep.sort_values("order")
    figure, axes = plt.subplots(figsize=(6, 4))
    axes.semilogy(table["order"], table["mse_m2"], "o-", label="clustering")
    if "pod_mse_m2" in table:
        axes.semilogy(table["order"], table["pod_mse_m2"], "s--", label="POD (same order)")
    axes.set_xlabel("reduced order r")
    axes.set_ylabel("MSE of heads (m²)")
    axes.grid(True, which="both", alpha=0.3)
    axes.legend()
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

