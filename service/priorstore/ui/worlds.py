"""The client's built-in grid worlds, for the map page.

The service never imports the client at import time (the client installs without the
server, and a server may be installed without the client's worlds being importable): the
map imports them when it is asked for, and says so plainly when they are not there.
"""

import functools
import importlib
import inspect
from dataclasses import dataclass
from typing import Any

from ..errors import InvalidInput, NotFound

#: The encoders whose keys a built-in world can produce, cell by cell.
MAP_ENCODERS = ("occ8.v1", "state.v1")


class WorldsUnavailable(NotFound):
    """The client package (its `envs` and `encoders`) cannot be imported here."""


@dataclass(frozen=True)
class World:
    env_id: str
    seed: int
    blocked: list[list[bool]]
    cells: list[int]  # the free cells, flat indices
    keys: list[str]  # each free cell's observation key under the domain's encoder


def world_ids() -> list[str]:
    envs = _client("actionpriors.envs")
    return sorted(envs.ENV_IDS)


@functools.lru_cache(maxsize=32)
def build(env_id: str, seed: int, encoder_name: str) -> World:
    """The world `env_id` with layout seed `seed`, and its free cells' keys under the encoder
    (kept: a noise maze's layout takes tens of milliseconds to draw)."""
    envs = _client("actionpriors.envs")
    encoders = _client("actionpriors.encoders")
    if encoder_name not in MAP_ENCODERS:
        raise InvalidInput(
            f"a map needs a domain whose encoder is one of {', '.join(MAP_ENCODERS)}",
            details={"encoder": encoder_name},
        )
    entry = envs.ENV_IDS.get(env_id)
    if entry is None:
        raise InvalidInput(
            f"no built-in world {env_id!r}", details={"world": env_id, "known": sorted(envs.ENV_IDS)}
        )
    module, _, name = entry.partition(":")
    world_class = getattr(importlib.import_module(module), name)
    kwargs = {"maze_seed": seed} if "maze_seed" in inspect.signature(world_class).parameters else {}
    world = world_class(**kwargs)
    observations = world.all_observations()
    keys = encoders.get_encoder(encoder_name).keys(observations)
    cells = [int(c) for c in world.free_cells]
    return World(env_id, seed, world.blocked.tolist(), cells, [keys[c] for c in cells])


def _client(module: str) -> Any:
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise WorldsUnavailable(
            "the map needs the client package (actionpriors) installed beside the service; "
            f"it could not be imported here ({exc})",
            details={"module": module},
        ) from None
