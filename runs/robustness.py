"""The seed's robustness study: the optimiser's season from several uniform initial heads.

Scenario 1 from −0.5 m (wet), −2.0 m (the config's) and −3.2 m (below the actual zone). The
figure shows, as the seed paper does, one root-zone node's head (ring 1, sector 1, first root
layer) and sprinkler 1's depth per event for the three cases; the table gives each season's
figures and the hours below the actual zone after the first day.

Usage: ``python runs/robustness.py runs/scenario1.toml --out runs/out/robustness
[--heads=-0.5,-2.0,-3.2] [--days N] [--ntheta N]``

Writes ``OUT/initial_states.csv``, ``OUT/initial_states.png`` and each season's files in
``OUT/initial_<head>m/``.
"""

from __future__ import annotations

import argparse

from pyomo_irr.io import atomic_write_csv
from pyomo_irr.plots import plot_initial_states
from pyomo_irr.schedule import schedule_frame
from pyomo_irr.studies import (
    add_study_arguments,
    initial_state_study,
    root_node_heads,
    study_from_arguments,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_study_arguments(parser)
    parser.add_argument("--heads", default="-0.5,-2.0,-3.2",
                        help="initial heads (m), comma-separated")
    args = parser.parse_args()
    study = study_from_arguments(args, plots=False)
    heads = [float(v) for v in args.heads.split(",") if v]
    table, results = initial_state_study(study, heads)
    atomic_write_csv(study.out_dir / "initial_states.csv", table, index=False,
                     float_format="%.6g")
    scenario = study.scenario()
    runs = {f"initial head {head:g} m": (*root_node_heads(scenario, result),
                                         schedule_frame(result.events, scenario.grid.nr))
            for head, result in results.items()}
    plot_initial_states(study.out_dir / "initial_states.png", runs, study.config.zone.actual_m,
                        study.config.weather.season_days)
    print(table.to_string(index=False))


if __name__ == "__main__":
    main()
