"""Structured keys end to end, against a real `priorstore serve`: a domain records occ8's
layout, the SDK (sync and async) reads the store's feature ranking with its ETag, and a
`RemotePrior(backoff=True)` answers keys the lattice never showed from the keys that agree
on the features that matter, with the same levels as a local `TablePrior(backoff=True)`."""

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from actionpriors import AsyncPriorClient, PriorClient
from actionpriors.encoders import Occupancy8Encoder
from actionpriors.envs.mazes import LatticeMaze, NoiseMaze
from actionpriors.errors import ConflictError, DomainMismatchError
from actionpriors.priors import TablePrior
from actionpriors.remote import RemotePrior
from actionpriors.task_contributions import contribute
from actionpriors.tasks import optimal_q

from ..support import running_server

ENCODER = Occupancy8Encoder()


@pytest.fixture
def client(tmp_path: Path) -> Iterator[PriorClient]:
    with (
        running_server(f"sqlite:///{tmp_path / 'store.sqlite'}") as base_url,
        PriorClient(base_url=base_url, api_key="") as client,
    ):
        yield client


def trained(client: PriorClient) -> list[str]:
    """A lattice domain from four tasks; the keys a noise world shows that it never saw."""
    tasks = [LatticeMaze(task_seed=seed) for seed in range(4)]
    domain = client.create_domain(
        "lattice", tasks[0].action_names, encoder=ENCODER.name, features=ENCODER.features
    )
    assert domain.features == ENCODER.features
    for task in tasks:
        contribute(client, "lattice", task, ENCODER, optimal_q(task, 0.95), tags={"world": "lattice"})
    seen = set(client.snapshot("lattice")["observations"])
    noise = NoiseMaze(maze_seed=3, task_seed=3)
    return sorted(set(noise.observation_keys(ENCODER)) - seen)


async def test_the_sdk_reads_the_ranking_and_back_off_answers_unseen_keys(client: PriorClient) -> None:
    unseen = trained(client)
    assert unseen, "the noise world shows keys the lattice has not"
    found = client.features("lattice")
    assert found is not None and found.version == 4 and found.layout == ENCODER.features
    assert sorted(found.ranking) == sorted(ENCODER.features.names) and found.n_unparsed == 0
    assert found.subsets[0].kept == tuple(ENCODER.features.names) and found.subsets[-1].kept == ()
    assert client.features("lattice", etag=found.etag) is None  # unchanged: a 304
    async with AsyncPriorClient(base_url=client.base_url, api_key="") as twin:
        assert await twin.features("lattice", only_tags={"world": "lattice"}) == client.features(
            "lattice", only_tags={"world": "lattice"}
        )

    remote = RemotePrior(client, "lattice", backoff=True)
    plain = RemotePrior(client, "lattice")
    assert remote.features is not None and remote.features.ranking == found.ranking
    levels = [remote.table.level(key) for key in unseen]
    assert all(level is None or level >= 1 for level in levels) and any(levels)
    for key in unseen:
        remote.probs(key)
        plain.probs(key)
    backed = sum(level is not None for level in levels)
    assert remote.coverage() == (0, len(unseen) - backed, backed)
    assert plain.coverage() == (0, len(unseen), 0)
    # The same table backed off locally, in the order it chooses from the same counts,
    # answers the same.
    snapshot = client.snapshot("lattice")
    local = TablePrior.from_snapshot(snapshot, backoff=True, features=ENCODER.features)
    assert local.ranking == remote.table.ranking
    for key in unseen:
        np.testing.assert_allclose(local.probs(key), remote.probs(key))


def test_a_domain_without_a_layout_is_refused_clearly(client: PriorClient) -> None:
    client.create_domain("opaque", ["N", "S"], encoder="state.v1")
    with pytest.raises(ConflictError) as caught:
        client.features("opaque")
    assert caught.value.status == 409 and caught.value.type == "not_structured"
    with pytest.raises(ConflictError):
        RemotePrior(client, "opaque", backoff=True)
    with pytest.raises(DomainMismatchError):  # ensure_domain does not reuse it as a structured one
        client.ensure_domain("opaque", ["N", "S"], encoder="state.v1", features=ENCODER.features)
