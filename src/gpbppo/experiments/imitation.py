"""How good can the network be? Behaviour cloning of the exact optimum (the imitation ceiling).

The ablation (docs/results/ablation) asks what keeps a trained policy a few points below the
exact optimum between the corners. Two causes look the same from the returns: the network
cannot *represent* a better policy (its inputs, its depth, its receptive field), or PPO does
not *find* it (credit assignment, exploration, the critic). Imitation separates them. On the
gathering grids the optimum of every state is exact (``optimum.optimal_plans``) and the
dynamics are deterministic, so the optimal actions of a state are known:

    a is optimal at (s, h steps to go)  <=>  w . r(s, a) + V*(s', h - 1) = V*(s, h),

taking the largest left side over the actions for ``V*(s, h)``, and each action's regret
``V*(s, h) - Q*(s, a) >= 0`` is what it gives away (``evaluation.regret``). A network of the
run's architecture trained on the states it visits itself (DAgger, Ross et al. 2011, with the
expert's share at 0: each round plays the current network, labels what it saw and trains on
everything seen so far, so the states are those the policy reaches, not only the expert's)
shows what that architecture can reach given perfect credit. Two losses (``LOSSES``):

- ``"regret"``: the policy's expected regret ``sum_a pi(a | s, w) regret(s, a)``. Summed over
  an episode's states it is the expected gap to the optimum, so this is the return the
  evaluation scores, with exact advantages in place of PPO's estimated ones: a mistake costs
  what it gives away.
- ``"cross_entropy"``: ``-log sum_{a optimal} pi(a | s, w)`` (ties cost nothing whichever
  optimal action it picks); every mistake costs the same, however little it gives away.

Scored as every arm is, the paired fraction of the optimum on ``gpbppo evaluate``'s episodes,
it is a ceiling for the RL arms of the same network: an arm that sits far below it is short of
optimisation, one at it of representation (docs/results/ablation/imitation.md).

Cost: labelling a state takes one ``optimal_plans`` call per action over its successors
(batched by steps to go): about 1.3 s per 1000 successors of a fresh gather-2obj layout, fewer
later in an episode, some two minutes per 1000 episodes on 2 cores; training is one forward and
backward pass per state and epoch.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax

from gpbppo.choices import check_choice
from gpbppo.envs.gathering import GatheringEnv
from gpbppo.envs.registry import load_env
from gpbppo.evaluation.episodes import Actor, Constant, run_episodes
from gpbppo.evaluation.optimum import optimal_plans, preference_weights
from gpbppo.evaluation.paired import evaluation_optimum, paired_summary
from gpbppo.evaluation.rollout import evaluate
from gpbppo.networks import init_params, make_network
from gpbppo.policy import policy_from_params
from gpbppo.ppo.config import PPOConfig
from gpbppo.preferences import make_sampler

# an action whose value is within this of the best counts as optimal: values are sums of at
# most a few dozen float64 weights, so exact ties differ by ~1e-15
TIE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Demonstrations:
    """Labelled states: what the expert would do in each.

    Attributes:
        observations: ``(N, *obs_shape)`` float32, what the network sees.
        preferences: ``(N, K)`` float32, the preference of the episode.
        regrets: ``(N, A)`` float32, ``V*(s, h) - Q*(s, a) >= 0``: what each action gives
            away (0 for the actions that keep an optimal plan open, at least one per state
            that is not a no-op).
    """

    observations: np.ndarray
    preferences: np.ndarray
    regrets: np.ndarray

    @property
    def optimal(self) -> np.ndarray:
        """``(N, A)`` bool: the actions that give nothing away."""
        return self.regrets <= TIE_TOLERANCE

    def __len__(self) -> int:
        return len(self.observations)

    def __add__(self, other: Demonstrations) -> Demonstrations:
        return Demonstrations(
            np.concatenate([self.observations, other.observations]),
            np.concatenate([self.preferences, other.preferences]),
            np.concatenate([self.regrets, other.regrets]),
        )


def record_state(env, env_params, step):
    """``run_episodes``' record: the observation, the state and the step index."""
    return step.observation, step.state, step.t


@partial(jax.jit, static_argnames="env")
def successors(env, env_params, states):
    """Every action's outcome from ``N`` states (leaves ``(N, ...)``): the agent's cell ``(N,
    A, 2)``, the items ``(N, A, H, W)`` and the reward vector ``(N, A, K)``."""
    actions = jnp.arange(env.num_actions, dtype=jnp.int32)
    key = jax.random.PRNGKey(0)  # the dynamics are deterministic; step ignores it

    def outcomes(state):
        def one(action):
            _, nxt, reward, _, _ = env.step(key, state, action, env_params)
            return nxt.agent_pos, nxt.items, reward

        return jax.vmap(one)(actions)

    return jax.vmap(outcomes)(states)


def action_values(
    walls: np.ndarray,
    next_pos: np.ndarray,
    next_items: np.ndarray,
    rewards: np.ndarray,
    preferences: np.ndarray,
    steps_left: np.ndarray,
) -> np.ndarray:
    """``Q*(s, a) = w . r(s, a) + V*(s', h - 1)`` ``(N, A)`` float64 from the successors of
    ``N`` states (``successors``) with ``steps_left (N,)`` = ``h >= 1`` steps to go before
    the action and ``preferences (N, K)``; one ``optimal_plans`` call per distinct ``h``."""
    n, num_actions = rewards.shape[:2]
    w = np.asarray(preferences, np.float64)
    gains = np.einsum("nak,nk->na", np.asarray(rewards, np.float64), w)
    future = np.zeros((n, num_actions))
    weights = preference_weights(next_items, w[:, None, :])  # (N, A, H, W)
    for h in np.unique(steps_left):
        if h < 1:
            raise ValueError(f"a state to label needs a step to go, got {h}")
        rows = np.flatnonzero(steps_left == h)
        plans = optimal_plans(
            walls,
            next_pos[rows].reshape(-1, 2),
            next_items[rows].reshape(-1, *walls.shape),
            weights[rows].reshape(-1, *walls.shape),
            int(h) - 1,
        )
        future[rows] = plans.returns.reshape(len(rows), num_actions)
    return gains + future


def action_regrets(values: np.ndarray) -> np.ndarray:
    """``(N, A)``: how far each action's value ``(N, A)`` is below the best of its row (0, up
    to rounding, for the optimal ones)."""
    regrets = values.max(1, keepdims=True) - values
    return np.where(regrets <= TIE_TOLERANCE, 0.0, regrets)


def optimal_actions(values: np.ndarray) -> np.ndarray:
    """``(N, A)`` bool: the actions whose value ``(N, A)`` is the best of their row."""
    return action_regrets(values) == 0.0


def demonstrations(network, params, env, env_params, preferences, keys, greedy=False):
    """Play one episode per key ``(E,)`` at ``preferences (E, K)`` with the network (actions
    sampled, or the most likely with ``greedy``) and label every state it visited with the
    expert's actions: ``Demonstrations`` of ``E * T`` states."""
    horizon = int(env_params.max_steps)
    out = run_episodes(
        Actor(network, params, greedy=greedy),
        env,
        env_params,
        Constant(jnp.asarray(preferences, jnp.float32)),
        keys,
        horizon,
        record=record_state,
        preference_axis=0,
    )
    observations, states, t = out.steps  # (E, T, ...)
    flat = jax.tree.map(lambda x: x.reshape(-1, *x.shape[2:]), states)
    next_pos, next_items, rewards = (np.asarray(x) for x in successors(env, env_params, flat))
    prefs = np.repeat(np.asarray(preferences, np.float32), horizon, axis=0)
    steps_left = horizon - np.asarray(t).reshape(-1)
    values = action_values(
        np.asarray(env_params.walls), next_pos, next_items, rewards, prefs, steps_left
    )
    obs = np.asarray(observations)
    return Demonstrations(
        observations=obs.reshape(-1, *obs.shape[2:]),
        preferences=prefs,
        regrets=action_regrets(values).astype(np.float32),
    )


REGRET, CROSS_ENTROPY = "regret", "cross_entropy"
LOSSES = (REGRET, CROSS_ENTROPY)


def check_loss(loss: str) -> str:
    """``loss`` if it is one of ``LOSSES``, else ``ValueError`` listing them."""
    return check_choice(loss, LOSSES, "loss")


def imitation_loss(network, params, observations, preferences, regrets, loss: str = REGRET):
    """The batch's mean loss (``LOSSES``: the expected regret ``sum_a pi(a) regret(a)``, or
    ``-log sum_{a optimal} pi(a)``) and the share of states whose most likely action is
    optimal."""
    check_loss(loss)
    logits, _ = network.apply(params, observations, preferences)
    log_probs = jax.nn.log_softmax(logits)
    optimal = regrets <= TIE_TOLERANCE
    if loss == REGRET:
        value = (jnp.exp(log_probs) * regrets).sum(-1).mean()
    else:
        value = -jax.nn.logsumexp(jnp.where(optimal, log_probs, -jnp.inf), axis=-1).mean()
    best = jnp.take_along_axis(optimal, logits.argmax(-1)[:, None], axis=-1)[:, 0]
    return value, best.mean()


@partial(jax.jit, static_argnames=("network", "optimizer", "loss"))
def _train_step(network, optimizer, loss, params, opt_state, batch):
    (value, accuracy), grads = jax.value_and_grad(
        lambda p: imitation_loss(network, p, *batch, loss=loss), has_aux=True
    )(params)
    updates, opt_state = optimizer.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state, value, accuracy


@partial(jax.jit, static_argnames=("network", "loss"))
def _batch_loss(network, loss, params, batch):
    return imitation_loss(network, params, *batch, loss=loss)


def measure(network, params, data: Demonstrations, loss: str = REGRET, batch_size: int = 2048):
    """``{"loss", "accuracy"}`` of ``params`` on ``data``, which it does not train on: the
    means over every state of ``imitation_loss``'s two figures (in batches of
    ``batch_size``)."""
    check_loss(loss)
    arrays = (data.observations, data.preferences, data.regrets)
    total_loss = total_accuracy = 0.0
    for start in range(0, len(data), batch_size):
        batch = tuple(jnp.asarray(a[start : start + batch_size]) for a in arrays)
        value, accuracy = _batch_loss(network, loss, params, batch)
        total_loss += float(value) * len(batch[0])
        total_accuracy += float(accuracy) * len(batch[0])
    return {"loss": total_loss / len(data), "accuracy": total_accuracy / len(data)}


def clone(
    network,
    params,
    data: Demonstrations,
    epochs: int,
    batch_size: int,
    learning_rate: float,
    key: jax.Array,
    loss: str = REGRET,
    max_grad_norm: float = 0.5,
) -> tuple[dict, dict]:
    """Train ``params`` on ``data`` for ``epochs`` passes of ``loss`` (``LOSSES``) in shuffled
    minibatches (Adam, the rate decayed linearly to 0 over the passes, gradients clipped as
    PPO's are); returns the parameters and ``{"loss", "accuracy"}`` of the last pass (its
    mean over minibatches)."""
    check_loss(loss)
    n = len(data)
    batches = max(1, n // batch_size)
    schedule = optax.linear_schedule(learning_rate, 0.0, epochs * batches)
    optimizer = optax.chain(
        optax.clip_by_global_norm(max_grad_norm), optax.adam(schedule, eps=1e-5)
    )
    opt_state = optimizer.init(params)
    arrays = (data.observations, data.preferences, data.regrets)
    losses, accuracies = [], []
    for _ in range(epochs):
        key, sub = jax.random.split(key)
        order = np.asarray(jax.random.permutation(sub, n))[: batches * batch_size]
        losses, accuracies = [], []
        for b in range(batches):
            rows = order[b * batch_size : (b + 1) * batch_size]
            batch = tuple(jnp.asarray(a[rows]) for a in arrays)
            params, opt_state, value, accuracy = _train_step(
                network, optimizer, loss, params, opt_state, batch
            )
            losses.append(value)
            accuracies.append(accuracy)
    return params, {
        "loss": float(np.mean(losses)),
        "accuracy": float(np.mean(accuracies)),
    }


def score(policy, preferences, episodes: int, greedy: bool = False) -> list[dict]:
    """``policy``'s paired fraction of the optimum at each of ``preferences (P, K)`` on the
    episodes ``gpbppo evaluate --seed 0`` plays (``paired.paired_summary``'s rows)."""
    key = jax.random.PRNGKey(0)
    results = evaluate(policy, preferences, episodes, key, greedy=greedy)
    return paired_summary(results, evaluation_optimum(policy, results, key))


def dagger(
    config: PPOConfig,
    rounds: int,
    episodes: int,
    epochs: int,
    preferences,
    eval_episodes: int = 1000,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    seed: int = 0,
    params=None,
    loss: str = REGRET,
    log=print,
) -> tuple[dict, list[dict]]:
    """Clone the exact optimum into the network ``config`` describes, DAgger-style.

    Each of ``rounds`` rounds plays ``episodes`` episodes with the current network (actions
    sampled) at preferences drawn from ``config.sampling`` (the distribution GPB PPO trains
    on), labels the states with what each action gives away, adds them to all earlier rounds'
    and trains ``epochs`` passes of ``loss`` over the whole set; then scores the network at
    ``preferences (P, K)`` as the ablation scores an arm (``score``, sampled and greedy).
    ``params``: start from these (a trained run's) instead of a fresh initialisation; the rows
    then begin with round 0, the network they start from (``loss`` and ``accuracy`` None).

    Returns the parameters and one row per round: ``round``, ``states`` (the set's size),
    ``loss`` and ``accuracy`` (the last pass's; accuracy: the share of states whose most
    likely action is optimal), ``unseen_accuracy`` (that share on the round's new states
    before it trains on them: states of layouts the network has not seen, from its own play,
    so the gap to ``accuracy`` is what it fails to generalise), ``sampled`` and ``greedy``
    (``score``'s rows).
    """
    loaded = load_env(config.env_id, config.rollout, config.observe_time)
    env, env_params = loaded.env, loaded.params
    if not isinstance(env, GatheringEnv):
        raise ValueError(f"imitation needs a gathering grid's exact optimum, not {config.env_id}")
    check_loss(loss)
    network = make_network(config, env, env_params)
    key = jax.random.PRNGKey(seed)
    key, init_key = jax.random.split(key)

    def scored(row: dict) -> dict:
        policy = policy_from_params(config, params, env=env, env_params=env_params)
        row["sampled"] = score(policy, preferences, eval_episodes)
        row["greedy"] = score(policy, preferences, eval_episodes, greedy=True)
        return row

    rows = []
    if params is None:
        params = init_params(network, init_key, env.observation_shape)
    else:  # round 0: the network it starts from, scored on the same episodes
        rows.append(
            scored(
                {"round": 0, "states": 0, "loss": None, "accuracy": None, "unseen_accuracy": None}
            )
        )
    sample = make_sampler(config.sampling, env.num_objectives)
    data = None
    for r in range(rounds):
        key, pref_key, play_key, train_key = jax.random.split(key, 4)
        played = demonstrations(
            network,
            params,
            env,
            env_params,
            sample(pref_key, (episodes,)),
            jax.random.split(play_key, episodes),
        )
        unseen = measure(network, params, played, loss)["accuracy"]
        data = played if data is None else data + played
        params, fit = clone(
            network, params, data, epochs, batch_size, learning_rate, train_key, loss
        )
        row = scored({"round": r + 1, "states": len(data), **fit, "unseen_accuracy": unseen})
        rows.append(row)
        fractions = " ".join(f"{100 * x['fraction_of_optimum']:.1f}" for x in row["sampled"])
        log(
            f"round {r + 1}: {len(data)} states, loss {fit['loss']:.4f}, optimal argmax "
            f"{100 * fit['accuracy']:.1f}% ({100 * unseen:.1f}% of the new states before), "
            f"% of optimum {fractions}"
        )
    return params, rows


__all__ = [
    "CROSS_ENTROPY",
    "LOSSES",
    "REGRET",
    "TIE_TOLERANCE",
    "Demonstrations",
    "action_regrets",
    "action_values",
    "check_loss",
    "clone",
    "dagger",
    "demonstrations",
    "imitation_loss",
    "measure",
    "optimal_actions",
    "record_state",
    "score",
    "successors",
]
