"""The paper's experiments (and two it predicts), each runnable as `actionpriors experiment NAME`."""

from actionpriors.experiments import actions, claims, lattice, lifelong, noise, priors_map, transfer
from actionpriors.experiments.base import Experiment, Report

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
    )
}

__all__ = ["EXPERIMENTS", "Experiment", "Report"]
