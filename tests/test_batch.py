"""Many seasons on Dask: the same results as ``pyomo-irr season``, failures alone, reruns skip."""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

import dask
import pandas as pd
import pytest
from distributed import Client, LocalCluster

from pyomo_irr.batch import BATCH_SUMMARY_NAME, BLAS_THREAD_VARIABLES, local_cluster, run_batch
from pyomo_irr.cli import main

GRID = (2, 4, 4)


@pytest.fixture(scope="module")
def cluster() -> Iterator[LocalCluster]:
    """One in-process worker thread, reached over TCP on 127.0.0.1 (a cluster started apart
    from the command that uses it)."""
    with LocalCluster(processes=False, n_workers=1, threads_per_worker=1, host="127.0.0.1",
                      protocol="tcp://", dashboard_address=":0",
                      scheduler_kwargs={"dashboard": False}) as running:
        yield running


@pytest.fixture(scope="module")
def client(cluster: LocalCluster) -> Iterator[Client]:
    with Client(cluster) as connected:
        yield connected


@pytest.fixture(scope="module")
def configs(tmp_path_factory: pytest.TempPathFactory,
            write_scenario: Callable[..., Path]) -> list[Path]:
    """Two small fields (different seasons) and a config with a wrong type."""
    directory = tmp_path_factory.mktemp("configs")
    wet = write_scenario(directory, name="wet.toml", days=4, grid=GRID)
    dry = write_scenario(directory, name="dry.toml", days=3, grid=GRID,
                         extra_toml="[initial]\nhead_m = -3.0\n")
    bad = directory / "bad.toml"
    bad.write_text(wet.read_text().replace("nr = 2", 'nr = "two"'))
    return [wet, dry, bad]


def _season(config: Path, out: Path, baseline: str) -> dict[str, object]:
    assert main(["season", str(config), "--out", str(out), "--baseline", baseline, "-q"]) == 0
    summary: dict[str, object] = json.loads((out / "summary.json").read_text())
    return summary


def _same_as_season(row: pd.Series, summary: dict[str, object]) -> None:
    for key, value in summary.items():
        if key == "wall_s":
            continue
        if value is None:
            assert pd.isna(row[key]), key
        else:
            assert row[key] == value, key


@pytest.fixture(scope="module")
def mad_batch(tmp_path_factory: pytest.TempPathFactory, client: Client,
              configs: list[Path]) -> tuple[Path, pd.DataFrame]:
    """The three configs run once with the MAD baseline: the output folder and the table."""
    out = tmp_path_factory.mktemp("mad") / "batch"
    return out, run_batch(configs, out, client=client, baseline="mad", progress=False)


def test_batch_equals_season_and_a_bad_config_fails_alone(
        tmp_path: Path, configs: list[Path], mad_batch: tuple[Path, pd.DataFrame]) -> None:
    out, frame = mad_batch
    assert frame["name"].tolist() == ["wet", "dry", "bad"]
    assert frame["status"].tolist()[:2] == ["ok", "ok"]
    assert "bad.toml [field]" in frame["status"][2] and "'nr'" in frame["status"][2]
    written = pd.read_csv(out / BATCH_SUMMARY_NAME)
    assert written["name"].tolist() == ["wet", "dry", "bad"]
    assert written["n_events"].iloc[:2].tolist() == frame["n_events"].iloc[:2].tolist()
    for k, config in enumerate(configs[:2]):
        alone = tmp_path / f"season_{config.stem}"
        _same_as_season(frame.iloc[k], _season(config, alone, "mad"))
        for name in ("schedule.csv", "trajectory.csv", "prescription.csv",
                     "prescription.geojson"):
            assert (out / config.stem / name).read_bytes() == (alone / name).read_bytes(), name
    assert (frame["n_events"].iloc[:2] > 0).all()  # the seasons irrigate
    assert not (out / "bad").exists()


def test_rerun_skips_complete_tasks_and_reruns_a_changed_one(
        client: Client, configs: list[Path], mad_batch: tuple[Path, pd.DataFrame]) -> None:
    out, first = mad_batch
    stamp = (out / "wet" / "summary.json").stat().st_mtime_ns
    again = run_batch(configs, out, client=client, baseline="mad", progress=False)
    assert again["skipped"].tolist() == [True, True, False]
    assert again["wall_s"].iloc[:2].isna().all()
    assert (out / "wet" / "summary.json").stat().st_mtime_ns == stamp
    pd.testing.assert_frame_equal(again.drop(columns=["skipped", "wall_s"]),
                                  first.drop(columns=["skipped", "wall_s"]))
    # Another controller or a shorter season is not the completed run: run again.
    other = run_batch(configs[1:2], out, client=client, baseline="fixed", progress=False)
    shorter = run_batch(configs[1:2], out, client=client, baseline="mad", days=2,
                        progress=False)
    assert not other["skipped"].any() and not shorter["skipped"].any()
    assert shorter["status"][0] == "ok"


def test_years_move_the_season_and_a_year_outside_the_weather_fails_alone(
        tmp_path: Path, client: Client, configs: list[Path]) -> None:
    wet = configs[0]
    frame = run_batch([wet], tmp_path / "batch", client=client, baseline="fixed",
                      years=[2016, 2019], progress=False)
    assert frame["name"].tolist() == ["wet_2016", "wet_2019"]
    assert frame["year"].tolist() == [2016, 2019]
    assert frame["status"][0] == "ok"
    assert "not covered by the weather" in frame["status"][1]
    moved = wet.with_name("wet2016.toml")
    moved.write_text(wet.read_text().replace("2018-05-01", "2016-05-01"))
    _same_as_season(frame.iloc[0], _season(moved, tmp_path / "season", "fixed"))


def test_optimiser_years_need_climatology_and_the_forecast_in_the_record(
        tmp_path: Path, client: Client, write_scenario: Callable[..., Path]) -> None:
    """Checked before the reduction runs, so these fail at once."""
    early = write_scenario(tmp_path, name="early.toml", days=6, grid=GRID)
    late = write_scenario(tmp_path, name="late.toml", days=6, grid=GRID)
    late.write_text(late.read_text().replace("2018-05-01", "2018-12-24"))
    leap = write_scenario(tmp_path, name="leap.toml", days=6, grid=GRID)
    leap.write_text(leap.read_text().replace("2018-05-01", "2016-02-29"))
    first = run_batch([early], tmp_path / "a", client=client, years=[1982], progress=False)
    assert "climatology" in first["status"][0] and "full year" in first["status"][0]
    last = run_batch([late], tmp_path / "b", client=client, years=[2018], progress=False)
    assert "forecast reaches 2019-01-05" in last["status"][0]
    moved = run_batch([leap], tmp_path / "c", client=client, baseline="fixed", years=[2017],
                      progress=False)
    assert "29 February" in moved["status"][0] and "2017" in moved["status"][0]


def test_command_exit_codes_and_a_separate_scheduler(
        tmp_path: Path, cluster: LocalCluster, configs: list[Path],
        mad_batch: tuple[Path, pd.DataFrame], capsys: pytest.CaptureFixture[str]) -> None:
    address = cluster.scheduler_address
    assert address.startswith("tcp://127.0.0.1:")
    good = [str(c) for c in configs[:1]]
    out = tmp_path / "batch"
    assert main(["batch", *good, "--out", str(out), "--scheduler", address, "--baseline",
                 "fixed", "-q"]) == 0
    assert "1 of 1 seasons ok (0 skipped" in capsys.readouterr().out
    assert (out / "wet" / "prescription.geojson").is_file()
    assert main(["batch", *good, str(configs[2]), "--out", str(out), "--scheduler", address,
                 "--baseline", "fixed", "-q"]) == 1
    captured = capsys.readouterr()
    assert "1 of 2 seasons ok (1 skipped as complete)" in captured.out
    assert captured.err.startswith("bad: ") and "Traceback" not in captured.err
    assert len(pd.read_csv(out / BATCH_SUMMARY_NAME)) == 2
    twin = tmp_path / "other" / configs[0].name
    twin.parent.mkdir()
    twin.write_text(configs[0].read_text())
    for argv in (["batch", good[0], str(twin), "--out", str(tmp_path / "x")],
                 ["batch", good[0], "--out", str(tmp_path / "x"), "--years", "2018-2017"],
                 ["batch", good[0], "--out", str(tmp_path / "x"), "--workers", "0"],
                 ["batch", good[0], "--out", str(tmp_path / "x"), "--workers", "1",
                  "--scheduler", address],
                 ["batch", good[0], "--out", str(tmp_path / "x"), "--scheduler",
                  "tcp://127.0.0.1:1"]):
        with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
            assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "x" / BATCH_SUMMARY_NAME).exists()


@pytest.mark.slow
def test_local_cluster_workers_are_single_threaded_processes(
        tmp_path: Path, configs: list[Path]) -> None:
    with local_cluster(2) as running, Client(running) as connected:
        info = connected.scheduler_info()["workers"]
        assert len(info) == 2 and all(w["nthreads"] == 1 for w in info.values())
        env = connected.run(lambda: {k: os.environ.get(k) for k in BLAS_THREAD_VARIABLES})
        assert all(values == dict.fromkeys(BLAS_THREAD_VARIABLES, "1")
                   for values in env.values())
    assert main(["batch", *map(str, configs[:2]), "--out", str(tmp_path / "b"), "--workers",
                 "2", "--baseline", "mad", "-q"]) == 0


def test_two_local_clusters_at_once_do_not_compete_for_a_port() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with local_cluster(1) as first, local_cluster(1) as second:
            assert first.scheduler_address != second.scheduler_address
    assert not [w for w in caught if "already in use" in str(w.message)]
