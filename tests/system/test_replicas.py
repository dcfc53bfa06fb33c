"""Stateless replicas: two API processes on one PostgreSQL database serve one store."""

from concurrent.futures import ThreadPoolExecutor

import httpx

from ..support import new_postgres_database, running_server

WRITERS = 8
SUBMISSIONS_PER_WRITER = 15


def _write(base_url: str, writer: int) -> list[int]:
    statuses = []
    with httpx.Client(base_url=base_url, timeout=30) as http:
        for i in range(SUBMISSIONS_PER_WRITER):
            answer = http.post(
                "/v1/domains/maze/q-functions",
                json={"observations": ["shared", f"w{writer}"], "q": [[1, 0, 0], [0, 0, 1]]},
                headers={"Idempotency-Key": f"writer-{writer}-{i}"},
            )
            statuses.append(answer.status_code)
    return statuses


def test_two_replicas_take_concurrent_writes_and_agree():
    with (
        new_postgres_database() as url,
        running_server(url) as first,
        running_server(url) as second,
    ):
        httpx.post(
            f"{first}/v1/domains", json={"name": "maze", "actions": ["a", "b", "c"], "pseudocount": 1.0}
        ).raise_for_status()
        replicas = [first, second]
        with ThreadPoolExecutor(WRITERS) as pool:
            results = list(pool.map(lambda w: _write(replicas[w % 2], w), range(WRITERS)))
        assert {status for statuses in results for status in statuses} == {201}
        total = WRITERS * SUBMISSIONS_PER_WRITER
        answers = [
            httpx.post(
                f"{base}/v1/domains/maze/priors/query",
                json={"observations": ["shared", "w0", "w1"], "mode": "alpha"},
            ).json()
            for base in replicas
        ]
        for answer in answers:
            assert answer["version"] == total
            assert answer["priors"][0] == [1 + total, 1, 1]
            assert answer["priors"][1] == answer["priors"][2] == [1, 1, 1 + SUBMISSIONS_PER_WRITER]
        assert (
            httpx.get(f"{first}/v1/domains/maze/snapshot").headers["etag"]
            == httpx.get(f"{second}/v1/domains/maze/snapshot").headers["etag"]
        )
