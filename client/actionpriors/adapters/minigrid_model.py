"""The exact model of one MiniGrid layout, found by stepping the real env from every state.

Within one layout (one reset seed) MiniGrid's Markov state is the agent's position and
direction, what it carries, where each movable object lies (keys, balls and boxes can be
picked up and dropped; a toggled box gives way to its contents) and whether each door is
open or locked. `LayoutObjects` reads that state from an env and restores it into one;
`build_model` explores every state reachable from the start by restoring each and
stepping the env itself, so the model follows MiniGrid's own rules, an env's overrides of
``step`` included, with no copy of them here to drift.

A state is the tuple ``(x, y, direction, carried, *cells, *doors, terminated)``: ``carried``
is the index of the carried object (-1 for none), ``cells[i]`` the grid cell (``y * width +
x``) of object i (-1 when carried or gone), ``doors[j]`` is ``is_open + 2 * is_locked`` of
the j-th door. ``terminated`` marks the state an episode ended in, so termination is a
property of the state even where an env ends an episode on an action (``done``) rather
than on a cell. Rewards: 1 when MiniGrid pays anything (its goal reward, ``1 - 0.9 *
step_count / max_steps``, depends on the step count, which no tabular state holds; the
discount already prefers short paths), else 0.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from actionpriors.tabular import TabularModel

#: Object types a step can move or change; walls, floors, goals and lava never do.
MOBILE_TYPES = frozenset({"door", "key", "ball", "box"})
#: A state of one layout (see the module docstring).
LayoutState = tuple[int, ...]


def goal_reward(reward: float) -> float:
    """The task's reward of one MiniGrid reward: 1 for any payment (the goal), else 0."""
    return 1.0 if reward > 0 else 0.0


class LayoutObjects:
    """The objects of one reset's grid that a step can change, in grid order (a box's
    contents right after the box), and the state (without ``terminated``) they make with
    the agent. A new reset builds a new grid: track it with a new instance."""

    def __init__(self, base: Any) -> None:
        self.base = base
        self.grid = base.grid
        objects = []
        for obj in [*base.grid.grid, base.carrying]:
            while obj is not None and obj.type in MOBILE_TYPES:
                objects.append(obj)
                obj = getattr(obj, "contains", None)
        self.objects = objects
        self._ids = {id(obj): i for i, obj in enumerate(objects)}
        self._doors = [obj for obj in objects if obj.type == "door"]
        self._cells: Sequence[int] = ()

    def read(self) -> LayoutState:
        """The env's state now."""
        base, ids = self.base, self._ids
        cells = [-1] * len(self.objects)
        for cell, obj in enumerate(self.grid.grid):
            if obj is not None:
                i = ids.get(id(obj))
                if i is not None:
                    cells[i] = cell
        self._cells = cells
        carried = -1 if base.carrying is None else ids[id(base.carrying)]
        x, y = base.agent_pos
        doors = [int(door.is_open) + 2 * int(door.is_locked) for door in self._doors]
        return (int(x), int(y), int(base.agent_dir), carried, *cells, *doors)

    def restore(self, state: LayoutState) -> None:
        """Put the env in ``state`` (after a `read` of its current one) with step count 0."""
        base, grid, n = self.base, self.grid.grid, len(self.objects)
        for cell in self._cells:
            if cell >= 0:
                grid[cell] = None
        self._cells = state[4 : 4 + n]
        for obj, cell in zip(self.objects, self._cells, strict=True):
            if cell >= 0:
                grid[cell] = obj
        for door, flags in zip(self._doors, state[4 + n : 4 + n + len(self._doors)], strict=True):
            door.is_open, door.is_locked = bool(flags & 1), bool(flags & 2)
        base.carrying = None if state[3] < 0 else self.objects[state[3]]
        base.agent_pos, base.agent_dir, base.step_count = (state[0], state[1]), state[2], 0


def build_model(base: Any) -> tuple[list[LayoutState], TabularModel]:
    """Every state reachable from ``base``'s current one (state 0) and the exact model over them.

    Explores a private copy of the env (``base`` is left as it is). Raises ``ValueError``
    when stepping draws random numbers (moving obstacles): such a layout has no
    deterministic model.
    """
    env = copy.deepcopy(base)
    env.gen_obs = lambda: None  # the model needs no observations: 10x faster steps
    objects = LayoutObjects(env)
    n_actions = int(env.action_space.n)
    rng_before = copy.deepcopy(env.np_random.bit_generator.state)
    states = [(*objects.read(), 0)]
    index = {states[0]: 0}
    next_state: list[list[int]] = []
    reward: list[list[float]] = []
    for s, state in enumerate(states):  # grows while it runs: breadth-first
        if state[-1]:
            next_state.append([s] * n_actions)
            reward.append([0.0] * n_actions)
            continue
        successors, rewards = [], []
        for action in range(n_actions):
            objects.restore(state[:-1])
            _, r, terminated, _, _ = env.step(action)
            successor = (*objects.read(), int(terminated))
            j = index.setdefault(successor, len(states))
            if j == len(states):
                states.append(successor)
            successors.append(j)
            rewards.append(goal_reward(float(r)))
        next_state.append(successors)
        reward.append(rewards)
    if env.np_random.bit_generator.state != rng_before:
        raise ValueError(f"{type(base).__name__} draws random numbers as it steps: no deterministic model")
    terminal = np.array([bool(state[-1]) for state in states])
    return states, TabularModel(np.array(next_state, dtype=np.int64), np.array(reward), terminal)


def observations(base: Any, states: Sequence[LayoutState]) -> Iterator[dict[str, Any]]:
    """MiniGrid's observation in each of ``states`` of ``base``'s layout (on a private copy)."""
    env = copy.deepcopy(base)
    objects = LayoutObjects(env)
    objects.read()
    for state in states:
        objects.restore(state[:-1])
        yield env.gen_obs()
