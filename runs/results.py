"""Regenerate the README's results: every scenario with all three controllers, the seed's
figures, the robustness study and the water–pivot-run trade-off.

1. Scenarios 1–3 (``runs/scenario{1,2,3}.toml``): the optimiser, the fixed calendar and the
   MAD rule on the same plant and weather (:func:`pyomo_irr.studies.compare_controllers`).
2. The seed's figures from the optimiser's seasons: scenario 1's root layer at the season's
   end as a polar map of the field; scenario 2's layer 3 at the end; scenario 3's mean head of
   every layer over the season with the weather.
3. Scenario 1 from −0.5, −2.0 and −3.2 m (:func:`~pyomo_irr.studies.initial_state_study`).
4. Stability of scenarios 1 and 3: the optimiser's season again under 1 cm of measurement
   noise and under the plant's synchronisation interval halved.
5. The trade-off of scenarios 1 and 3 (:func:`~pyomo_irr.studies.tradeoff_study`) over the
   water weight, the time weight and the irrigation length.

Usage: ``python runs/results.py [--out runs/out/results] [--scenarios 1,2,3] [--skip pareto]
[--days N] [--ntheta N] [--publish]``. Every season is written under ``OUT`` and resumes from
its checkpoint when the command is run again. ``--publish`` (only with the configs as they
are: no ``--days``/``--ntheta``) copies the figures into ``docs/figures/`` and rewrites the
README's results table and its water-balance table between their
``<!-- results-table:start/end -->`` and ``<!-- water-balance:start/end -->`` lines;
``OUT/results.md`` gets every table in any case.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from pyomo_irr.io import atomic_write_text
from pyomo_irr.plots import (
    plot_field_layer,
    plot_initial_states,
    plot_layers_with_weather,
    plot_tradeoff,
)
from pyomo_irr.schedule import schedule_frame
from pyomo_irr.studies import (
    SeasonStudy,
    compare_controllers,
    initial_state_study,
    markdown_table,
    replace_marked,
    results_markdown,
    root_node_heads,
    study_from_arguments,
    sweep_points,
    tradeoff_study,
    water_balance_markdown,
)
from pyomo_irr.units import SECONDS_PER_DAY

ROOT = Path(__file__).resolve().parents[1]
LABELS = {1: "1 (loam, grass, 4 mm/day, 100 d)", 2: "2 (kriged soils, grass, 4 mm/day, 100 d)",
          3: "3 (loam, lettuce, Champion 2018, 75 d)"}
TRADEOFF_AXES = {"weights.water": [0.3, 1.0, 3.0], "weights.time": [1.0, 3.0],
                 "horizon.irrigation_revolutions": [3, 6]}
INITIAL_HEADS_M = (-0.5, -2.0, -3.2)
STEPS = ("compare", "robustness", "stability", "pareto")


def study_of(number: int, out: Path, args: argparse.Namespace, name: str) -> SeasonStudy:
    """Scenario ``number``'s study in ``out / name`` with the command's ``--days``/``--ntheta``."""
    return study_from_arguments(
        argparse.Namespace(config=ROOT / "runs" / f"scenario{number}.toml", out=out / name,
                           days=args.days, ntheta=args.ntheta),
        plots=name.startswith("scenario"))


def seed_figure(number: int, study: SeasonStudy, final_heads_m: np.ndarray,
                times_s: np.ndarray, root_heads_m: np.ndarray, figures: Path) -> Path:
    """Scenario 1 / 2: a layer of the field at the end; scenario 3: layers with the weather."""
    scenario = study.scenario()
    if number in (1, 2):
        layer = min(scenario.root_layers) if number == 1 else 2
        return plot_field_layer(figures / f"scenario{number}_layer{layer + 1}_end.png",
                                scenario.grid, final_heads_m, layer,
                                f"Scenario {number}: layer {layer + 1} at the season's end (m)")
    layers = scenario.grid.layer[scenario.root_nodes()]
    heads = {f"layer {k + 1}": root_heads_m[:, layers == k].mean(axis=1)
             for k in sorted(set(layers.tolist()))}
    days = np.arange(study.config.weather.season_days, dtype=float)
    weather = scenario.weather.loc[scenario.season_start:].iloc[: days.size]
    rain = weather["rain_mm"].to_numpy(float)
    eto = weather["eto_mm"].to_numpy(float)
    return plot_layers_with_weather(figures / "scenario3_layers_weather.png",
                                    times_s / SECONDS_PER_DAY, heads, days, rain, eto,
                                    study.config.zone.actual_m,
                                    "Scenario 3: mean head of every layer (optimiser)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "runs" / "out" / "results"))
    parser.add_argument("--scenarios", default="1,2,3")
    parser.add_argument("--skip", default="", help=f"comma-separated steps of {STEPS}")
    parser.add_argument("--days", type=int)
    parser.add_argument("--ntheta", type=int)
    parser.add_argument("--publish", action="store_true")
    args = parser.parse_args()
    if args.publish and (args.days or args.ntheta):
        parser.error("--publish reports the configs as they are: drop --days and --ntheta")
    out = Path(args.out)
    figures = out / "figures"
    skip = {s for s in args.skip.split(",") if s}
    numbers = [int(s) for s in args.scenarios.split(",") if s]
    sections: list[str] = []
    tables: dict[str, pd.DataFrame] = {}

    if "compare" not in skip:
        for number in numbers:
            study = study_of(number, out, args, f"scenario{number}")
            table, results = compare_controllers(study)
            tables[LABELS[number]] = table
            mpc = results["mpc"]
            seed_figure(number, study, mpc.final_heads_m, mpc.times_s, mpc.root_heads_m, figures)
            for name in ("root_heads", "schedule"):
                shutil.copyfile(study.out_dir / "mpc" / f"{name}.png",
                                figures / f"scenario{number}_mpc_{name}.png")
            sections.append(f"## Scenario {LABELS[number]}\n\n{markdown_table(table)}\n")

    if "robustness" not in skip:
        study = study_of(1, out, args, "robustness")
        table, results = initial_state_study(study, INITIAL_HEADS_M)
        scenario = study.scenario()
        runs = {f"initial head {head:g} m": (*root_node_heads(scenario, result),
                                             schedule_frame(result.events, scenario.grid.nr))
                for head, result in results.items()}
        plot_initial_states(figures / "scenario1_initial_states.png", runs,
                            study.config.zone.actual_m, study.config.weather.season_days)
        sections.append(f"## Initial states (scenario 1)\n\n{markdown_table(table)}\n")

    if "stability" not in skip:
        for number in (n for n in numbers if n in (1, 3)):
            study = study_of(number, out, args, f"stability{number}")
            sync_s = study.config.simulation.multirate_sync_s
            table = tradeoff_study(study, [{}, {"closedloop.measurement_noise_m": 0.01},
                                           {"simulation.multirate_sync_s": sync_s / 2}],
                                   baselines=())
            sections.append(f"## Stability (scenario {number})\n\n{markdown_table(table)}\n")

    if "pareto" not in skip:
        for number in (n for n in numbers if n in (1, 3)):
            study = study_of(number, out, args, f"tradeoff{number}")
            table = tradeoff_study(study, sweep_points(TRADEOFF_AXES))
            plot_tradeoff(figures / f"scenario{number}_tradeoff.png", table,
                          f"Scenario {number}: water against pivot runs")
            sections.append(f"## Trade-off (scenario {number})\n\n"
                            f"{markdown_table(table)}\n")

    atomic_write_text(out / "results.md", "# Results\n\n" + "\n".join(sections))
    if args.publish:
        docs = ROOT / "docs" / "figures"
        for png in figures.glob("*.png"):
            shutil.copyfile(png, docs / png.name)
        if tables:
            readme = ROOT / "README.md"
            text = replace_marked(readme.read_text(encoding="utf-8"), "results-table",
                                  results_markdown(tables))
            atomic_write_text(readme, replace_marked(text, "water-balance",
                                                     water_balance_markdown(tables)))
    print(f"tables in {out / 'results.md'}, figures in {figures}")


if __name__ == "__main__":
    main()
