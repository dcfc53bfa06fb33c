"""Key changes made through this server take effect with its answer, not a second later.

Auth answers are remembered for `AUTH_CACHE_SECONDS` (1 s by default). Before, for that long
after the first key was created, a keyless caller could still do everything, and a revoked
key kept working.
"""

from fastapi.testclient import TestClient

WRITER = {"role": "writer", "domain": "maze"}


def test_the_first_key_turns_auth_on_at_once(client: TestClient) -> None:
    assert client.get("/v1/domains").status_code == 200  # auth off, and remembered
    made = client.post("/v1/keys", json={"role": "admin"})
    assert made.status_code == 201
    keyless = client.post("/v1/domains", json={"name": "maze", "actions": list("NSEW")})
    assert keyless.status_code == 401
    admin = {"Authorization": f"Bearer {made.json()['key']}"}
    assert client.get("/v1/domains", headers=admin).status_code == 200


def test_a_revoked_key_stops_working_at_once(client: TestClient) -> None:
    admin = {"Authorization": f"Bearer {client.post('/v1/keys', json={'role': 'admin'}).json()['key']}"}
    reader = client.post("/v1/keys", json={"role": "reader"}, headers=admin).json()
    as_reader = {"Authorization": f"Bearer {reader['key']}"}
    assert client.get("/v1/domains", headers=as_reader).status_code == 200  # remembered as live
    assert client.delete(f"/v1/keys/{reader['prefix']}", headers=admin).status_code == 200
    assert client.get("/v1/domains", headers=as_reader).status_code == 401
