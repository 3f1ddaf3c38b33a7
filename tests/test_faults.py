"""Faults during a season: interrupts, a killed process, a full disk, foreign checkpoints.

Each runs the command line on a 24-node field with the MAD baseline (the optimiser is not the
point here), so a season takes a few seconds.
"""

from __future__ import annotations

import errno
import json
import os
import pickle
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pyomo_irr.cli import main
from pyomo_irr.closedloop import CHECKPOINT_NAME, MadController
from pyomo_irr.errors import SolverError
from pyomo_irr.io import read_data_bundle, write_data_bundle

SEASON_DAYS = 12
#: MAD at 30 % checked twice a day: the first irrigation comes after day 3.
MAD = "[baseline]\nmad_fraction = 0.3\nmad_check_h = 12.0\n"
COMPARED = ("schedule.csv", "trajectory.csv", "horizons.csv", "duals.csv")


@pytest.fixture(scope="session")
def config(write_scenario: Callable[..., Path]) -> Callable[..., Path]:
    """``config(root, days=12)``: the 24-node field's config file in ``root``."""
    def write(root: Path, days: int = SEASON_DAYS) -> Path:
        return write_scenario(root, name="tiny.toml", days=days, grid=(2, 4, 3), extra_toml=MAD)

    return write


def season(cfg: Path, out: Path, *extra: str) -> list[str]:
    return ["season", str(cfg), "--out", str(out), "--baseline", "mad", "-q", *extra]


def outputs(out: Path) -> dict[str, bytes | dict[str, object]]:
    """The season's files that a resumed run must reproduce (summary without its wall time)."""
    files: dict[str, bytes | dict[str, object]] = {name: (out / name).read_bytes()
                                                   for name in COMPARED}
    summary = json.loads((out / "summary.json").read_text())
    summary.pop("wall_s")
    files["summary.json"] = summary
    return files


def files_of(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory, config: Callable[..., Path]
              ) -> dict[str, bytes | dict[str, object]]:
    """The outputs of an uninterrupted season."""
    root = tmp_path_factory.mktemp("reference")
    assert main(season(config(root), root / "out")) == 0
    return outputs(root / "out")


def one_line(capsys: pytest.CaptureFixture[str]) -> str:
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    assert "Traceback" not in lines[0]
    return lines[0]


def test_sigint_exits_130_keeps_the_last_checkpoint_and_resume_matches(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        reference: dict[str, bytes | dict[str, object]], config: Callable[..., Path]) -> None:
    out = tmp_path / "out"
    decide = MadController.decide
    seen: dict[str, bytes] = {}

    def interrupted(self: MadController, t_s: float, heads_m: np.ndarray) -> object:
        if t_s >= 3 * 86400.0 and not seen:
            seen["checkpoint"] = (out / CHECKPOINT_NAME).read_bytes()
            signal.raise_signal(signal.SIGINT)  # Ctrl-C while the controller decides
        return decide(self, t_s, heads_m)

    monkeypatch.setattr(MadController, "decide", interrupted)
    capsys.readouterr()
    assert main(season(config(tmp_path), out)) == 130
    line = one_line(capsys)
    assert "interrupted" in line and str(out / CHECKPOINT_NAME) in line and "--resume" in line
    assert (out / CHECKPOINT_NAME).read_bytes() == seen["checkpoint"]
    meta, _ = read_data_bundle(out / CHECKPOINT_NAME)
    assert 0 < meta["state"]["t_s"] < SEASON_DAYS * 86400.0
    assert not (out / "summary.json").exists()
    assert not list(out.glob(".*.tmp"))

    monkeypatch.setattr(MadController, "decide", decide)
    assert main(season(config(tmp_path), out, "--resume")) == 0
    assert outputs(out) == reference


def test_sigint_before_the_first_checkpoint_says_so(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch, config: Callable[..., Path]) -> None:
    def interrupted(self: MadController, t_s: float, heads_m: np.ndarray) -> object:
        raise KeyboardInterrupt

    monkeypatch.setattr(MadController, "decide", interrupted)
    capsys.readouterr()
    assert main(season(config(tmp_path), tmp_path / "out")) == 130
    assert one_line(capsys) == "pyomo-irr: interrupted; no checkpoint written yet"


def start_season(cfg: Path, out: Path) -> subprocess.Popen[bytes]:
    """``pyomo-irr season`` in a process of its own, returned once it wrote a checkpoint."""
    process = subprocess.Popen([sys.executable, "-m", "pyomo_irr.cli", *season(cfg, out)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120.0
    while not (out / CHECKPOINT_NAME).exists():
        assert process.poll() is None, "the season ended before a checkpoint was seen"
        assert time.monotonic() < deadline
        time.sleep(0.02)
    return process


def test_sigint_to_a_running_process_exits_130_with_one_line(
        tmp_path: Path, config: Callable[..., Path]) -> None:
    out = tmp_path / "out"
    process = start_season(config(tmp_path), out)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130
    assert err.decode().splitlines() == [
        f"pyomo-irr: interrupted; the last checkpoint is kept in {out / CHECKPOINT_NAME}: "
        "continue with --resume"]
    meta, _ = read_data_bundle(out / CHECKPOINT_NAME)
    assert 0 < meta["state"]["t_s"] < SEASON_DAYS * 86400.0


@pytest.mark.slow
def test_sigkill_mid_season_then_resume_matches_an_uninterrupted_run(
        tmp_path: Path, reference: dict[str, bytes | dict[str, object]],
        config: Callable[..., Path]) -> None:
    out = tmp_path / "out"
    process = start_season(config(tmp_path), out)
    process.kill()
    assert process.wait() == -signal.SIGKILL
    assert not (out / "summary.json").exists(), "the season finished before the kill"
    for stale in out.glob(f".{CHECKPOINT_NAME}.*.tmp"):  # a write cut short by the kill
        stale.unlink()
    assert main(season(config(tmp_path), out, "--resume")) == 0
    assert outputs(out) == reference


def test_full_disk_exits_2_with_one_line_and_leaves_earlier_files_intact(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        config: Callable[..., Path]) -> None:
    out = tmp_path / "out"
    assert main(season(config(tmp_path), out, "--max-horizons", "3")) == 0
    before = files_of(tmp_path)

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    capsys.readouterr()
    assert main(season(config(tmp_path), out)) == 2
    line = one_line(capsys)
    assert line == f"pyomo-irr: error: {out / CHECKPOINT_NAME}: No space left on device"
    assert files_of(tmp_path) == before  # no temporary file left, nothing half written


def test_solver_error_exits_3_with_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        config: Callable[..., Path]) -> None:
    def failing(self: MadController, t_s: float, heads_m: np.ndarray) -> object:
        raise SolverError("integration failed at day 0.5: step size below 1e-6 s")

    monkeypatch.setattr(MadController, "decide", failing)
    capsys.readouterr()
    assert main(season(config(tmp_path), tmp_path / "out")) == 3
    assert one_line(capsys) == ("pyomo-irr: solver failed: integration failed at day 0.5: step "
                                "size below 1e-6 s")


class _Planted:
    """Unpickling this creates the file ``marker``: proof that a checkpoint's code ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[object, ...]]:
        return (Path.touch, (self.marker,))


def test_old_pickled_checkpoint_is_refused_unread(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], config: Callable[..., Path]) -> None:
    out, marker = tmp_path / "out", tmp_path / "code_ran"
    out.mkdir()
    (out / "checkpoint.pkl").write_bytes(pickle.dumps(_Planted(marker)))
    capsys.readouterr()
    assert main(season(config(tmp_path), out, "--resume")) == 2
    line = one_line(capsys)
    assert "checkpoint.pkl" in line and "old checkpoint format" in line
    assert "without --resume" in line
    assert not marker.exists()


def test_checkpoint_holding_a_pickled_array_is_refused_unread(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], config: Callable[..., Path]) -> None:
    out, marker = tmp_path / "out", tmp_path / "code_ran"
    out.mkdir()
    with open(out / CHECKPOINT_NAME, "wb") as handle:
        np.savez(handle, state=np.array([_Planted(marker)], dtype=object))
    capsys.readouterr()
    assert main(season(config(tmp_path), out, "--resume")) == 2
    line = one_line(capsys)
    assert CHECKPOINT_NAME in line and "without pickled objects" in line
    assert not marker.exists()


@pytest.fixture(scope="module")
def two_horizons(tmp_path_factory: pytest.TempPathFactory, config: Callable[..., Path]
                 ) -> tuple[Path, Path]:
    """The config file and the checkpoint of a season stopped after two horizons."""
    root = tmp_path_factory.mktemp("two_horizons")
    out = root / "out"
    assert main(season(config(root), out, "--max-horizons", "2")) == 0
    return root / "tiny.toml", out / CHECKPOINT_NAME


@pytest.mark.parametrize("damage, text", [
    ("truncated", "not a data file"),
    ("other format", "checkpoint format 1"),
    ("other controller", "of controller 'fixed', not 'mad'"),
    ("missing arrays", "damaged checkpoint"),
])
def test_foreign_or_damaged_checkpoint_is_an_input_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], damage: str, text: str,
        two_horizons: tuple[Path, Path]) -> None:
    cfg, checkpoint = two_horizons
    out = tmp_path / "out"
    out.mkdir()
    path = out / CHECKPOINT_NAME
    path.write_bytes(checkpoint.read_bytes())
    meta, arrays = read_data_bundle(path)
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[:100])
    elif damage == "other format":
        write_data_bundle(path, {**meta, "format": 1}, arrays)
    elif damage == "other controller":
        write_data_bundle(path, {**meta, "controller": "fixed"}, arrays)
    else:
        write_data_bundle(path, meta, {k: v for k, v in arrays.items() if k != "heads_m"})
    capsys.readouterr()
    assert main(season(cfg, out, "--resume")) == 2
    line = one_line(capsys)
    assert str(path) in line and text in line


@pytest.mark.slow
def test_ctrl_c_inside_an_optimiser_solve_exits_130_and_resume_matches(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch, config: Callable[..., Path]) -> None:
    """SIGINT while IPOPT runs (from a timer thread) stops the season instead of counting as
    a failed solve; the resumed season equals an uninterrupted one."""
    import threading

    from pyomo_irr.scheduler import HorizonScheduler

    cfg = config(tmp_path, days=7)
    assert main(["season", str(cfg), "--out", str(tmp_path / "whole"), "-q"]) == 0
    solve = HorizonScheduler.solve
    calls: list[float] = []

    def interrupted_second_solve(self: HorizonScheduler, *args: Any, **kwargs: Any) -> object:
        calls.append(time.monotonic())
        if len(calls) == 2:
            threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT)).start()
        return solve(self, *args, **kwargs)

    monkeypatch.setattr(HorizonScheduler, "solve", interrupted_second_solve)
    out = tmp_path / "parts"
    capsys.readouterr()
    assert main(["season", str(cfg), "--out", str(out), "-q"]) == 130
    assert "the last checkpoint is kept" in one_line(capsys)
    meta, _ = read_data_bundle(out / CHECKPOINT_NAME)
    assert meta["state"]["horizon"] == 1 and meta["state"]["solver_failures"] == 0
    monkeypatch.setattr(HorizonScheduler, "solve", solve)
    assert main(["season", str(cfg), "--out", str(out), "-q", "--resume"]) == 0
    for name in ("schedule.csv", "trajectory.csv"):
        assert (out / name).read_bytes() == (tmp_path / "whole" / name).read_bytes(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["solver_failures"] == 0
