"""Each experiment's --quick run through the CLI, against a real store process."""

import csv
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.figure import Figure
from typer.testing import CliRunner

from actionpriors.cli import app
from actionpriors.embedded import embedded_store
from actionpriors.envs.grid import GridWorld
from actionpriors.experiments import EXPERIMENTS, plots
from actionpriors.experiments.protocol import (
    PRIOR_USE,
    THRESHOLD,
    WINDOW,
    episodes_to_threshold,
    optimal_return,
)
from actionpriors.prior_use import PRIOR_USES, SHAPING_USES

runner = CliRunner()


@pytest.fixture(scope="module")
def store_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    with embedded_store(tmp_path_factory.mktemp("store")) as url:
        yield url


def run(*args: str) -> str:
    result = runner.invoke(app, ["experiment", *args])
    assert result.exit_code == 0, result.output
    return result.stdout


@pytest.fixture
def figures(monkeypatch: pytest.MonkeyPatch) -> dict[str, Figure]:
    """Every figure a run saves, by file name, as matplotlib objects (saved as well)."""
    drawn: dict[str, Figure] = {}
    save = plots._save

    def keep(fig: Figure, path: Path) -> Path:
        drawn[path.name] = fig
        fig.canvas.draw()  # lay the text out, so its extents are what the PNG shows
        return save(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    return drawn


def overlapping(texts: list[Any]) -> list[tuple[str, str]]:
    boxes = [(t.get_text(), t.get_window_extent()) for t in texts if t.get_visible() and t.get_text()]
    return [(a, b) for i, (a, box) in enumerate(boxes) for b, other in boxes[i + 1 :] if box.overlaps(other)]


def assert_readable(name: str, fig: Figure, prior_use: str | None, sizes: dict[str, Any]) -> None:
    """What a reader of the PNG needs: a title with the run's prior use, sizes and "quick run",
    labelled axes, error bars that say what they are, a legend with one entry per distinct
    curve, tick labels apart, and a y axis that says where it cuts a curve off."""
    ax = fig.axes[0]
    note = ax.get_title()
    assert fig.get_suptitle() and "quick run" in note, (name, note)
    assert all(size.replace("_", " ") in note for size in sizes), (name, note, sizes)
    assert prior_use is None or f"prior use: {prior_use}" in note, (name, note)
    for texts in (ax.get_xticklabels(), ax.texts):
        assert not overlapping(texts), (name, overlapping(texts))
    if name == "priors_map.png":
        assert any("prior mean" in t.get_text() for t in ax.get_legend().get_texts())
        return
    assert "sd" in ax.get_ylabel() or "interval" in ax.get_ylabel(), (name, ax.get_ylabel())
    labels = [t.get_text() for t in ax.get_legend().get_texts()] if ax.get_legend() else []
    assert len(labels) == len(set(labels)), (name, labels)
    curves = [line.get_ydata() for line in ax.get_lines() if not line.get_label().startswith("_")]
    assert not curves or ax.get_xlabel(), name  # bars name their x by their tick labels
    assert not any(np.array_equal(a, b) for i, a in enumerate(curves) for b in curves[i + 1 :]), name
    if curves and min(float(np.min(c)) for c in curves) < ax.get_ylim()[0]:
        assert "y axis cut at" in ax.get_xlabel(), (name, ax.get_xlabel())


@pytest.mark.parametrize("name", ["lattice", "noise", "lifelong", "actions", "claims", "drift"])
def test_quick_run_writes_csv_json_png_and_prints_a_table(
    name: str, store_url: str, tmp_path: Path, figures: dict[str, Figure]
) -> None:
    output = run(name, "--quick", "--store-url", store_url, "--out", str(tmp_path), "--seed", "3")
    assert {p.name for p in tmp_path.glob("*.png")} == set(figures)
    sizes = json.loads((tmp_path / "results.json").read_text())["sizes"]
    for file, fig in figures.items():
        assert_readable(file, fig, None if name == "claims" else PRIOR_USE, sizes)  # claims runs every use

    rows = list(csv.DictReader((tmp_path / "summary.csv").read_text().splitlines()))
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["experiment"] == name and results["quick"] is True
    assert results["summary"] and len(rows) == len(results["summary"])
    assert list(tmp_path.glob("*.png"))
    assert "early_return_mean" in output.splitlines()[0], output
    assert "eps-QPAP" in output or "learned Q" in output or "no decay" in output
    assert len((tmp_path / "curves.csv").read_text().splitlines()) > 1


def test_priors_map_runs_on_an_embedded_store_by_default(tmp_path: Path, figures: dict[str, Figure]) -> None:
    output = run("priors-map", "--quick", "--out", str(tmp_path))
    sizes = json.loads((tmp_path / "results.json").read_text())["sizes"]
    assert_readable("priors_map.png", figures["priors_map.png"], None, sizes)  # no learner: no prior use

    results = json.loads((tmp_path / "results.json").read_text())
    assert results["domain_version"] == 8  # one contribution per training maze
    shown = results["summary"][0]
    assert shown["kept"] < 1.0 and shown["kept_open"] > shown["open"], "the prior should prefer open moves"
    assert (tmp_path / "priors_map.png").stat().st_size > 0
    assert "kept" in output


def test_the_same_seed_gives_the_same_results(store_url: str, tmp_path: Path) -> None:
    for out in ("a", "b"):
        run("lattice", "--quick", "--store-url", store_url, "--out", str(tmp_path / out), "--seed", "5")
    assert (tmp_path / "a" / "summary.csv").read_text() == (tmp_path / "b" / "summary.csv").read_text()


def test_list_names_every_experiment_and_unknown_names_fail() -> None:
    output = run("list")
    assert all(name in output for name in EXPERIMENTS)
    result = runner.invoke(app, ["experiment", "nope"])
    assert result.exit_code == 2


def test_episodes_to_threshold_uses_a_trailing_mean() -> None:
    target = 100.0
    returns = np.concatenate([np.full(30, -100.0), np.full(30, 100.0)])
    # The trailing mean first reaches 90 once 19 of the last 20 episodes are at 100.
    assert episodes_to_threshold(returns, target) == 30 + WINDOW - 1
    assert episodes_to_threshold(np.full(10, THRESHOLD * target), target) == 1
    assert episodes_to_threshold(np.full(10, 0.0), target) is None


def test_optimal_return_averages_the_optimal_path_over_start_cells() -> None:
    env = GridWorld(np.zeros((1, 4), dtype=bool), goal=3)
    # From cell 2: +100; from 1: -1 + 100; from 0: -2 + 100.
    assert optimal_return(env) == pytest.approx((100 + 99 + 98) / 3)


def test_claims_quick_run_reports_every_mode_with_paired_statistics_and_costs(
    store_url: str, tmp_path: Path
) -> None:
    run("claims", "--quick", "--store-url", store_url, "--out", str(tmp_path), "--seed", "1")

    rows = json.loads((tmp_path / "results.json").read_text())["summary"]
    by = {(r["world"], r["actions"], r["method"]): r for r in rows}
    for world in ("lattice", "open noise", "lattice noise"):
        for use in PRIOR_USES:
            assert (world, 4, f"eps-QPAP {use}") in by and (world, 4, f"eps-QSAP {use}") in by
    assert ("open noise", 8, "eps-QPAP optimism, alpha0 1/action") in by
    for row in rows:
        assert row["ratio_low"] <= row["ratio_to_90"] <= row["ratio_high"]
        assert 0.0 <= row["cut_off_tasks"] <= 1.0 and 0.0 <= row["optimal_excluded"] <= 1.0
        if not row["method"].endswith(tuple(SHAPING_USES)) and "alpha0" not in row["method"]:
            assert row["cut_off_tasks"] == row["optimal_excluded"] == 0.0  # nothing excluded
    base = by[("lattice", 4, "Q-learning")]
    assert base["early_gain"] == 0.0 and base["ratio_to_90"] == 1.0
    assert {p.name for p in tmp_path.glob("*.png")} >= {"ratio_to_90.png", "curves_lattice.png"}
    scaling = list(csv.DictReader((tmp_path / "scaling.csv").read_text().splitlines()))
    assert {r["actions"] for r in scaling} == {"4", "8"}


def test_transfer_quick_run_compares_every_mode_on_every_world(store_url: str, tmp_path: Path) -> None:
    output = run("transfer", "--quick", "--store-url", store_url, "--out", str(tmp_path), "--seed", "2")

    results = json.loads((tmp_path / "results.json").read_text())
    rows = results["summary"]
    assert len(list(csv.DictReader((tmp_path / "summary.csv").read_text().splitlines()))) == len(rows)
    worlds = {r["world"] for r in rows}
    assert {"FrozenLake 8x8", "FrozenLake 4x4 slippery", "MiniGrid DoorKey 6x6", "Taxi, new pairs"} <= worlds
    for world in worlds:
        methods = [r["method"] for r in rows if r["world"] == world]
        assert methods == ["Q-learning", *PRIOR_USES]
    for row in rows:
        assert 0.0 <= row["early_success"] <= 1.0 and 0.0 <= row["reached"] <= 1.0
        assert row["to_90_ratio_low"] <= row["to_90_ratio"] <= row["to_90_ratio_high"]
        if row["method"] == "Q-learning":
            assert row["early_gain"] == 0.0 and row["to_90_ratio"] == 1.0
    assert {p.name for p in tmp_path.glob("*.png")} == {"early_success.png", "episodes_to_90.png"}
    assert len(results["priors"]) == len(worlds)  # one pinned prior per world, for --replay
    assert "guided" in output


def test_drift_quick_run_reads_one_ledger_with_each_half_life_and_the_stale_prior_hurts(
    store_url: str, tmp_path: Path
) -> None:
    run("drift", "--quick", "--store-url", store_url, "--out", str(tmp_path), "--seed", "3")

    results = json.loads((tmp_path / "results.json").read_text())
    sizes, rows = results["sizes"], results["summary"]
    by = {(r["phase"], r["turned_tasks"], r["method"]): r for r in rows}
    longest_first = [f"half-life {h}" for h in sorted(sizes["half_lives"], reverse=True)]
    arms = ["no decay", *longest_first, "empty store", "new store at the change"]
    before = {("before", 0, arm) for arm in arms[:-1]}  # nothing to start anew before the change
    assert set(by) == before | {("after", k, arm) for k in sizes["after"] for arm in arms}
    # Before the change the prior helps; right after it, it is worse than no prior at all.
    assert (
        by[("before", 0, "no decay")]["early_return_mean"]
        > by[("before", 0, "empty store")]["early_return_mean"]
    )
    assert (
        by[("after", 0, "no decay")]["early_return_mean"]
        < by[("after", 0, "empty store")]["early_return_mean"]
    )
    # The shorter the half-life, the more of the counts' weight the turned tasks carry.
    for k in sizes["after"][1:]:
        shares = [by[("after", k, arm)]["turned_share"] for arm in arms[:-2]]
        assert shares == sorted(shares) and len(set(shares)) == len(shares), (k, shares)
        assert by[("after", k, "new store at the change")]["turned_share"] == 1.0
    for row in rows:  # paired against no decay at the same checkpoint
        assert row["ratio_low"] <= row["ratio_to_90"] <= row["ratio_high"]
        if row["method"] == "no decay":
            assert row["early_gain"] == 0.0 and row["ratio_to_90"] == 1.0
    decayed = [p for p in results["priors"] if p["filters"]["half_life"] is not None]
    assert decayed and all(p["filters"]["half_life_used"] == p["filters"]["half_life"] for p in decayed)
    assert {p["filters"]["half_life"] for p in decayed} == set(sizes["half_lives"])
    assert results["versions_per_task"] == 1.0  # so a half-life in versions is one in tasks
