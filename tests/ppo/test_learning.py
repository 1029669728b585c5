"""End-to-end learning on gather-2obj within a CI budget (about a minute of 2 CPU cores).

The tested config is the project's preset ``aligned`` (the time-to-go plane, the item-value
plane with the item planes scaled by ``w``, the egocentric view, the no-op mask with one logit
per direction, each transition also learned mapped by a random symmetry of the grid
(``sample_symmetry`` auto, so the square's eight here), lr 1e-3). With the no-op mask a random
policy returns about 1.2 at every preference; a trainer that does not learn (no gradient
applied, wrong advantages, rewards lost between the rollout and the update) stays near it.
After 50k steps the policy returns 5.7-5.8 at both extremes and 4.8-4.9 at the balanced
preference (seeds 0-2, 2026-12-25; about 65-80 s each on 2 cores), most of the optimum's 6.0 and
5.6. The test used to leave the egocentric view out, for speed; with one logit per direction that
network learns far more slowly at this budget (1.6-1.9 at seed 0): it had learned to collect what
is next to it from the mask's separate collect logits, which the egocentric view's convolutions
learn quickly on their own.

The thesis' own config learns far more slowly per step (1.22-1.29 after 300k steps, against
0.6 for a random policy); that run, five minutes on 2 cores, is kept as a slow test.
"""

import jax
import numpy as np
import pytest

from gpbppo.evaluation.rollout import evaluate
from gpbppo.networks import init_params
from gpbppo.policy import policy_from_params
from gpbppo.ppo import PPOConfig
from gpbppo.ppo.train import PPO
from gpbppo.training import train

PREFERENCES = [[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]]
TESTED = PPOConfig.from_preset("aligned", total_steps=50_000)


def random_returns(config: PPOConfig) -> np.ndarray:
    ppo = PPO.create(config)
    params = init_params(ppo.network, jax.random.PRNGKey(0), ppo.env.observation_shape)
    policy = policy_from_params(config, params)  # untrained: near-uniform logits
    return evaluate(policy, PREFERENCES, 500, jax.random.PRNGKey(1)).returns.mean(1)


def test_random_policy_baselines():
    thesis, masked = random_returns(PPOConfig()), random_returns(TESTED)
    assert np.all((thesis > 0.4) & (thesis < 0.8)), thesis
    # masked: no step is wasted on a wall or a collect towards nothing
    assert np.all((masked > 0.9) & (masked < 1.5)), masked


def test_gpb_ppo_learns_on_gather_2obj_within_ci_budget():
    baseline = random_returns(TESTED)
    policy = train(TESTED, seed=0, progress=False)
    trained = evaluate(policy, PREFERENCES, 500, jax.random.PRNGKey(1)).returns.mean(1)
    # the margin, not a ratio: rounding-level changes of the update move one seed's returns at
    # a small budget by a few tenths; 4.2 leaves 0.6 below the lowest of seeds 0-2 (4.80)
    assert np.all(trained > 4.2), trained
    assert np.all(trained > baseline + 2.0), (trained, baseline)


@pytest.mark.slow  # about five minutes on 2 cores
def test_the_thesis_config_learns_within_300k_steps():
    config = PPOConfig(total_steps=300_000, learning_rate=1e-3)
    baseline = random_returns(config)
    policy = train(config, seed=0, progress=False)
    trained = evaluate(policy, PREFERENCES, 500, jax.random.PRNGKey(1)).returns.mean(1)
    # rounding-level changes of the update (same maths to 1e-8) moved this one seed's returns
    # by +-0.3 at this budget (1.50-1.69 before the action distributions, 1.22-1.29 after)
    assert np.all(trained > 1.15), trained
    assert np.all(trained > baseline + 0.45), (trained, baseline)
