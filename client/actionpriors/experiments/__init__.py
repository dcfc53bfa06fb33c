"""The paper's experiments (and two it predicts), each runnable as `actionpriors experiment NAME`.

They run against a store (by default an embedded one) and draw with matplotlib: both come
with the server extra, which importing this package requires.
"""

from actionpriors.extras import require_server

require_server("actionpriors.experiments")

from actionpriors.experiments import (  # noqa: E402
    actions,
    backoff,
    claims,
    drift,
    features,
    lattice,
    lifelong,
    noise,
    priors_map,
    transfer,
)
from actionpriors.experiments.base import Experiment, Report  # noqa: E402

EXPERIMENTS: dict[str, Experiment] = {
    experiment.name: experiment
    for experiment in (
        priors_map.EXPERIMENT,
        lattice.EXPERIMENT,
        noise.EXPERIMENT,
        noise.LEAVE_ONE_OUT,
        lifelong.EXPERIMENT,
        actions.EXPERIMENT,
        claims.EXPERIMENT,
        transfer.EXPERIMENT,
        features.EXPERIMENT,
        backoff.EXPERIMENT,
        drift.EXPERIMENT,
    )
}

__all__ = ["EXPERIMENTS", "Experiment", "Report"]
