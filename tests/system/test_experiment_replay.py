"""Experiments record the priors they used, and `--replay results.json` reproduces a run bit
for bit against them, even after the store has moved on."""

import json
from pathlib import Path

import numpy as np
import pytest

from actionpriors.cli import app
from actionpriors.client import PriorClient
from actionpriors.experiments.protocol import public_url
from actionpriors.learner import QLearnerConfig

from . import test_experiments

runner, run = test_experiments.runner, test_experiments.run
store_url = test_experiments.store_url  # a store process of this module's own


def results(folder: Path) -> dict:
    return json.loads((folder / "results.json").read_text())


def grow(store_url: str, recorded: dict) -> None:
    """Others keep writing to the domains the run used: one more contribution each."""
    with PriorClient(base_url=store_url) as client:
        for domain in {p["domain"] for p in recorded["priors"]}:
            n_actions = len(client.get_domain(domain).actions)
            keys = [p for p in client.snapshot(domain)["observations"]][:50]
            q = np.eye(n_actions)[np.arange(len(keys)) % n_actions]
            client.submit_q_function(domain, q, keys, weight=5.0, label="someone else")


@pytest.mark.parametrize("name", ["lattice", "lifelong", "noise-loo", "claims", "drift"])
def test_a_replay_reproduces_the_run_exactly_after_the_store_moved_on(
    name: str, store_url: str, tmp_path: Path
) -> None:
    first = tmp_path / "first"
    run(name, "--quick", "--store-url", store_url, "--keep", "--out", str(first), "--seed", "4")
    recorded = results(first)
    assert recorded["priors"], "every store prior is recorded"
    for prior in recorded["priors"]:
        assert prior["store"] == store_url and prior["domain"].endswith(recorded["run_id"])
        assert isinstance(prior["version"], int) and set(prior["filters"]) == {
            "exclude_tags",
            "excluded",
            "half_life",
            "half_life_used",
        }
    grow(store_url, recorded)

    output = run(name, "--replay", str(first / "results.json"))
    replayed = results(first / "replay")
    for key in ("summary", "curves", "priors", "run_id", "seed", "quick"):
        assert replayed[key] == recorded[key], key
    assert (first / "replay" / "summary.csv").read_text() == (first / "summary.csv").read_text()
    assert (first / "replay" / "curves.csv").read_text() == (first / "curves.csv").read_text()
    assert "early_return_mean" in output


def test_sizes_set_on_the_command_line_are_recorded_and_replayed(store_url: str, tmp_path: Path) -> None:
    run("lattice", "--quick", "--episodes", "25", "--repeats", "2", "--store-url", store_url, "--keep",
        "--out", str(tmp_path), "--seed", "7")  # fmt: skip
    recorded = results(tmp_path)
    assert recorded["sizes"] == {"train": 3, "tasks": 3, "repeats": 2, "episodes": 25}
    assert all(len(curve["mean"]) == 25 for curve in recorded["curves"].values())
    run("lattice", "--replay", str(tmp_path / "results.json"))
    replayed = results(tmp_path / "replay")
    for key in ("sizes", "summary", "curves", "priors"):
        assert replayed[key] == recorded[key], key
    both = runner.invoke(
        app, ["experiment", "lattice", "--replay", str(tmp_path / "results.json"), "--tasks", "2"]
    )
    assert both.exit_code == 2 and "sizes from the results.json" in both.output
    unknown = runner.invoke(
        app, ["experiment", "priors-map", "--quick", "--episodes", "5", "--store-url", store_url]
    )
    assert unknown.exit_code == 2 and "has no --episodes" in unknown.output


def domain_pseudocounts(store_url: str, recorded: dict) -> dict[str, list[float]]:
    with PriorClient(base_url=store_url) as client:
        return {p["domain"]: client.get_domain(p["domain"]).pseudocount for p in recorded["priors"]}


def test_the_paper_prior_is_created_recorded_and_replayed(store_url: str, tmp_path: Path) -> None:
    """--pseudocount-per-action 1 (the paper's alpha0) against the default total of 1."""
    paper, default = tmp_path / "paper", tmp_path / "default"
    run("lattice", "--quick", "--prior-use", "explore", "--pseudocount-per-action", "1",
        "--store-url", store_url, "--keep", "--out", str(paper), "--seed", "8")  # fmt: skip
    run("lattice", "--quick", "--store-url", store_url, "--keep", "--out", str(default), "--seed", "8")
    recorded = results(paper)
    assert (recorded["prior_use"], recorded["pseudocount_per_action"]) == ("explore", 1.0)
    assert set(map(tuple, domain_pseudocounts(store_url, recorded).values())) == {(1.0,) * 4}
    assert (results(default)["prior_use"], results(default)["pseudocount_per_action"]) == (
        QLearnerConfig().prior_use,
        None,
    )
    assert set(map(tuple, domain_pseudocounts(store_url, results(default)).values())) == {(0.25,) * 4}

    run("lattice", "--replay", str(paper / "results.json"))
    replayed = results(paper / "replay")
    for key in ("prior_use", "pseudocount_per_action", "summary", "priors"):
        assert replayed[key] == recorded[key], key
    for bad in ("0", "-1"):
        refused = runner.invoke(app, ["experiment", "lattice", "--quick", "--pseudocount-per-action", bad])
        assert refused.exit_code == 2 and "must be positive" in refused.output


def test_experiments_that_set_their_own_prior_refuse_the_prior_options() -> None:
    """claims compares every prior use and both pseudocounts; priors-map has no learner."""
    for argv in (["claims", "--prior-use", "explore"], ["claims", "--pseudocount-per-action", "1"],
                 ["priors-map", "--prior-use", "explore"]):  # fmt: skip
        refused = runner.invoke(app, ["experiment", *argv, "--quick"])
        assert refused.exit_code == 2 and f"does not take {argv[1]}" in refused.output


def test_the_lifelong_run_pins_the_version_after_each_count_of_tasks(store_url: str, tmp_path: Path) -> None:
    run("lifelong", "--quick", "--store-url", store_url, "--out", str(tmp_path), "--seed", "2")
    recorded = results(tmp_path)
    for rule, records in recorded["sequence"].items():
        pins = [p["version"] for p in recorded["priors"] if p["domain"] == recorded["domains"][rule]]
        rows = [r for r in recorded["summary"] if r["rule"] == rule]
        assert pins[0] == 0 and pins == [r["version"] for r in rows]
        # After k tasks the prior is the one task k+1 explored with.
        assert pins[1:-1] == [t["prior_version"] for t in records[1 : len(pins) - 1]]


def test_leave_one_out_excludes_exactly_the_task_learned(store_url: str, tmp_path: Path) -> None:
    run("noise-loo", "--quick", "--store-url", store_url, "--keep", "--out", str(tmp_path), "--seed", "1")
    recorded = results(tmp_path)
    with PriorClient(base_url=store_url) as client:
        domain = recorded["domains"]["occ8"]
        by_task = {c.tags["task"]: c.id for c in client.iter_contributions(domain)}
    left_out = [p for p in recorded["priors"] if p["filters"]["exclude_tags"]]
    assert [p["filters"]["exclude_tags"] for p in left_out] == [[f"task:{i}"] for i in range(len(by_task))]
    assert [p["filters"]["excluded"] for p in left_out] == [[by_task[str(i)]] for i in range(len(by_task))]
    methods = [row["method"] for row in recorded["summary"]]
    assert methods == [
        "Q-learning",
        "eps-QPAP, the other N-1 (leave-one-out)",
        "eps-QPAP, all N tasks (in-sample)",
    ]


def test_a_replay_of_another_experiment_or_a_gone_store_is_refused(store_url: str, tmp_path: Path) -> None:
    run("lattice", "--quick", "--store-url", store_url, "--out", str(tmp_path), "--seed", "6")
    wrong = runner.invoke(app, ["experiment", "noise", "--replay", str(tmp_path / "results.json")])
    assert wrong.exit_code == 2 and "not the results.json" in wrong.output
    recorded = results(tmp_path)
    for prior in recorded["priors"]:
        prior["store"] = "http://127.0.0.1:9"  # nothing listens there
    (tmp_path / "gone.json").write_text(json.dumps(recorded))
    gone = runner.invoke(app, ["experiment", "lattice", "--replay", str(tmp_path / "gone.json")])
    assert gone.exit_code == 2 and "does not answer" in gone.output


def test_results_never_carry_credentials() -> None:
    assert (
        public_url("https://user:secret@store.example:8443/base?token=x#f")
        == "https://store.example:8443/base"
    )
    assert public_url("http://127.0.0.1:8000") == "http://127.0.0.1:8000"
