"""What a review of the SDK found, each pinned by the test that first failed."""

from actionpriors.client import PriorClient
from actionpriors.priors import TablePrior

ACTIONS = ["N", "S", "E", "W"]


def test_a_json_snapshot_of_a_domain_with_no_counts_parses(store: PriorClient) -> None:
    store.create_domain("maze", ACTIONS, pseudocount=[1.0, 2.0, 3.0, 4.0])
    snapshot = store.snapshot("maze", format="json")
    assert snapshot is not None and snapshot["observations"] == []
    assert snapshot["alpha"].shape == (0, 4)
    prior = TablePrior.from_snapshot(snapshot)
    assert prior.probs("anything").tolist() == [0.1, 0.2, 0.3, 0.4]
