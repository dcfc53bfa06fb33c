"""The paper's experiments (and two it predicts), each runnable as `actionpriors experiment NAME`."""

from actionpriors.experiments import actions, claims, lattice, lifelong, noise, priors_map
from actionpriors.experiments.base import Experiment, Report

EXPERIMENTS: dict[str, Experiment] = {
    module.EXPERIMENT.name: module.EXPERIMENT
    for module in (priors_map, lattice, noise, lifelong, actions, claims)
}

__all__ = ["EXPERIMENTS", "Experiment", "Report"]
