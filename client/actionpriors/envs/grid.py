"""A deterministic grid world whose tabular model is exposed for solvers and fast learners."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from actionpriors.encoders import Encoder
from actionpriors.tabular import TabularModel

#: Action names, in index order. Extra (useless) actions follow as ``NOOP0``, ``NOOP1``, ...
MOVES: tuple[str, ...] = ("N", "S", "E", "W")
_MOVE_DELTAS = ((-1, 0), (1, 0), (0, 1), (0, -1))

#: Neighbour order of the ``"surroundings"`` observation: clockwise from north.
NEIGHBOURS: tuple[str, ...] = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")
_NEIGHBOUR_DELTAS = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))

GOAL_REWARD = 100.0
BUMP_REWARD = -10.0
STEP_REWARD = -1.0


class GridWorld(gym.Env[dict[str, Any], np.int64]):
    """Navigate to a goal cell with N/S/E/W moves.

    Rewards: entering the goal +100 (terminates), bumping into an obstacle or the edge -10
    (the agent stays), any other step -1. A task is a goal cell: ``goal`` or, if omitted, a
    free cell drawn from ``task_seed``. Each episode starts on a free non-goal cell drawn
    from the reset seed, and is truncated after ``max_episode_steps`` steps.

    ``extra_actions`` appends no-op actions (stay put, -1) for action-scaling experiments.
    A no-op is strictly dominated by moving optimally, so it is never an optimal action and
    a learned prior should learn to ignore it.

    Observations: ``{"cell": row * width + col, "surroundings": 8 bits}`` where the bits are
    the occupancy (1 = blocked or outside the grid) of the neighbours in ``NEIGHBOURS`` order.

    It is also a ``Task`` (``actionpriors.tasks``): states are cells, and its exact model is
    deterministic over flat cell indices (blocked cells are unreachable self-loops).
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}  # noqa: RUF012 (gymnasium reads it)

    def __init__(
        self,
        blocked: np.ndarray,
        *,
        goal: int | None = None,
        task_seed: int = 0,
        extra_actions: int = 0,
        max_episode_steps: int = 1000,
        render_mode: str | None = None,
    ) -> None:
        self.blocked = np.asarray(blocked, dtype=bool).copy()
        self.blocked.setflags(write=False)
        self.height, self.width = self.blocked.shape
        n_cells = self.height * self.width
        self.free_cells: list[int] = np.flatnonzero(~self.blocked.ravel()).tolist()
        if len(self.free_cells) < 2:
            raise ValueError("a grid world needs at least two free cells")
        if goal is None:
            rng = np.random.default_rng(task_seed)
            goal = self.free_cells[int(rng.integers(len(self.free_cells)))]
        if goal not in set(self.free_cells):
            raise ValueError(f"goal {goal} is not a free cell")
        if extra_actions < 0 or max_episode_steps < 1:
            raise ValueError("extra_actions must be >= 0 and max_episode_steps >= 1")
        self.goal = int(goal)
        self.max_episode_steps = max_episode_steps
        self.render_mode = render_mode
        self.action_names = MOVES + tuple(f"NOOP{i}" for i in range(extra_actions))
        self.action_space = spaces.Discrete(len(self.action_names))
        self.observation_space = spaces.Dict(
            {"cell": spaces.Discrete(n_cells), "surroundings": spaces.MultiBinary(8)}
        )
        self._surroundings = _surroundings(self.blocked)
        self._model = _model(self.blocked, self.goal, len(self.action_names))
        self._next = self._model.next_state.tolist()
        self._reward = self._model.reward.tolist()
        #: Free cells other than the goal: where episodes start, and the rows worth submitting.
        self.start_cells = [c for c in self.free_cells if c != self.goal]
        self._cell = self.start_cells[0]
        self._t = 0

    def transition_table(self) -> TabularModel:
        """The exact model, for value iteration and for learning without step overhead."""
        return self._model

    @property
    def start_states(self) -> list[int]:
        return self.start_cells

    @property
    def env(self) -> GridWorld:
        return self

    @property
    def live_states(self) -> list[int]:
        return self.start_cells

    def state_of(self, obs: dict[str, Any], info: dict[str, Any]) -> int:
        return int(obs["cell"])

    def observation_keys(self, encoder: Encoder) -> list[str]:
        return encoder.keys(self.all_observations())

    def tabular_model(self) -> TabularModel:
        return self._model

    def all_observations(self) -> dict[str, np.ndarray]:
        """The observation at every cell, stacked (``cell`` [S], ``surroundings`` [S, 8])."""
        return {"cell": np.arange(self.height * self.width), "surroundings": self._surroundings}

    def sample_start(self) -> int:
        """Draw an episode's start cell from the env's seeded generator."""
        return self.start_cells[int(self.np_random.integers(len(self.start_cells)))]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Start on a random free non-goal cell, or on ``options["start"]`` when given."""
        super().reset(seed=seed)
        start = (options or {}).get("start")
        if start is not None and start not in self.start_cells:
            raise ValueError(f"start {start} is not a free non-goal cell")
        self._cell = self.sample_start() if start is None else int(start)
        self._t = 0
        return self._obs(), {}

    def step(self, action: np.int64 | int) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        a = int(action)
        if not 0 <= a < len(self.action_names):
            raise ValueError(f"invalid action {action}")
        reward = self._reward[self._cell][a]
        self._cell = self._next[self._cell][a]
        self._t += 1
        terminated = self._cell == self.goal
        truncated = not terminated and self._t >= self.max_episode_steps
        return self._obs(), reward, terminated, truncated, {}

    def render(self) -> str | None:
        """A text picture: ``#`` blocked, ``G`` goal, ``A`` agent, ``.`` free."""
        if self.render_mode != "ansi":
            return None
        chars = np.where(self.blocked, "#", ".").ravel()
        chars[self.goal] = "G"
        chars[self._cell] = "A"
        return "\n".join("".join(row) for row in chars.reshape(self.height, self.width)) + "\n"

    def _obs(self) -> dict[str, Any]:
        return {"cell": self._cell, "surroundings": self._surroundings[self._cell].copy()}


def _surroundings(blocked: np.ndarray) -> np.ndarray:
    """Occupancy bits [S, 8] of every cell's neighbours; outside the grid counts as blocked."""
    h, w = blocked.shape
    padded = np.pad(blocked, 1, constant_values=True)
    bits = [padded[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w] for dr, dc in _NEIGHBOUR_DELTAS]
    out = np.stack(bits, axis=-1).reshape(h * w, 8).astype(np.int8)
    out.setflags(write=False)
    return out


def _model(blocked: np.ndarray, goal: int, n_actions: int) -> TabularModel:
    h, w = blocked.shape
    rows, cols = np.divmod(np.arange(h * w), w)
    cells = np.arange(h * w)
    next_state = np.repeat(cells[:, None], n_actions, axis=1)
    reward = np.full((h * w, n_actions), STEP_REWARD)
    for a, (dr, dc) in enumerate(_MOVE_DELTAS):
        r, c = rows + dr, cols + dc
        inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        target = np.where(inside, r * w + c, cells)
        ok = inside & ~blocked.ravel()[target]
        next_state[:, a] = np.where(ok, target, cells)
        reward[:, a] = np.where(ok, STEP_REWARD, BUMP_REWARD)
    reward[next_state == goal] = GOAL_REWARD
    terminal = cells == goal
    # The goal and blocked cells are never left or entered from inside; make them inert.
    inert = terminal | blocked.ravel()
    next_state[inert] = cells[inert, None]
    reward[inert] = 0.0
    for arr in (next_state, reward, terminal):
        arr.setflags(write=False)
    return TabularModel(next_state, reward, terminal)
