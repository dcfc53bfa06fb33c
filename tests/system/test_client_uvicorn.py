"""PriorClient end to end against `priorstore serve`: a real uvicorn process and socket."""

from collections.abc import Iterator

import httpx
import numpy as np
import pytest

from actionpriors.client import PriorClient
from actionpriors.errors import APIConnectionError, NotFoundError
from actionpriors.remote import RemotePrior

from ..support import free_port, running_server

ACTIONS = ["N", "S", "E", "W"]


@pytest.fixture
def server(tmp_path) -> Iterator[str]:
    """A real `priorstore serve` on a free port and a fresh SQLite file."""
    with running_server(f"sqlite:///{tmp_path / 'x.sqlite'}") as base_url:
        yield base_url


class LoseFirstSubmission(httpx.HTTPTransport):
    """A real socket that loses the first submission's answer after the server applied it."""

    lost = False

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        response = super().handle_request(request)
        if request.url.path.endswith("/q-functions") and not self.lost:
            self.lost = True
            response.read()
            response.close()
            raise httpx.RemoteProtocolError("connection reset", request=request)
        return response


def test_end_to_end(server: str) -> None:
    with PriorClient(base_url=server, chunk_rows=40_000) as client:
        assert client.ready()["status"] == "ready"
        client.create_domain("maze", ACTIONS, pseudocount=1.0)
        rng = np.random.default_rng(0)
        q = rng.normal(size=(100_000, 4))
        observations = [f"o{k}" for k in rng.integers(0, 5_000, size=100_000)]
        parts = client.submit_q_function("maze", q, observations, label="task-0")
        assert [c.n_rows for c in parts] == [40_000, 40_000, 20_000]
        assert client.get_domain("maze").version == 3

        prior = RemotePrior(client, "maze")
        counts = np.zeros((5_000, 4))
        np.add.at(counts, (np.array([int(o[1:]) for o in observations]), q.argmax(axis=1)), 1)
        for k in (0, 17, 4_999):
            np.testing.assert_allclose(prior.table.alpha(f"o{k}"), counts[k] + 1)
        looked_up = client.priors("maze", ["o17", "missing"], mode="alpha")
        np.testing.assert_allclose(looked_up.priors, [counts[17] + 1, [1, 1, 1, 1]])

        for part in parts:
            client.retract("maze", part.id)
        assert prior.refresh() is True and len(prior.table) == 0 and prior.version == 6
        with pytest.raises(NotFoundError):
            client.get_domain("elsewhere")


def test_a_lost_answer_is_retried_over_a_real_socket(server: str) -> None:
    http = httpx.Client(transport=LoseFirstSubmission())
    with http, PriorClient(base_url=server, http_client=http, sleep=lambda s: None) as client:
        client.create_domain("maze", ACTIONS, pseudocount=1.0)
        [submitted] = client.submit_q_function("maze", np.array([[0, 0, 1.0, 0]]), ["a"])
        assert submitted.replayed and client.get_domain("maze").version == 1
        assert client.priors("maze", ["a"], mode="alpha").priors.tolist() == [[1, 1, 2, 1]]


def test_a_stopped_server_is_a_connection_error() -> None:
    with (
        PriorClient(
            base_url=f"http://127.0.0.1:{free_port()}", max_retries=1, sleep=lambda s: None
        ) as client,
        pytest.raises(APIConnectionError),
    ):
        client.health()
