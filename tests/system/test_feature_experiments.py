"""The `features` and `backoff` experiments' --quick runs through the CLI, on an embedded store."""

import csv
import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from actionpriors.cli import app
from actionpriors.envs.grid import GridWorld
from actionpriors.experiments.backoff import Occupancy24Encoder

runner = CliRunner()


def run(*args: str) -> str:
    result = runner.invoke(app, ["experiment", *args])
    assert result.exit_code == 0, result.output
    return result.stdout


def test_features_ranks_the_cells_the_moves_enter_first_on_the_lattice(tmp_path: Path) -> None:
    output = run("features", "--quick", "--out", str(tmp_path), "--seed", "0")
    rows = json.loads((tmp_path / "results.json").read_text())["summary"]
    assert [(r["world"], r["encoder"]) for r in rows] == [
        ("lattice", "occ8.v1"),
        ("open noise", "occ8.v1"),
        ("Crossing S9N2", "mgview3.v1"),
        ("Crossing S9N2", "mgview5.v1"),
    ]
    lattice = rows[0]
    assert set(lattice["ranking"][:4]) == {"N", "E", "S", "W"}  # N/S/E/W moves enter these cells
    assert all(abs(lattice["importance"][d]) < 1e-9 for d in ("NE", "SE", "SW", "NW"))  # the pillars' fixed
    assert [len(r["ranking"]) for r in rows] == [8, 8, 9, 25]
    assert "ranking (importance, bits)" in output.splitlines()[0] and "ahead1" in output


def test_backoff_compares_each_view_with_and_without_back_off(tmp_path: Path) -> None:
    output = run("backoff", "--quick", "--out", str(tmp_path), "--seed", "1")
    rows = list(csv.DictReader((tmp_path / "summary.csv").read_text().splitlines()))
    methods = {(r["world"], r["method"]) for r in rows}
    for world, small, rich in (("Crossing S9N2", "3x3 view", "5x5 view"), ("open noise", "occ8", "occ24")):
        for method in ("Q-learning", small, f"{small} + back-off", rich, f"{rich} + back-off"):
            assert (world, method) in methods
    by_method = {(r["world"], r["method"]): r for r in rows}
    for world, rich in (("Crossing S9N2", "5x5 view"), ("open noise", "occ24")):
        plain, backed = by_method[(world, rich)], by_method[(world, f"{rich} + back-off")]
        assert float(plain["backed_off"]) == 0 < float(backed["backed_off"])  # unseen keys backed off
        assert float(backed["exact"]) + float(backed["backed_off"]) > float(plain["exact"])
    assert (tmp_path / "early_success.png").stat().st_size > 0
    assert "backoff_gain" in output.splitlines()[0]


def test_occ24_reads_the_5x5_cells_around_the_agent() -> None:
    # . # . .
    # . . . #
    # # . . .
    env = GridWorld(np.array([[0, 1, 0, 0], [0, 0, 0, 1], [1, 0, 0, 0]], dtype=bool), goal=11)
    encoder = Occupancy24Encoder(env.blocked)
    keys = encoder.keys(env.all_observations())
    # Cell (1, 1): rows -2..2 of columns -1..3, outside blocked, the agent's own left out.
    assert keys[5] == "occ24.v1:" + "11111" + "10100" + "1001" + "11000" + "11111"
    assert encoder.features.parse(keys[5]) is not None
    assert encoder.features.names[6:9] == ["NW", "N", "NE"]
