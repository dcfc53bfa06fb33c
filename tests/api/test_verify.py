"""`verify`: the counts table equals the sum of the live contributions, and tampering shows."""

import pytest
from sqlalchemy import text
from typer.testing import CliRunner

from priorstore.ops.cli import app as cli
from priorstore.ops.verify import check_all, check_domain

ACTIONS = ["N", "S", "E", "W"]


def post(client, path: str, body: dict) -> dict:
    response = client.post(path, json=body)
    assert response.status_code == 201, response.text
    return response.json()


@pytest.fixture
def busy(client):
    """Two domains after a mix of Q-functions, trajectories, ties, weights and retractions."""
    post(client, "/v1/domains", {"name": "grid", "actions": ACTIONS})
    post(client, "/v1/domains", {"name": "maze", "actions": ["a", "b", "c"], "tie_policy": "all"})
    grid_q = "/v1/domains/grid/q-functions"
    kept = post(
        client, grid_q, {"observations": ["x", "y", "x"], "q": [[1, 1, 1, 0], [0, 2, 0, 0], [5, 0, 0, 0]]}
    )
    gone = post(
        client, grid_q, {"observations": ["x", "z"], "q": [[0, 0, 0, 1], [1, 1, 0, 0]], "weight": 0.3}
    )
    post(
        client,
        "/v1/domains/grid/trajectories",
        {
            "trajectories": [
                [{"obs": "x", "action": "N"}, {"obs": "w", "action": 3}, {"obs": "end", "action": None}]
            ]
        },
    )
    post(
        client,
        grid_q,
        {"keys": ["z", "x"], "obs_index": [0, 0, 1], "q": [[0, 0, 3, 3], [0, 0, 3, 3], [1, 0, 0, 0]]},
    )
    maze = post(
        client, "/v1/domains/maze/q-functions", {"observations": ["p", "q"], "q": [[1, 1, 0], [0, 0, 1]]}
    )
    post(
        client,
        "/v1/domains/maze/trajectories",
        {
            "trajectories": [[{"obs": "p", "action": "c"}, {"obs": "p", "action": "c"}]],
            "mode": "visits",
            "weight": 0.1,
        },
    )
    for domain, contribution in (("grid", gone), ("maze", maze)):
        assert client.delete(f"/v1/domains/{domain}/contributions/{contribution['id']}").status_code == 200
    assert kept["id"] < gone["id"]
    return client


def test_the_counts_match_the_ledger_after_writes_and_retractions(busy, engine):
    checks = check_all(engine)
    assert [c.domain for c in checks] == ["grid", "maze"]
    assert all(c.ok and c.mismatches == [] for c in checks), checks
    grid = check_domain(engine, "grid")
    assert grid.ok
    assert grid.n_observations == busy.get("/v1/domains/grid").json()["n_observations"] == 4  # x y z w


def test_an_empty_store_and_an_empty_domain_verify(client, engine, database_url):
    assert check_all(engine) == []
    said = CliRunner().invoke(cli, ["verify", "--database-url", database_url])
    assert said.exit_code == 0 and said.stdout == "no domains: nothing to verify\n"  # not silence
    post(client, "/v1/domains", {"name": "grid", "actions": ACTIONS})
    contribution = post(client, "/v1/domains/grid/q-functions", {"observations": ["x"], "q": [[1, 0, 0, 0]]})
    client.delete(f"/v1/domains/grid/contributions/{contribution['id']}")
    [check] = check_all(engine)
    assert check.ok and check.n_observations == 0


@pytest.mark.parametrize(
    ("tamper", "problem"),
    [
        pytest.param(
            "UPDATE counts SET count = count + 1 WHERE obs_key = 'x' AND action = 0",
            "counts of 'x' differ",
            id="changed-count",
        ),
        pytest.param(
            "DELETE FROM counts WHERE obs_key = 'y'",
            "missing ['y']",
            id="deleted-row",
        ),
        pytest.param(
            "INSERT INTO counts (domain_id, obs_key, action, count) "
            "SELECT id, 'ghost', 1, 2.0 FROM domains WHERE name = 'grid'",
            "unexpected ['ghost']",
            id="extra-row",
        ),
    ],
)
def test_tampered_counts_are_reported(busy, engine, tamper, problem):
    with engine.begin() as conn:
        conn.execute(text(tamper))
    grid = check_domain(engine, "grid")
    assert not grid.ok
    assert any(problem in m for m in grid.mismatches), grid.mismatches
    assert check_domain(engine, "maze").ok  # the other domain is untouched


def test_cli_verify_exits_0_when_consistent_and_1_after_tampering(busy, engine, database_url):
    runner = CliRunner()
    result = runner.invoke(cli, ["verify", "--database-url", database_url])
    assert result.exit_code == 0, result.output
    assert "grid: ok" in result.output and "maze: ok" in result.output
    assert "MISMATCH" not in result.output

    with engine.begin() as conn:
        conn.execute(text("UPDATE counts SET count = count * 2 WHERE obs_key = 'z'"))
    result = runner.invoke(cli, ["verify", "--database-url", database_url])
    assert result.exit_code == 1, result.output
    assert "grid: MISMATCH" in result.output
    assert "counts of 'z' differ" in result.output
    assert "maze: ok" in result.output


def test_verify_through_an_api_tampering_free_retraction_cycle(busy, engine):
    """Retracting everything leaves no counts at all, and that is consistent too."""
    for domain in ("grid", "maze"):
        ledger = busy.get(f"/v1/domains/{domain}/contributions").json()["contributions"]
        for contribution in ledger:
            if contribution["retracted_at"] is None:
                assert (
                    busy.delete(f"/v1/domains/{domain}/contributions/{contribution['id']}").status_code == 200
                )
        assert busy.get(f"/v1/domains/{domain}/snapshot").json()["observations"] == []
    assert all(check.ok and check.n_observations == 0 for check in check_all(engine))


def test_a_decaying_domains_decayed_counts_are_held_to_the_ledger(client, engine):
    """The decayed column a live read answers from is checked too: consistent after writes
    and a retraction, and a change to it alone (the raw counts left right) is reported."""
    post(client, "/v1/domains", {"name": "fade", "actions": ACTIONS, "half_life": 2})
    q = "/v1/domains/fade/q-functions"
    post(client, q, {"observations": ["x", "y"], "q": [[1, 0, 0, 0], [0, 1, 0, 0]]})
    gone = post(client, q, {"observations": ["x"], "q": [[0, 0, 1, 0]]})
    post(client, q, {"observations": ["x", "z"], "q": [[1, 0, 0, 0], [0, 0, 0, 1]]})
    assert client.delete(f"/v1/domains/fade/contributions/{gone['id']}").status_code == 200
    assert check_domain(engine, "fade").ok
    with engine.begin() as conn:
        conn.execute(text("UPDATE counts SET decayed = decayed * 1.5 WHERE obs_key = 'y'"))
    fade = check_domain(engine, "fade")
    assert not fade.ok and fade.mismatches == ["decayed counts: counts of 'y' differ"]
