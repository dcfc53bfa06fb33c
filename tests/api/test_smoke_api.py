"""The basic life of a domain, on both databases."""


def test_create_submit_query_retract(client):
    created = client.post(
        "/v1/domains", json={"name": "grid", "actions": ["N", "S", "E", "W"], "pseudocount": 1.0}
    )
    assert created.status_code == 201
    submitted = client.post(
        "/v1/domains/grid/q-functions",
        json={"observations": ["a", "a", "b"], "q": [[1, 2, 3, 3], [0, 0, 0, 1], [5, 0, 0, 0]]},
    )
    assert submitted.status_code == 201
    alpha = client.get("/v1/domains/grid/priors", params={"obs": ["a", "b", "new"], "mode": "alpha"}).json()
    assert alpha["priors"] == [[1, 1, 1.5, 2.5], [2, 1, 1, 1], [1, 1, 1, 1]]
    assert alpha["known"] == [True, True, False]
    assert alpha["version"] == 1
    retracted = client.delete(f"/v1/domains/grid/contributions/{submitted.json()['id']}")
    assert retracted.status_code == 200
    after = client.get("/v1/domains/grid/priors", params={"obs": ["a"], "mode": "alpha"}).json()
    assert after["priors"] == [[1, 1, 1, 1]] and after["known"] == [False] and after["version"] == 2
