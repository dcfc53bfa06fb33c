"""The drift experiment's change: the same maze with every move turned a quarter clockwise."""

import numpy as np

from actionpriors.encoders import Occupancy8Encoder
from actionpriors.envs.grid import BUMP_REWARD, GridWorld
from actionpriors.experiments.drift import TurnedMoves
from actionpriors.experiments.protocol import LEARNER
from actionpriors.learner import QLearner
from actionpriors.priors import UniformPrior
from actionpriors.tasks import optimal_q


def corridor() -> GridWorld:
    """A north-south corridor, three cells long, the goal at its north end."""
    return GridWorld(np.array([[True, False, True]] * 3), goal=1)


def test_each_named_move_goes_where_the_next_one_clockwise_went() -> None:
    world = GridWorld(np.zeros((3, 3), dtype=bool), goal=0)
    turned = TurnedMoves(world)
    centre, north, south, east, west = 4, 1, 7, 5, 3
    moved = {
        name: int(turned.tabular_model().next_state[centre, a]) for a, name in enumerate(turned.action_names)
    }
    assert moved == {"N": east, "E": south, "S": west, "W": north}
    assert turned.action_names == world.action_names
    turned.env.reset(seed=0, options={"start": centre})
    stepped, *_ = turned.env.step(0)  # N, through the env a learner steps
    assert stepped["cell"] == east


def test_the_moves_a_prior_learned_in_a_corridor_now_walk_into_its_walls() -> None:
    world = corridor()
    turned = TurnedMoves(world)
    middle = 4
    before, after = optimal_q(world, LEARNER.gamma), optimal_q(turned, LEARNER.gamma)
    assert world.action_names[int(np.argmax(before[middle]))] == "N"
    assert turned.tabular_model().reward[middle, world.action_names.index("N")] == BUMP_REWARD
    assert turned.action_names[int(np.argmax(after[middle]))] == "W"  # W now moves north
    assert turned.observation_keys(Occupancy8Encoder()) == world.observation_keys(Occupancy8Encoder())


def test_a_learner_learns_the_turned_task_on_its_model() -> None:
    turned = TurnedMoves(corridor())
    learner = QLearner(4, UniformPrior(4), Occupancy8Encoder(), LEARNER, np.random.default_rng(0))
    curve = learner.learn_tabular(turned, 60, seed=1)
    assert curve.returns[-10:].mean() > 95  # at most two steps from the goal
