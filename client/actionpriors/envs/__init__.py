"""Grid-world environments; importing this package registers their Gymnasium ids."""

from gymnasium.envs.registration import register, registry

ENV_IDS = {
    "actionpriors/LatticeMaze-v0": "actionpriors.envs.mazes:LatticeMaze",
    "actionpriors/NoiseMaze-v1": "actionpriors.envs.mazes:NoiseMaze",
    "actionpriors/LatticeNoiseMaze-v0": "actionpriors.envs.mazes:LatticeNoiseMaze",
    "actionpriors/RandomMaze-v0": "actionpriors.envs.mazes:RandomMaze",
}

for _env_id, _entry_point in ENV_IDS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point)

__all__ = ["ENV_IDS"]
