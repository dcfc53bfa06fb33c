"""CliffWalking and Taxi: one fixed map each, so their priors are over states (eps-QSAP).

Their tasks differ only in where an episode starts (and, for Taxi, where the passenger and
the destination are, which are part of the state), so a prior from the optimal policy of
some start states is what transfers to the others. CliffWalking's goal step costs -1 like
every step: its success is termination (`cliff_success`), not a positive reward.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from actionpriors.tasks import ToyTextTask


def cliff_walking(**kwargs: Any) -> ToyTextTask:
    return ToyTextTask(gym.make("CliffWalking-v1", **kwargs))


def taxi(**kwargs: Any) -> ToyTextTask:
    return ToyTextTask(gym.make("Taxi-v4", **kwargs))


def cliff_success(reward: float, terminated: bool, info: dict[str, Any]) -> bool:
    """CliffWalking terminates only at the goal."""
    return terminated
