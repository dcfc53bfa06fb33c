"""CliffWalking and Taxi: one fixed map each.

CliffWalking's tasks differ only in where an episode starts, so its priors are over states
(eps-QSAP); its goal step costs -1 like every step, so its success is termination
(`cliff_success`), not a positive reward. A Taxi task is one (passenger, destination) pair,
started anywhere on the map: `taxi(passenger, destination)`. `TaxiTargetEncoder` keys what
a driver needs, where the taxi is and where it must go next, so a prior from some pairs
transfers to the others, whose states no training task had.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from actionpriors.encoders import Encoder
from actionpriors.tasks import ToyTextTask

#: Taxi's pick-up and drop-off places, in the env's order (R, G, Y, B).
TAXI_PLACES = 4


def cliff_walking(**kwargs: Any) -> ToyTextTask:
    return ToyTextTask(gym.make("CliffWalking-v1", **kwargs))


def taxi(passenger: int | None = None, destination: int | None = None, **kwargs: Any) -> ToyTextTask:
    """Taxi; with ``passenger`` and ``destination`` (places 0-3, different), the task of that
    pair: every episode starts with the taxi on a random cell and the passenger waiting."""
    env = gym.make("Taxi-v4", **kwargs)
    if passenger is not None or destination is not None:
        if passenger is None or destination is None or passenger == destination:
            raise ValueError("give a passenger place and another destination place, 0-3")
        base = env.unwrapped
        starts = [base.encode(row, col, passenger, destination) for row in range(5) for col in range(5)]  # type: ignore[attr-defined]
        initial = np.zeros_like(base.initial_state_distrib)  # type: ignore[attr-defined]
        initial[starts] = 1.0 / len(starts)
        base.initial_state_distrib = initial  # type: ignore[attr-defined]
    return ToyTextTask(env)


def taxi_pairs() -> list[tuple[int, int]]:
    """Every (passenger, destination) task of Taxi: 12 pairs."""
    return [(p, d) for p in range(TAXI_PLACES) for d in range(TAXI_PLACES) if p != d]


class TaxiTargetEncoder(Encoder):
    """``taxi.v1:RC>T`` (or ``RC*T`` with the passenger aboard): the taxi's row and column and
    the place it must reach next, the passenger's or, once aboard, the destination."""

    name = "taxi.v1"

    def __init__(self) -> None:
        self._decode = gym.make("Taxi-v4").unwrapped.decode  # type: ignore[attr-defined]

    def key(self, obs: Any) -> str:
        row, col, passenger, destination = self._decode(int(obs))
        aboard = passenger == TAXI_PLACES
        return f"{self.name}:{row}{col}{'*' if aboard else '>'}{destination if aboard else passenger}"


def cliff_success(reward: float, terminated: bool, info: dict[str, Any]) -> bool:
    """CliffWalking terminates only at the goal."""
    return terminated
