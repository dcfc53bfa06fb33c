"""If-None-Match compares weakly (RFC 9110): a proxy that marks the ETag weak, as compressing
proxies do, still revalidates with a 304; `*` matches any current snapshot. A tag names the
domain's epoch, which a rewrite of its history renews."""

from fastapi.testclient import TestClient
from typer.testing import CliRunner

from priorstore.ops.cli import app as cli

SNAPSHOT = "/v1/domains/maze/snapshot"


def _domain(client: TestClient) -> str:
    client.post("/v1/domains", json={"name": "maze", "actions": list("NSEW")})
    client.post("/v1/domains/maze/q-functions", json={"observations": ["a"], "q": [[1, 0, 0, 0]]})
    return client.get(SNAPSHOT).headers["etag"]


def test_a_weakened_etag_still_revalidates(client: TestClient) -> None:
    tag = _domain(client)
    assert client.get(SNAPSHOT, headers={"If-None-Match": f"W/{tag}"}).status_code == 304
    assert client.get(SNAPSHOT, headers={"If-None-Match": f'W/"other", W/{tag}'}).status_code == 304
    assert client.get(SNAPSHOT, headers={"If-None-Match": 'W/"other"'}).status_code == 200


def test_a_star_matches_any_current_snapshot_of_a_domain_that_exists(client: TestClient) -> None:
    tag = _domain(client)
    star = client.get(SNAPSHOT, headers={"If-None-Match": "*"})
    assert star.status_code == 304 and star.headers["etag"] == tag
    gone = client.get("/v1/domains/nowhere/snapshot", headers={"If-None-Match": "*"})
    assert gone.status_code == 404 and gone.json()["error"]["type"] == "not_found"


def test_renewed_epochs_change_every_tag(client: TestClient, database_url: str) -> None:
    """After a pg_restore the versions may repeat ones served with other counts:
    `priorstore renew-epochs` makes every tag served before stop matching."""
    tag = _domain(client)
    past = client.get(SNAPSHOT, params={"as_of": 1}).headers["etag"]
    renewed = CliRunner().invoke(cli, ["renew-epochs", "--database-url", database_url])
    assert renewed.exit_code == 0, renewed.output
    for params, held in (({}, tag), ({"as_of": 1}, past)):
        again = client.get(SNAPSHOT, params=params, headers={"If-None-Match": held})
        assert again.status_code == 200 and again.headers["etag"] != held
