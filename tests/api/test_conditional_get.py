"""If-None-Match compares weakly (RFC 9110): a proxy that marks the ETag weak, as compressing
proxies do, still revalidates with a 304; `*` matches any current snapshot."""

from fastapi.testclient import TestClient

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
