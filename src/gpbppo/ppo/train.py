"""GPB PPO as pure, jittable functions (PureJaxRL style): ``make_train(config) -> train(key)``.

An update is ``collect`` (roll out ``num_steps`` steps of ``num_envs`` envs: ``policy_step``,
the envs' step, ``record``), ``batch`` (GAE on the rollout) and ``learn`` (the PPO epochs).
Here the rollout is compiled with the rest; ``ppo.host.HostPPO`` steps MO-Gymnasium envs on
the host between the same ``policy_step`` and ``record`` and feeds the same ``batch`` and
``learn``. ``ppo.factory.make_trainer(config)`` picks the one the environment's kind needs.

One code path serves both preference modes (``config.preference_mode``): "sampled", GPB PPO
(each environment samples its preference, resampled every ``resample_every`` episodes), and
"fixed", standard PPO (``config.preference`` for every env, held in ``RunnerState.preference``
from ``init`` on). The loop over updates is split in chunks (``PPO.run``) so the host can
report progress and save checkpoints between them; ``jax.vmap`` over ``RunnerState`` trains
many runs at once.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cached_property
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import optax

from gpbppo.envs.kinds import JAX
from gpbppo.envs.registry import env_kind, load_env
from gpbppo.networks import (
    ActorCritic,
    MLPActorCritic,
    action_distribution,
    action_permutation,
    group,
    init_params,
    make_network,
    map_samples,
    update_observation_stats,
)
from gpbppo.networks.symmetry import NONE, resolve_symmetry
from gpbppo.ppo.config import FIXED, PPOConfig
from gpbppo.ppo.losses import clipped_surrogate, gae, normalize, scalarize
from gpbppo.ppo.state import Minibatch, Relabel, RewardStats, RunnerState, Transition
from gpbppo.preferences import make_sampler, validate_preference

METRIC_NAMES = (
    "charts/episodic_return",
    "charts/episodic_length",
    "charts/episodes",
    "charts/learning_rate",
    "losses/policy_loss",
    "losses/value_loss",
    "losses/entropy",
    "losses/approx_kl",
    "losses/old_approx_kl",
    "losses/clipfrac",
    "losses/explained_variance",
)


def explained_variance(values: jax.Array, returns: jax.Array) -> jax.Array:
    """CleanRL's ``losses/explained_variance``: ``1 - var(returns - values) / var(returns)``
    over the whole batch (any shape, e.g. ``(T, N)``); 1 is a perfect critic, 0 no better
    than a constant, and it can go negative. The trainer passes the vector critic's values and
    GAE's return targets scalarised by each step's preference (``w . V``, ``w . G``: the
    quantities the policy's advantage is made of), in the reward scale the critic learns
    (normalised when ``normalize_rewards``). Where the returns do not vary it is 0 (CleanRL
    gives NaN, which the divergence check on ``losses/*`` would take for a blow-up)."""
    var_returns = jnp.var(returns)
    ratio = jnp.var(returns - values) / jnp.where(var_returns > 0, var_returns, 1.0)
    return jnp.where(var_returns > 0, 1.0 - ratio, 0.0)


def memory_bytes() -> int | None:
    """The memory of the device the trainer runs on: an accelerator's own (its allocator's
    limit), else the host's physical memory; None where neither can be read."""
    device = jax.devices()[0]
    if device.platform != "cpu":
        stats = device.memory_stats() or {}
        return stats.get("bytes_limit")
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


def check_rollout_memory(config: PPOConfig, observation_shape: tuple[int, ...]) -> None:
    """Refuse, with a ``ValueError`` naming the fields, a config whose rollout alone cannot fit
    in the device's memory (``memory_bytes``): ``num_envs x num_steps`` transitions each hold
    two float32 observations (the one acted on and the one reached). That is a lower bound of
    what an update allocates, so a config refused here could never have trained; without the
    check, XLA's allocation fails or the system kills the process, with no word of why."""
    available = memory_bytes()
    transitions = config.num_envs * config.num_steps
    needed = transitions * 2 * 4 * int(np.prod(observation_shape))
    if available is not None and needed > available:
        raise ValueError(
            f"config: the rollout of num_envs x num_steps = {config.num_envs:,} x "
            f"{config.num_steps:,} transitions needs at least {needed / 2**30:,.1f} GiB, more "
            f"than the {available / 2**30:,.1f} GiB of this device's memory; lower num_envs "
            "or num_steps"
        )


@dataclass(frozen=True, eq=False)
class PPO:
    """The trainer for one configuration; its methods are pure functions of JAX values.

    Building one validates ``config`` against the environment (the number of objectives of a
    fixed preference included): the trainer's one check of its inputs.
    """

    config: PPOConfig
    env: Any  # a JAX environment (``AutoReset``) or, for ``HostPPO``, a ``HostEnvSpec``
    env_params: Any  # the JAX environment's params; None on the host path
    network: ActorCritic | MLPActorCritic

    rollout: ClassVar[str] = JAX  # the environment kind (``EnvKind.rollout``) this class steps

    def __post_init__(self):
        self.config.validate(self.env.num_objectives)
        check_rollout_memory(self.config, self.env.observation_shape)
        self.sample_symmetry  # noqa: B018 -- refuses a group the environment does not keep

    @classmethod
    def create(cls, config: PPOConfig) -> PPO:
        """This trainer for ``config``: its environment built once, its network, the config
        validated. ``ValueError`` if the environment is not of the kind this class steps
        (``ppo.factory.make_trainer`` picks the class for any config)."""
        kind = env_kind(config.env_id, config.rollout)
        if kind.rollout != cls.rollout:
            raise ValueError(
                f"{config.env_id} is stepped in {kind.rollout}, not in {cls.rollout} as "
                f"{cls.__name__} steps it: build its trainer with gpbppo.ppo.make_trainer"
            )
        loaded = load_env(config.env_id, config.rollout, config.observe_time)
        return cls(
            config, loaded.env, loaded.params, make_network(config, loaded.env, loaded.params)
        )

    def close(self) -> None:
        """Release the environments: nothing to do for JAX ones (``HostPPO`` closes its own)."""

    # ------------------------------------------------------------ optimiser
    @property
    def optimizer(self) -> optax.GradientTransformation:
        c = self.config
        steps = c.num_updates * c.num_epochs * c.num_minibatches
        lr = optax.linear_schedule(c.learning_rate, 0.0, steps) if c.anneal_lr else c.learning_rate
        return optax.chain(
            optax.clip_by_global_norm(c.max_grad_norm),
            optax.adam(lr, eps=1e-5),
        )

    def learning_rate(self, update: jax.Array) -> jax.Array:
        c = self.config
        if not c.anneal_lr:
            return jnp.asarray(c.learning_rate, jnp.float32)
        return c.learning_rate * (1.0 - update / c.num_updates)

    # ------------------------------------------------------ sample symmetry
    @cached_property
    def sample_symmetry(self) -> str:
        """The group ``config.sample_symmetry`` names on this environment ("auto" resolved by
        ``networks.symmetry.largest_symmetry``); ``ValueError`` for one it does not keep."""
        return resolve_symmetry(
            self.config.sample_symmetry, self.env, self.env_params, "sample_symmetry"
        )

    @cached_property
    def sample_maps(self) -> tuple[tuple, np.ndarray] | None:
        """The elements of ``sample_symmetry`` on this grid and their action permutations
        ``(G, A)``; None for "none" (the thesis' loss)."""
        if self.sample_symmetry == NONE:  # also for vector observations, which have none
            return None
        elements = group(self.sample_symmetry, *self.env.observation_shape[:2])
        directions = self.env.action_directions
        return elements, np.stack([action_permutation(g, directions) for g in elements])

    def map_batch(self, key: jax.Array, batch: Minibatch) -> Minibatch:
        """``batch`` with each transition's observation and action mapped by an element of
        ``sample_symmetry`` drawn at random (``networks.map_samples``); the rest kept."""
        elements, permutations = self.sample_maps
        index = jax.random.randint(key, batch.action.shape[:1], 0, len(elements))
        obs, action = map_samples(batch.obs, batch.action, index, elements, permutations)
        return batch.replace(obs=obs, action=action)

    # ---------------------------------------------------------- preferences
    @property
    def fixed(self) -> bool:
        """Standard PPO: every environment keeps one preference (``config.preference_mode``)."""
        return self.config.preference_mode == FIXED

    def sample_preferences(self, key: jax.Array) -> jax.Array:
        """``(num_envs, K)`` fresh preferences from ``config.sampling`` (GPB PPO)."""
        n, k = self.config.num_envs, self.env.num_objectives
        return make_sampler(self.config.sampling, k)(key, (n,))

    def initial_preferences(self, key: jax.Array, preference=None) -> jax.Array:
        """``(num_envs, K)``: sampled (GPB PPO), or the fixed preference in every row, which is
        ``config.preference`` (validated with the trainer) unless ``preference`` is given
        (validated here: several fixed preferences share one trainer in ``init_many``)."""
        c, k = self.config, self.env.num_objectives
        if not self.fixed:
            if preference is not None:
                raise ValueError(
                    "a preference is given, but this trainer samples them (GPB PPO): set "
                    "config.preference for standard PPO"
                )
            return self.sample_preferences(key)
        w = c.preference if preference is None else validate_preference(preference, k)
        return jnp.broadcast_to(jnp.asarray(np.asarray(w, np.float32)), (c.num_envs, k))

    # ----------------------------------------------------------------- init
    def init(self, key: jax.Array, preference=None) -> RunnerState:
        """A fresh run. ``preference`` overrides standard PPO's fixed preference.

        One compiled program (``_init``), the same values as op by op. Why: run op by op, the
        env resets, the preference sampler and the optimiser state were dozens of small
        programs compiled again in every process (7 s of a warm-cache ``gpbppo train`` start
        on the loaded 2-core machine); one program loads from the persistent cache."""
        # an override is checked here, on the host; the program gets the rows it makes
        preferences = None if preference is None else self.initial_preferences(None, preference)
        return self._init(key, preferences)

    @cached_property
    def _init(self):
        return jax.jit(self._fresh_runner)

    def _fresh_runner(self, key: jax.Array, preferences: jax.Array | None) -> RunnerState:
        """``init``'s traced body; ``preferences (num_envs, K)``, or None: the config's own."""
        c, k = self.config, self.env.num_objectives
        key, net_key, reset_key, pref_key = jax.random.split(key, 4)
        params = init_params(self.network, net_key, self.env.observation_shape)
        obs, env_state = self.init_envs(reset_key)
        zeros = jnp.zeros((c.num_envs,), jnp.float32)
        if preferences is None:
            preferences = self.initial_preferences(pref_key)
        return RunnerState(
            params=params,
            opt_state=self.optimizer.init(params),
            env_state=env_state,
            obs=obs,
            preference=preferences,
            episodes_since_resample=jnp.zeros((c.num_envs,), jnp.int32),
            episode_return=zeros,
            episode_rewards=jnp.zeros((c.num_envs, k), jnp.float32),
            episode_length=jnp.zeros((c.num_envs,), jnp.int32),
            reward_stats=RewardStats(
                mean=jnp.zeros(()), var=jnp.ones(()), count=jnp.asarray(1e-4), discounted=zeros
            ),
            key=key,
            update=jnp.zeros((), jnp.int32),
        )

    def init_envs(self, key: jax.Array) -> tuple[jax.Array, Any]:
        """First observations ``(num_envs, ...)`` and states of the envs."""
        keys = jax.random.split(key, self.config.num_envs)
        return jax.vmap(self.env.reset, in_axes=(0, None))(keys, self.env_params)

    def init_many(self, keys: jax.Array, preferences=None) -> RunnerState:
        """Runs stacked along a leading axis, initialised one by one (see ``init_params``)."""
        prefs = [None] * len(keys) if preferences is None else list(preferences)
        if len(prefs) != len(keys):
            raise ValueError(f"{len(keys)} keys but {len(prefs)} preferences")
        runs = [self.init(k, p) for k, p in zip(keys, prefs, strict=True)]
        return jax.tree.map(lambda *xs: jnp.stack(xs), *runs)

    # -------------------------------------------------------------- rollout
    def policy_step(
        self, params: dict, obs: jax.Array, preference: jax.Array, key: jax.Array
    ) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Sample actions for a batch of observations: ``(action (N,) or (N, A), log_prob
        (N,), value (N, K))``, from the network's action distribution (``distributions``)."""
        dist_params, value = self.network.apply(params, obs, preference)
        dist = action_distribution(self.network, dist_params)
        action = dist.sample(key)
        return action, dist.log_prob(action), value

    def record(
        self,
        runner: RunnerState,
        acted: tuple[jax.Array, jax.Array, jax.Array],
        stepped: tuple[jax.Array, ...],
        pref_key: jax.Array,
    ) -> tuple[RunnerState, Transition]:
        """The bookkeeping of one rollout step, whichever path stepped the envs.

        ``acted = policy_step(...)``; ``stepped = (obs, reward, terminated, truncated,
        final_obs)`` of a same-step auto-resetting vector env. Returns the runner at the next
        observation (episode sums, preference resampling) and the step's ``Transition``.
        """
        c = self.config
        action, log_prob, value = acted
        obs, reward, terminated, truncated, final_obs = stepped
        done = terminated | truncated

        episode_return = runner.episode_return + scalarize(reward, runner.preference)
        episode_rewards = runner.episode_rewards + reward
        episode_length = runner.episode_length + 1
        transition = Transition(
            obs=runner.obs,
            action=action,
            log_prob=log_prob,
            value=value,
            reward=reward,
            preference=runner.preference,
            terminated=terminated,
            done=done,
            next_obs=final_obs,
            episode_return=episode_return,
            episode_rewards=episode_rewards,
            episode_length=episode_length,
        )
        # each env draws a fresh preference after every `resample_every` finished episodes
        # (with a fixed preference there is nothing to draw: the rows stay as they are)
        count = runner.episodes_since_resample + done.astype(jnp.int32)
        resample = count >= c.resample_every
        preference = runner.preference
        if not self.fixed:
            fresh = self.sample_preferences(pref_key)
            preference = jnp.where(resample[:, None], fresh, preference)
        runner = runner.replace(
            obs=obs,
            preference=preference,
            episodes_since_resample=jnp.where(resample, 0, count),
            episode_return=jnp.where(done, 0.0, episode_return),
            episode_rewards=jnp.where(done[:, None], 0.0, episode_rewards),
            episode_length=jnp.where(done, 0, episode_length),
        )
        return runner, transition

    def _env_step(self, runner: RunnerState, _) -> tuple[RunnerState, Transition]:
        """One step of the JAX rollout: act, step every env (auto-reset), record."""
        key, act_key, step_key, pref_key = jax.random.split(runner.key, 4)
        acted = self.policy_step(runner.params, runner.obs, runner.preference, act_key)
        obs, env_state, reward, terminated, truncated, final_obs = self.env.step_autoreset_batch(
            jax.random.split(step_key, self.config.num_envs),
            runner.env_state,
            acted[0],
            self.env_params,
        )
        runner = runner.replace(env_state=env_state, key=key)
        return self.record(runner, acted, (obs, reward, terminated, truncated, final_obs), pref_key)

    def _normalize_rewards(
        self, stats: RewardStats, traj: Transition
    ) -> tuple[RewardStats, jax.Array]:
        """Scale reward vectors by the running std of the discounted scalarised return."""

        def accumulate(discounted, inputs):
            scalar_reward, done = inputs
            discounted = discounted * self.config.gamma + scalar_reward
            return jnp.where(done, 0.0, discounted), discounted

        scalar = scalarize(traj.reward, traj.preference)  # (T, N)
        discounted, returns = jax.lax.scan(accumulate, stats.discounted, (scalar, traj.done))
        batch_mean, batch_var, batch_count = returns.mean(), returns.var(), returns.size
        delta = batch_mean - stats.mean
        total = stats.count + batch_count
        mean = stats.mean + delta * batch_count / total
        m2 = (
            stats.var * stats.count
            + batch_var * batch_count
            + delta**2 * stats.count * batch_count / total
        )
        stats = RewardStats(mean=mean, var=m2 / total, count=total, discounted=discounted)
        return stats, traj.reward / jnp.sqrt(stats.var + 1e-8)

    def by_minibatch(self, fn, *rollout: jax.Array):
        """``fn`` over a rollout's arrays ``(T, N, ...)`` one minibatch-sized chunk at a time,
        its outputs back in ``(T, N, ...)``: the conv trunk's activations for the whole rollout
        do not stay in cache, and one big pass was measured slower per sample."""
        c = self.config
        steps, envs = rollout[0].shape[:2]
        chunks = tuple(x.reshape(-1, c.minibatch_size, *x.shape[2:]) for x in rollout)
        out = jax.lax.map(lambda xs: fn(*xs), chunks)
        return jax.tree.map(lambda x: x.reshape(steps, envs, *x.shape[2:]), out)

    def values(self, params: dict, obs: jax.Array, preference: jax.Array) -> jax.Array:
        """Critic values ``(T, N, K)`` of a whole rollout's observations ``(T, N, H, W, C)``."""
        return self.by_minibatch(lambda o, w: self.network.apply(params, o, w)[1], obs, preference)

    def log_probs_and_values(
        self, params: dict, obs: jax.Array, preference: jax.Array, action: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """``(log_prob (T, N), values (T, N, K))`` of a rollout's actions and observations under
        ``preference (T, N, K)``."""

        def chunk(chunk_obs, chunk_preference, chunk_action):
            dist_params, values = self.network.apply(params, chunk_obs, chunk_preference)
            dist = action_distribution(self.network, dist_params)
            return dist.log_prob(chunk_action), values

        return self.by_minibatch(chunk, obs, preference, action)

    def relabel(
        self, params: dict, traj: Transition, rewards: jax.Array, others: jax.Array
    ) -> Relabel:
        """A rollout ``traj (T, N, ...)`` scored under other preferences ``others (M, N, K)``,
        each held for the whole rollout (as a preference is held over episodes): arm (c) of the
        ablation, learning from the vector critic what the played actions were worth under
        other preferences (``batch`` draws ``config.relabel_preferences`` of them per env).

        The actions were chosen under the played preference ``w``, so under another ``w'`` the
        rollout is off-policy: the advantages and value targets are V-trace's (``losses.gae``
        with ``rho = min(1, pi(a|s, w') / pi(a|s, w))``, both of the acting ``params``), with the
        critic's ``V(s, w')``. ``rewards`` are the rollout's reward vectors as GAE sees them
        (normalised when ``normalize_rewards``). Returns leading axes ``(T, N, M)``.
        """
        c, k = self.config, self.env.num_objectives
        steps, envs = traj.done.shape

        def under(other: jax.Array) -> Relabel:
            preference = jnp.broadcast_to(other, (steps, envs, k))
            log_prob, values = self.log_probs_and_values(params, traj.obs, preference, traj.action)
            next_values = self.values(params, traj.next_obs, preference)
            importance = jnp.minimum(1.0, jnp.exp(log_prob - traj.log_prob))
            advantages, targets = gae(
                rewards,
                values,
                next_values,
                traj.terminated,
                traj.done,
                c.gamma,
                c.gae_lambda,
                importance,
            )
            return Relabel(
                preference=preference,
                log_prob=log_prob,
                advantage=scalarize(advantages, preference),
                target=targets,
            )

        relabels = jax.lax.map(under, others)  # leading M
        return jax.tree.map(lambda x: jnp.moveaxis(x, 0, 2), relabels)

    # --------------------------------------------------------------- losses
    def surrogate_and_value_loss(
        self,
        params: dict,
        obs: jax.Array,
        action: jax.Array,
        preference: jax.Array,
        old_log_prob: jax.Array,
        advantage: jax.Array,
        target: jax.Array,
    ):
        """The clipped policy loss and the value loss of transitions ``(B, ...)`` under
        ``preference (B, K)``; also the new log-probabilities, the fraction clipped and the
        action distribution (for the entropy)."""
        c = self.config
        dist_params, values = self.network.apply(params, obs, preference)
        dist = action_distribution(self.network, dist_params)
        log_prob = dist.log_prob(action)
        advantage = normalize(advantage) if c.normalize_advantages else advantage
        policy_loss, clipfrac = clipped_surrogate(log_prob, old_log_prob, advantage, c.clip_eps)
        if c.value_loss == "vector":
            value_loss = 0.5 * jnp.mean((values - target) ** 2)
        else:
            value_loss = 0.5 * jnp.mean(
                (scalarize(values, preference) - scalarize(target, preference)) ** 2
            )
        return policy_loss, value_loss, log_prob, clipfrac, dist

    def loss(self, params: dict, batch: Minibatch) -> tuple[jax.Array, dict]:
        c = self.config
        policy_loss, value_loss, log_prob, clipfrac, dist = self.surrogate_and_value_loss(
            params,
            batch.obs,
            batch.action,
            batch.preference,
            batch.log_prob,
            batch.advantage,
            batch.target,
        )
        if batch.relabel is not None:
            # the same transitions under M other preferences (``relabel``): every (transition,
            # preference) pair weighs the same in the policy and value losses
            m = batch.relabel.log_prob.shape[1]
            flat = lambda x: x.reshape(-1, *x.shape[2:])  # noqa: E731  (B, M, ...) -> (B M, ...)
            repeat = lambda x: jnp.repeat(x, m, axis=0)  # noqa: E731
            relabel_policy, relabel_value, _, _, _ = self.surrogate_and_value_loss(
                params,
                repeat(batch.obs),
                repeat(batch.action),
                flat(batch.relabel.preference),
                flat(batch.relabel.log_prob),
                flat(batch.relabel.advantage),
                flat(batch.relabel.target),
            )
            policy_loss = (policy_loss + m * relabel_policy) / (1 + m)
            value_loss = (value_loss + m * relabel_value) / (1 + m)
        entropy = jnp.mean(dist.entropy())
        total = policy_loss + c.vf_coef * value_loss - c.ent_coef * entropy
        log_ratio = log_prob - batch.log_prob
        approx_kl = jnp.mean(jnp.exp(log_ratio) - 1.0 - log_ratio)
        old_approx_kl = jnp.mean(-log_ratio)  # CleanRL's first estimator, logged beside it
        return total, {
            "losses/policy_loss": policy_loss,
            "losses/value_loss": value_loss,
            "losses/entropy": entropy,
            "losses/approx_kl": approx_kl,
            "losses/old_approx_kl": old_approx_kl,
            "losses/clipfrac": clipfrac,
        }

    def minibatch_step(
        self, carry: tuple[dict, optax.OptState], minibatch: Minibatch
    ) -> tuple[tuple[dict, optax.OptState], dict]:
        """One gradient step on one minibatch: ``(params, opt_state) -> (params', opt_state')``."""
        params, opt_state = carry
        grads, info = jax.grad(self.loss, has_aux=True)(params, minibatch)
        updates, opt_state = self.optimizer.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), info

    # --------------------------------------------------------------- update
    def collect(self, runner: RunnerState) -> tuple[RunnerState, Minibatch, dict]:
        """Roll out ``num_steps`` steps and compute GAE: the update's batch ``(batch_size, ...)``
        and the rollout's metrics (finished episodes' returns)."""
        runner, traj = jax.lax.scan(self._env_step, runner, None, self.config.num_steps)
        return self.batch(runner, traj)

    def batch(self, runner: RunnerState, traj: Transition) -> tuple[RunnerState, Minibatch, dict]:
        """A rollout ``traj (T, N, ...)`` -> the update's batch, with GAE and the metrics."""
        c = self.config
        reward_stats, rewards = runner.reward_stats, traj.reward
        if c.normalize_rewards:
            reward_stats, rewards = self._normalize_rewards(reward_stats, traj)
        next_values = self.values(runner.params, traj.next_obs, traj.preference)
        advantages, targets = gae(
            rewards, traj.value, next_values, traj.terminated, traj.done, c.gamma, c.gae_lambda
        )  # (T, N, K): per-objective; w . A_vec is the scalarised GAE
        relabel = None
        if c.relabel_preferences:
            # its own key, split only here: runs without relabelling keep their random streams
            key, relabel_key = jax.random.split(runner.key)
            runner = runner.replace(key=key)
            others = make_sampler(c.sampling, self.env.num_objectives)(
                relabel_key, (c.relabel_preferences, c.num_envs)
            )
            relabel = self.relabel(runner.params, traj, rewards, others)
        batch = Minibatch(
            obs=traj.obs,
            action=traj.action,
            log_prob=traj.log_prob,
            preference=traj.preference,
            advantage=scalarize(advantages, traj.preference),
            target=targets,
            relabel=relabel,
        )
        batch = jax.tree.map(lambda x: x.reshape(c.batch_size, *x.shape[2:]), batch)
        episodes = traj.done.sum()
        metrics = {
            "charts/episodes": episodes,
            "charts/episodic_return": (traj.episode_return * traj.done).sum()
            / jnp.maximum(episodes, 1),
            "charts/episodic_length": (traj.episode_length * traj.done).sum()
            / jnp.maximum(episodes, 1),
            "charts/objective_rewards": (traj.episode_rewards * traj.done[..., None]).sum((0, 1))
            / jnp.maximum(episodes, 1),
        }
        metrics["losses/explained_variance"] = explained_variance(
            scalarize(traj.value, traj.preference), scalarize(targets, traj.preference)
        )
        return runner.replace(reward_stats=reward_stats), batch, metrics

    def learn(self, runner: RunnerState, batch: Minibatch) -> tuple[RunnerState, dict]:
        """``num_epochs`` epochs of minibatch steps on ``batch``; the loss metrics.

        With ``normalize_observations`` the observation statistics (in the parameters, not
        trained) take in the batch's observations after the epochs: the rollout, GAE and the
        epochs all standardise with the same statistics, so the first epoch's probability
        ratios start at 1."""
        c = self.config

        def epoch(carry, key):
            epoch_batch = batch
            if self.sample_maps is not None:
                # its own key, split only here: runs without it keep their random streams
                key, map_key = jax.random.split(key)
                epoch_batch = self.map_batch(map_key, batch)
            order = jax.random.permutation(key, c.batch_size)
            minibatches = jax.tree.map(
                lambda x: x[order].reshape(c.num_minibatches, c.minibatch_size, *x.shape[1:]),
                epoch_batch,
            )
            return jax.lax.scan(self.minibatch_step, carry, minibatches)

        key, epoch_key = jax.random.split(runner.key)
        (params, opt_state), info = jax.lax.scan(
            epoch, (runner.params, runner.opt_state), jax.random.split(epoch_key, c.num_epochs)
        )
        metrics = {name: value.mean() for name, value in info.items()}
        metrics["charts/learning_rate"] = self.learning_rate(runner.update)
        if c.normalize_observations:
            params = update_observation_stats(params, batch.obs)
        runner = runner.replace(
            params=params, opt_state=opt_state, key=key, update=runner.update + 1
        )
        return runner, metrics

    def update(self, runner: RunnerState, _=None) -> tuple[RunnerState, dict]:
        """One PPO update: roll out, compute GAE, run the epochs. Returns scalar metrics."""
        runner, batch, rollout_metrics = self.collect(runner)
        runner, metrics = self.learn(runner, batch)
        return runner, {**rollout_metrics, **metrics}

    def update_many(self, runners: RunnerState, _=None) -> tuple[RunnerState, dict]:
        """``update`` for runs stacked on a leading axis, with the same results as its vmap.

        On accelerators the runs are vmapped. On CPU they are mapped one after another inside
        the one program: a single run's batch-128 convolutions already keep the cores busy,
        and vmapping cost copies and batched-matmul layouts (measured 0.81x of sequential
        runs vmapped, 0.90x with only the rollout vmapped; see ``benchmarks/many_runs.py``).
        """
        if jax.default_backend() == "cpu":
            return jax.lax.map(self.update, runners)
        return jax.vmap(self.update)(runners)

    # ---------------------------------------------------------------- loops
    @cached_property
    def _run(self):
        scan = lambda runner, n: jax.lax.scan(self.update, runner, None, n)  # noqa: E731

        def scan_many(runners, n):
            runners, metrics = jax.lax.scan(self.update_many, runners, None, n)
            return runners, jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), metrics)  # runs first

        return jax.jit(scan, static_argnums=1), jax.jit(scan_many, static_argnums=1)

    def run(self, runner: RunnerState, num_updates: int) -> tuple[RunnerState, dict]:
        """``num_updates`` updates as one compiled scan; metrics stacked ``(num_updates, ...)``."""
        return self._run[0](runner, num_updates)

    def run_many(self, runners: RunnerState, num_updates: int) -> tuple[RunnerState, dict]:
        """``run`` over runs stacked on a leading axis (seeds and/or fixed preferences), in one
        compiled program (``update_many``); metrics stacked ``(runs, num_updates, ...)``."""
        return self._run[1](runners, num_updates)


def make_train(config: PPOConfig):
    """``train(key) -> (RunnerState, metrics)``: the whole training run as one pure function."""
    if not env_kind(config.env_id, config.rollout).is_jax:
        raise ValueError(
            f"{config.env_id} is stepped on the host, which cannot be part of one compiled "
            "function: train it with gpbppo.training.train"
        )
    ppo = PPO.create(config)

    def train(key: jax.Array) -> tuple[RunnerState, dict]:
        return jax.lax.scan(ppo.update, ppo.init(key), None, config.num_updates)

    return train
