"""Maze layouts (boolean ``blocked`` arrays) and the registered environments built on them."""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from actionpriors.envs.grid import GridWorld


def lattice_layout(height: int = 23, width: int = 23) -> np.ndarray:
    """The paper's lattice: every second row and column is passable.

    Rows 0, 2, 4, ... and columns 0, 2, 4, ... are corridors, so a cell is blocked (a pillar)
    exactly when both its row and its column index are odd. With odd sides the border is free.
    """
    r, c = np.indices((height, width))
    return (r % 2 == 1) & (c % 2 == 1)


def is_connected(blocked: np.ndarray) -> bool:
    """True when the free cells form one 4-connected component (checked by BFS)."""
    h, w = blocked.shape
    free = (~blocked).ravel().tolist()
    n_free = sum(free)
    if n_free == 0:
        return True
    start = free.index(True)
    free[start] = False  # visited cells are cleared
    queue = deque([start])
    reached = 1
    while queue:
        i = queue.popleft()
        r, c = divmod(i, w)
        for j, ok in ((i - w, r > 0), (i + w, r < h - 1), (i - 1, c > 0), (i + 1, c < w - 1)):
            if ok and free[j]:
                free[j] = False
                reached += 1
                queue.append(j)
    return reached == n_free


def noise_layout(height: int, width: int, obstacle_fraction: float, rng: np.random.Generator) -> np.ndarray:
    """The lattice with extra random obstacles on ``obstacle_fraction`` of its free cells."""
    return add_obstacles(lattice_layout(height, width), obstacle_fraction, rng)


def open_noise_layout(
    height: int, width: int, obstacle_fraction: float, rng: np.random.Generator
) -> np.ndarray:
    """The paper's noise world: an open grid with ``obstacle_fraction`` of its cells blocked."""
    return add_obstacles(np.zeros((height, width), dtype=bool), obstacle_fraction, rng)


def add_obstacles(blocked: np.ndarray, obstacle_fraction: float, rng: np.random.Generator) -> np.ndarray:
    """``blocked`` with random obstacles on ``obstacle_fraction`` of its free cells, still connected.

    Free cells are tried in random order, and an obstacle that would disconnect the free
    space is rejected (the cell may be retried later, once its neighbourhood changed). A
    connected graph always has a cell whose removal keeps it connected, so any fraction that
    leaves two free cells is reached.
    """
    if not 0.0 <= obstacle_fraction < 1.0:
        raise ValueError("obstacle_fraction must be in [0, 1)")
    blocked = np.array(blocked, dtype=bool)
    free = np.argwhere(~blocked)
    target = min(round(obstacle_fraction * len(free)), len(free) - 2)
    added = 0
    while added < target:
        progressed = False
        for r, c in free[rng.permutation(len(free))].tolist():
            if added == target:
                break
            if blocked[r, c]:
                continue
            blocked[r, c] = True
            if _locally_removable(blocked, r, c) or is_connected(blocked):
                added += 1
                progressed = True
            else:
                blocked[r, c] = False
        if not progressed:  # cannot happen for a connected start; guards an infinite loop
            raise RuntimeError("no obstacle can be added without disconnecting the maze")
    return blocked


_RING = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))


def _locally_removable(blocked: np.ndarray, r: int, c: int) -> bool:
    """A cheap sufficient test that blocking (r, c) keeps the free space connected.

    Walking the 8 cells around (r, c), consecutive ones are 4-adjacent; if all free
    orthogonal neighbours lie in one run of free ring cells, they stay linked without (r, c).
    """
    h, w = blocked.shape
    ring = [0 <= r + dr < h and 0 <= c + dc < w and not blocked[r + dr, c + dc] for dr, dc in _RING]
    runs_with_orthogonal = 0
    for i in range(8):
        if ring[i] and not ring[i - 1]:  # a run of free ring cells starts at i
            j = i
            touches = False
            while ring[j % 8] and j < i + 8:
                touches |= j % 2 == 0
                j += 1
            runs_with_orthogonal += touches
    if all(ring):
        return True
    return runs_with_orthogonal <= 1


def random_maze_layout(size: int, rng: np.random.Generator) -> np.ndarray:
    """A perfect maze (one path between any two cells) carved by a randomised DFS.

    Junctions sit at even (row, col); the walls between them are the odd-index cells, so
    ``size`` must be odd (7 gives a 4x4 maze of junctions).
    """
    if size < 3 or size % 2 == 0:
        raise ValueError("size must be odd and >= 3")
    blocked = np.ones((size, size), dtype=bool)
    n = (size + 1) // 2
    visited = np.zeros((n, n), dtype=bool)
    stack = [(0, 0)]
    visited[0, 0] = True
    blocked[0, 0] = False
    while stack:
        r, c = stack[-1]
        options = [
            (r + dr, c + dc)
            for dr, dc in ((-1, 0), (1, 0), (0, 1), (0, -1))
            if 0 <= r + dr < n and 0 <= c + dc < n and not visited[r + dr, c + dc]
        ]
        if not options:
            stack.pop()
            continue
        nr, nc = options[int(rng.integers(len(options)))]
        visited[nr, nc] = True
        blocked[2 * nr, 2 * nc] = False
        blocked[r + nr, c + nc] = False  # the wall between (2r, 2c) and (2nr, 2nc)
        stack.append((nr, nc))
    return blocked


class LatticeMaze(GridWorld):
    """``actionpriors/LatticeMaze-v0``: the paper's 23x23 lattice maze."""

    def __init__(self, height: int = 23, width: int = 23, **kwargs: Any) -> None:
        super().__init__(lattice_layout(height, width), **kwargs)


class NoiseMaze(GridWorld):
    """``actionpriors/NoiseMaze-v1``: the paper's noise world, the default one.

    "A similar 23x23 gridworld, but instead of the lattice configuration, a random percentage
    of the cells are obstacles": an open grid where ``obstacle_fraction`` of the cells (when
    omitted, drawn uniformly from [0.5, 0.8]) are obstacles, the free space connected. The
    layout comes from ``maze_seed`` and the goal from ``task_seed``, so tasks can share one
    maze or each get their own.
    """

    layout = staticmethod(open_noise_layout)

    def __init__(
        self,
        height: int = 23,
        width: int = 23,
        obstacle_fraction: float | None = None,
        maze_seed: int = 0,
        **kwargs: Any,
    ) -> None:
        rng = np.random.default_rng(maze_seed)
        if obstacle_fraction is None:
            obstacle_fraction = float(rng.uniform(0.5, 0.8))
        self.obstacle_fraction = obstacle_fraction
        super().__init__(self.layout(height, width, obstacle_fraction, rng), **kwargs)


class LatticeNoiseMaze(NoiseMaze):
    """``actionpriors/LatticeNoiseMaze-v0`` (it was ``NoiseMaze-v0``): the lattice with
    ``obstacle_fraction`` of its free cells turned into obstacles (63-84% obstacles in all)."""

    layout = staticmethod(noise_layout)


class RandomMaze(GridWorld):
    """``actionpriors/RandomMaze-v0``: a small perfect maze (7x7 by default) from ``maze_seed``."""

    def __init__(self, size: int = 7, maze_seed: int = 0, **kwargs: Any) -> None:
        kwargs.setdefault("max_episode_steps", 200)
        super().__init__(random_maze_layout(size, np.random.default_rng(maze_seed)), **kwargs)
