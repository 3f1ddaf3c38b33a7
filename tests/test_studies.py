"""Season studies: config overrides, controllers side by side, trade-off and initial states."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pyomo_irr.closedloop import FixedCalendarController, run_season
from pyomo_irr.config import load_config, with_overrides
from pyomo_irr.errors import InputError
from pyomo_irr.plots import plot_field_layer, plot_tradeoff
from pyomo_irr.studies import (
    SUMMARY_COLUMNS,
    SeasonStudy,
    compare_controllers,
    initial_state_study,
    markdown_table,
    replace_marked,
    results_markdown,
    root_node_heads,
    sweep_points,
    tradeoff_study,
    water_balance_markdown,
)


@pytest.fixture(scope="module")
def config_path(tmp_path_factory: pytest.TempPathFactory,
                coarse_config: Callable[..., Path]) -> Path:
    return coarse_config(tmp_path_factory.mktemp("study"), days=6)


def test_overrides_are_validated_like_the_file(config_path: Path) -> None:
    config = load_config(config_path)
    changed = with_overrides(config, {"weights.water": 0.5, "initial.head_m": -0.5,
                                      "horizon.irrigation_revolutions": 6})
    assert (changed.weights.water, changed.initial.head_m) == (0.5, -0.5)
    assert changed.horizon.irrigation_revolutions == 6
    assert changed.field == config.field and config.weights.water != 0.5
    for bad, column in (({"weights.wter": 1.0}, "weights.wter"), ({"wieghts.water": 1.0},
                        "wieghts.water"), ({"weights.water": "a"}, "water"),
                        ({"pivot.u_max_m_per_s": -1.0}, "u_max_m_per_s"),
                        ({"zone.conservative_m": [-4.0, -1.0]}, "conservative_m")):
        with pytest.raises(InputError) as caught:
            with_overrides(config, bad)
        assert caught.value.column == column


def test_sweep_points_are_every_combination() -> None:
    points = sweep_points({"weights.water": [0.3, 1.0], "horizon.irrigation_revolutions": [3, 6]})
    assert points == [{"weights.water": 0.3, "horizon.irrigation_revolutions": 3},
                      {"weights.water": 0.3, "horizon.irrigation_revolutions": 6},
                      {"weights.water": 1.0, "horizon.irrigation_revolutions": 3},
                      {"weights.water": 1.0, "horizon.irrigation_revolutions": 6}]


def test_baselines_side_by_side_equal_their_own_seasons(config_path: Path,
                                                         tmp_path: Path) -> None:
    study = SeasonStudy(load_config(config_path), tmp_path, plots=False)
    table, results = compare_controllers(study, ("fixed", "mad"))
    assert list(table.columns) == SUMMARY_COLUMNS and list(table["controller"]) == ["fixed", "mad"]
    alone = run_season(study.scenario(), FixedCalendarController(study.scenario()),
                       progress=False)
    assert table.loc[0, "total_water_mm"] == pytest.approx(alone.summary["total_water_mm"])
    assert table.loc[0, "n_events"] == 2  # days 0 and 3 of 6
    assert (tmp_path / "fixed" / "schedule.csv").is_file()
    # A second run resumes from the finished checkpoints: same figures, nothing re-simulated.
    again, _ = compare_controllers(study, ("fixed", "mad"))
    pd.testing.assert_frame_equal(again.drop(columns="wall_s"), table.drop(columns="wall_s"))
    assert results["mad"].final_heads_m.shape == (study.scenario().grid.n,)


def test_a_study_shares_its_reduction_only_across_weights_and_horizon(config_path: Path,
                                                                       tmp_path: Path) -> None:
    study = SeasonStudy(load_config(config_path), tmp_path)
    with pytest.raises(InputError) as caught:
        study.run("other_soil", "mpc", {"soil.uniform": "clay_loam"})
    assert caught.value.column == "soil.uniform"


@pytest.mark.slow
def test_tradeoff_and_initial_states_on_the_coarse_field(config_path: Path,
                                                         tmp_path: Path) -> None:
    study = SeasonStudy(load_config(config_path), tmp_path, days=4, plots=False)
    table = tradeoff_study(study, [{"weights.water": 1.0}, {"weights.water": 0.1}])
    assert list(table["point"]) == ["mpc_0", "mpc_1", "fixed", "mad"]
    # cheaper water: larger events, no more of them (over 4 days the total may be smaller)
    per_event = table["total_water_mm"] / table["n_events"]
    assert per_event[1] >= per_event[0] - 1e-9
    assert table.loc[1, "n_events"] <= table.loc[0, "n_events"]
    plot_tradeoff(tmp_path / "tradeoff.png", table, "trade-off")
    states, results = initial_state_study(study, (-0.5, -3.2))
    assert list(states["initial_head_m"]) == [-0.5, -3.2]
    assert (states["hours_below_after_settling"] <= states["hours_below_lower_zone"]).all()
    days, heads = root_node_heads(study.scenario(), results[-3.2])
    assert heads[0] == pytest.approx(-3.2) and days.size == heads.size


def test_root_node_heads_picks_the_node_of_ring_and_sector(config_path: Path,
                                                           tmp_path: Path) -> None:
    study = SeasonStudy(load_config(config_path), tmp_path, plots=False)
    scenario = study.scenario()
    result = study.run("fixed", "fixed")
    _, heads = root_node_heads(scenario, result, ring=2, sector=5)
    column = list(scenario.root_nodes()).index(scenario.grid.index(scenario.root_layers[0], 2, 5))
    np.testing.assert_array_equal(heads, result.root_heads_m[:, column])
    path = plot_field_layer(tmp_path / "layer.png", scenario.grid, result.final_heads_m,
                            scenario.root_layers[0], "layer")
    assert path.stat().st_size > 0


def test_tables_in_markdown_and_between_markers() -> None:
    table = pd.DataFrame({"controller": ["mpc", "mad"], "n_events": [3, 4],
                          "total_water_mm": [10.04, 12.0], "water_in_season_mm": [9.04, 12.0],
                          "yield_deficiency": [0.0, 0.01], "transpiration_mm": [30.0, 40.0],
                          "potential_transpiration_mm": [40.0, 40.0],
                          "evaporation_mm": [5.0, 5.0], "rain_mm": [2.0, 2.0],
                          "drainage_mm": [0.0, 1.5], "storage_change_mm": [-23.96, -32.5],
                          "min_root_head_m": [-2.5, -3.0], "hours_below_lower_zone": [0.0, 2.0],
                          "solver_failures": [0, 0], "mass_balance_rel_error": [1e-10, 2e-10]})
    text = results_markdown({"1 (loam)": table})
    rows = text.strip().splitlines()
    assert len(rows) == 4
    assert rows[2].startswith("| 1 (loam) | optimiser | 3 | 10.0 | 0 | 75.0 | -2.50 |")
    assert rows[3].startswith("|  | MAD rule | 4 | 12.0 | 0.01 | 100.0 | -3.00 |")
    balance = water_balance_markdown({"1 (loam)": table}).strip().splitlines()
    assert balance[2] == ("| 1 (loam) | optimiser | 3 | 10.0 | 9.0 | 2.0 | 30.0 (75.0 %) | 5.0 "
                          "| 0.0 | -24.0 |")
    assert balance[3].startswith("|  | MAD rule | 4 | 12.0 | 12.0 | 2.0 | 40.0 (100.0 %) |")
    assert markdown_table(pd.DataFrame({"a": [1.5, np.nan]})) == "| a |\n|---|\n| 1.5 |\n|  |\n"
    page = "intro\n<!-- t:start -->\nold\n<!-- t:end -->\nrest\n"
    assert replace_marked(page, "t", "new\n") == page.replace("old", "new")
    with pytest.raises(InputError):
        replace_marked("no markers", "t", "x")
