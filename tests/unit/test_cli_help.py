"""`actionpriors --help` names the prior uses and defaults without importing the learner;
these are the learner's and the protocol's own values."""

from actionpriors import cli
from actionpriors.experiments import protocol
from actionpriors.learner import PRIOR_USES


def test_the_help_names_the_learners_prior_uses_and_the_protocols_defaults() -> None:
    assert cli.PRIOR_USES == PRIOR_USES
    assert cli.PRIOR_USE == protocol.PRIOR_USE
    assert cli.PSEUDOCOUNT_TOTAL == protocol.PSEUDOCOUNT_TOTAL
