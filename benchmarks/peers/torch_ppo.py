"""CleanRL-style PyTorch reference peer of ``gpbppo.ppo.PPO`` (GPB PPO, Table A.1 settings).

Used only by benchmarks: the same workload as the JAX trainer at its default ``PPOConfig``
(16 envs x 32 steps, 5 epochs x 4 minibatches, Adam 3e-4 decayed linearly to 0, gamma 0.995,
lambda 0.98, clip 0.1, entropy 0.01, value 0.5, grad-norm 0.5), the same network
(``gpbppo.networks.ActorCritic``), GPB preference sampling (each env draws w ~ Dirichlet(1) and
redraws after every 4 finished episodes), a vector critic trained on per-objective GAE targets,
and the scalarised advantage ``w . A_vec``. Environments are ``NumpyGathering`` (NumPy).

Usage:
    python benchmarks/peers/torch_ppo.py --throughput [--env gather-2obj gather-3obj] [--autocast]
    python benchmarks/peers/torch_ppo.py --check-learning [--autocast]
    (``--autocast``: the network's forward passes under ``torch.autocast("cpu",
    dtype=torch.bfloat16)``, PyTorch's own mixed precision: bf16 convolutions and matmuls,
    parameters, optimiser, losses and GAE in fp32 -- the peer of ``precision="bf16"``.)
    (``--threads N`` sets ``torch.set_num_threads``; by default torch's own choice is kept.
    On a 2-core machine shared with another busy process, torch's default of 2 OpenMP threads
    was measured ~20x slower than 1 thread; ``OMP_WAIT_POLICY=PASSIVE`` removes most of that.)
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections import deque
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
from torch.distributions.categorical import Categorical

from gpbppo.ppo import PPOConfig

try:
    from numpy_gathering import NumpyGathering
except ImportError:  # imported from elsewhere: the module sits next to this file
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from numpy_gathering import NumpyGathering


# The library's own config, so both sides run the same settings (Table A.1 defaults). This
# peer implements the defaults' choices: Dirichlet(1) sampling, vector value loss, no reward
# normalisation.
Config = PPOConfig


# ----------------------------------------------------------------------------- network
def layer_init(layer: nn.Module, std: float = np.sqrt(2), bias_const: float = 0.0) -> nn.Module:
    torch.nn.init.orthogonal_(layer.weight, std)
    torch.nn.init.constant_(layer.bias, bias_const)
    return layer


class Agent(nn.Module):
    """``gpbppo.networks.ActorCritic`` in PyTorch: obs ``(B, H, W, C)``, w ``(B, K)``.

    The observation is augmented with ``K`` constant preference planes, run through two 3x3
    "same" convolutions and a dense layer; the raw ``w`` is concatenated again before the actor
    head (-> 8 logits) and the vector critic head (-> ``K`` values).
    """

    def __init__(self, observation_shape: tuple[int, int, int], num_objectives: int, num_actions=8):
        super().__init__()
        self.observation_shape = tuple(observation_shape)
        h, w, c = observation_shape
        k = num_objectives
        self.trunk = nn.Sequential(
            layer_init(nn.Conv2d(c + k, 32, 3, padding=1)),
            nn.ReLU(),
            layer_init(nn.Conv2d(32, 32, 3, padding=1)),
            nn.ReLU(),
            nn.Flatten(),
            layer_init(nn.Linear(32 * h * w, 128)),
            nn.ReLU(),
        )
        self.actor = nn.Sequential(
            layer_init(nn.Linear(128 + k, 128)),
            nn.ReLU(),
            layer_init(nn.Linear(128, num_actions), std=0.01),
        )
        self.critic = nn.Sequential(
            layer_init(nn.Linear(128 + k, 128)),
            nn.ReLU(),
            layer_init(nn.Linear(128, k), std=1.0),
        )

    def features(self, obs: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        planes = w[:, None, None, :].expand(*obs.shape[:-1], w.shape[-1])
        x = torch.cat([obs, planes], dim=-1).permute(0, 3, 1, 2)  # NHWC -> NCHW
        return torch.cat([self.trunk(x), w], dim=-1)

    def forward(self, obs: torch.Tensor, w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(logits (B, A), values (B, K))``, float32 (under autocast the layers return
        bf16: the distribution, losses and GAE stay fp32, as in the JAX bf16 network; a no-op
        otherwise)."""
        x = self.features(obs, w)
        return self.actor(x).float(), self.critic(x).float()

    def get_value(self, obs: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        return self.critic(self.features(obs, w)).float()

    def get_action_and_value(self, obs, w, action=None):
        logits, values = self(obs, w)
        probs = Categorical(logits=logits)
        if action is None:
            action = probs.sample()
        return action, probs.log_prob(action), probs.entropy(), values


def load_flax_params(agent: Agent, params: dict) -> Agent:
    """Copy the parameters of a ``gpbppo.networks.ActorCritic`` (flax) into ``agent``.

    Flax's ``Conv3x3`` kernel is HWIO ``(3, 3, C, F)``; torch's is OIHW. The trunk's dense kernel reads the conv output flattened as (h, w, c), where
    ``nn.Flatten`` after NCHW convs gives (c, h, w).
    """
    p = params.get("params", params)
    conv1, conv2, dense = agent.trunk[0], agent.trunk[2], agent.trunk[5]

    def t(x) -> torch.Tensor:
        return torch.as_tensor(np.array(x, np.float32))

    with torch.no_grad():
        for conv, name in ((conv1, "Conv3x3_0"), (conv2, "Conv3x3_1")):
            hwio = np.asarray(p[name]["kernel"])
            conv.weight.copy_(t(hwio.transpose(3, 2, 0, 1)))
            conv.bias.copy_(t(p[name]["bias"]))
        kernel = np.asarray(p["Dense_0"]["kernel"])  # (H W C, 128)
        h, w, _ = agent.observation_shape
        chw = kernel.reshape(h, w, conv2.out_channels, -1).transpose(2, 0, 1, 3)
        dense.weight.copy_(t(chw.reshape(-1, kernel.shape[1]).T))
        dense.bias.copy_(t(p["Dense_0"]["bias"]))
        layers = (agent.actor[0], agent.actor[2], agent.critic[0], agent.critic[2])
        for layer, name in zip(layers, ("Dense_1", "Dense_2", "Dense_3", "Dense_4"), strict=True):
            layer.weight.copy_(t(np.asarray(p[name]["kernel"]).T))
            layer.bias.copy_(t(p[name]["bias"]))
    return agent


# ----------------------------------------------------------------------------- trainer
class Trainer:
    """One PPO run: the environments, the agent, the optimiser and the rollout storage.
    ``autocast``: every forward pass under ``torch.autocast("cpu", dtype=torch.bfloat16)``
    (backward passes follow autocast's casts; parameters and Adam stay fp32)."""

    def __init__(self, config: Config, seed: int = 0, autocast: bool = False):
        self.config = c = config
        self.autocast = autocast
        self.rng = np.random.default_rng(seed)
        torch.manual_seed(seed)
        self.envs = NumpyGathering(c.env_id, c.num_envs, seed)
        self.k = self.envs.num_objectives
        self.agent = Agent(self.envs.observation_shape, self.k, self.envs.num_actions)
        self.optimizer = torch.optim.Adam(self.agent.parameters(), lr=c.learning_rate, eps=1e-5)
        self.total_optimizer_steps = c.num_updates * c.num_epochs * c.num_minibatches
        self.optimizer_steps = 0
        self.updates = 0

        n, t, k = c.num_envs, c.num_steps, self.k
        shape = self.envs.observation_shape
        self.obs = torch.zeros((t, n, *shape))
        self.prefs = torch.zeros((t, n, k))
        self.actions = torch.zeros((t, n), dtype=torch.long)
        self.logprobs = torch.zeros((t, n))
        self.rewards = torch.zeros((t, n, k))
        self.dones = torch.zeros((t, n))
        self.values = torch.zeros((t, n, k))
        self.bootstrap = torch.zeros((t, n, k))  # value of the obs reached where done

        self.next_obs = torch.from_numpy(self.envs.reset())
        self.next_pref = torch.from_numpy(self.sample_preferences(n))
        self.episodes_since_resample = np.zeros(n, np.int64)
        self.episode_return = np.zeros(n, np.float32)
        self.recent_returns: deque[float] = deque(maxlen=200)  # finished episodes' returns

    def precision(self) -> contextlib.AbstractContextManager:
        """The forward passes' precision: bf16 autocast, or float32 (no context)."""
        if self.autocast:
            return torch.autocast("cpu", dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def sample_preferences(self, n: int) -> np.ndarray:
        return self.rng.dirichlet(np.ones(self.k), n).astype(np.float32)

    def learning_rate(self) -> float:
        c = self.config
        if not c.anneal_lr:
            return c.learning_rate
        frac = 1.0 - min(self.optimizer_steps / self.total_optimizer_steps, 1.0)
        return c.learning_rate * frac

    def rollout(self) -> None:
        c = self.config
        for step in range(c.num_steps):
            self.obs[step] = self.next_obs
            self.prefs[step] = self.next_pref
            with torch.no_grad(), self.precision():
                action, logprob, _, value = self.agent.get_action_and_value(
                    self.next_obs, self.next_pref
                )
            self.actions[step] = action
            self.logprobs[step] = logprob
            self.values[step] = value

            obs, reward, terminated, truncated, final_obs = self.envs.step(action.numpy())
            done = terminated | truncated
            self.rewards[step] = torch.from_numpy(reward)
            self.dones[step] = torch.from_numpy(done.astype(np.float32))
            if done.any():  # truncation bootstraps from the obs actually reached
                idx = torch.from_numpy(np.flatnonzero(done))
                with torch.no_grad(), self.precision():
                    final_value = self.agent.get_value(
                        torch.from_numpy(final_obs)[idx], self.next_pref[idx]
                    )
                keep = torch.from_numpy(~terminated[done]).float()[:, None]
                self.bootstrap[step, idx] = final_value * keep

            pref = self.next_pref.numpy()
            self.episode_return += (reward * pref).sum(-1)
            self.recent_returns.extend(self.episode_return[done].tolist())
            self.episode_return[done] = 0.0
            self.episodes_since_resample += done
            resample = self.episodes_since_resample >= c.resample_every
            if resample.any():
                pref = pref.copy()
                pref[resample] = self.sample_preferences(int(resample.sum()))
                self.episodes_since_resample[resample] = 0
            self.next_obs = torch.from_numpy(obs)
            self.next_pref = torch.from_numpy(pref)

    def advantages(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-objective GAE ``(T, N, K)`` and value targets (vector rewards and values)."""
        c = self.config
        with torch.no_grad():
            with self.precision():
                next_value = self.agent.get_value(self.next_obs, self.next_pref)
            advantages = torch.zeros_like(self.rewards)
            lastgaelam = torch.zeros_like(next_value)
            for t in reversed(range(c.num_steps)):
                nextvalues = next_value if t == c.num_steps - 1 else self.values[t + 1]
                done = self.dones[t][:, None]
                # where done the next row belongs to a new episode: use the final obs' value
                nextvalues = done * self.bootstrap[t] + (1.0 - done) * nextvalues
                delta = self.rewards[t] + c.gamma * nextvalues - self.values[t]
                lastgaelam = delta + c.gamma * c.gae_lambda * (1.0 - done) * lastgaelam
                advantages[t] = lastgaelam
        return advantages, advantages + self.values

    def update(self) -> dict[str, float]:
        """One PPO update: roll out, GAE, ``num_epochs`` epochs of minibatch steps."""
        c = self.config
        self.rollout()
        advantages, returns = self.advantages()
        b_obs = self.obs.reshape(c.batch_size, *self.envs.observation_shape)
        b_prefs = self.prefs.reshape(c.batch_size, self.k)
        b_actions = self.actions.reshape(-1)
        b_logprobs = self.logprobs.reshape(-1)
        b_advantages = (advantages * self.prefs).sum(-1).reshape(-1)  # w . A_vec
        b_returns = returns.reshape(c.batch_size, self.k)

        for _ in range(c.num_epochs):
            b_inds = torch.randperm(c.batch_size)
            for start in range(0, c.batch_size, c.minibatch_size):
                mb = b_inds[start : start + c.minibatch_size]
                with self.precision():
                    _, newlogprob, entropy, newvalue = self.agent.get_action_and_value(
                        b_obs[mb], b_prefs[mb], b_actions[mb]
                    )
                logratio = newlogprob - b_logprobs[mb]
                ratio = logratio.exp()
                with torch.no_grad():
                    approx_kl = ((ratio - 1) - logratio).mean()
                    clipfrac = ((ratio - 1.0).abs() > c.clip_eps).float().mean()

                mb_advantages = b_advantages[mb]
                if c.normalize_advantages:
                    mb_advantages = (mb_advantages - mb_advantages.mean()) / (
                        mb_advantages.std(correction=0) + 1e-8
                    )
                pg_loss1 = -mb_advantages * ratio
                pg_loss2 = -mb_advantages * torch.clamp(ratio, 1 - c.clip_eps, 1 + c.clip_eps)
                pg_loss = torch.max(pg_loss1, pg_loss2).mean()
                v_loss = 0.5 * ((newvalue - b_returns[mb]) ** 2).mean()  # mean over objectives
                entropy_loss = entropy.mean()
                loss = pg_loss - c.ent_coef * entropy_loss + v_loss * c.vf_coef

                self.optimizer.param_groups[0]["lr"] = self.learning_rate()
                self.optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(self.agent.parameters(), c.max_grad_norm)
                self.optimizer.step()
                self.optimizer_steps += 1

        self.updates += 1
        return {
            "losses/policy_loss": pg_loss.item(),
            "losses/value_loss": v_loss.item(),
            "losses/entropy": entropy_loss.item(),
            "losses/approx_kl": approx_kl.item(),
            "losses/clipfrac": clipfrac.item(),
            "charts/learning_rate": self.learning_rate(),
        }

    def run(self, num_updates: int) -> dict[str, float]:
        metrics: dict[str, float] = {}
        for _ in range(num_updates):
            metrics = self.update()
        return metrics


# ----------------------------------------------------------------------------- API
def train(
    env_id: str,
    total_steps: int,
    learning_rate: float = 3e-4,
    seed: int = 0,
    log_every: int = 0,
    autocast: bool = False,
    **overrides,
) -> Agent:
    """Train GPB PPO for ``total_steps`` env steps; ``overrides`` replace ``Config`` fields;
    ``autocast``: forward passes in bf16 autocast (``Trainer``)."""
    config = replace(
        Config(), env_id=env_id, total_steps=int(total_steps), learning_rate=learning_rate
    )
    config = replace(config, **overrides)
    trainer = Trainer(config, seed, autocast)
    start = time.perf_counter()
    for update in range(1, config.num_updates + 1):
        metrics = trainer.update()
        if log_every and update % log_every == 0:
            recent = list(trainer.recent_returns)
            steps = update * config.batch_size
            print(
                f"update {update}/{config.num_updates} steps {steps} "
                f"sps {steps / (time.perf_counter() - start):,.0f} "
                f"return {np.mean(recent) if recent else float('nan'):.3f} "
                f"entropy {metrics['losses/entropy']:.3f}",
                flush=True,
            )
    return trainer.agent


def train_throughput(
    env_id: str, updates: int = 40, repeats: int = 3, seed: int = 0, autocast: bool = False
) -> float:
    """Training steps/s at the default config: best of ``repeats`` timed calls of ``updates``
    updates after one warm-up call (as ``benchmarks/train_throughput.py`` does for JAX);
    ``autocast``: in bf16 autocast (``Trainer``)."""
    trainer = Trainer(Config(env_id=env_id), seed, autocast)
    trainer.run(updates)  # warm-up
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        trainer.run(updates)
        best = max(best, updates * trainer.config.batch_size / (time.perf_counter() - start))
    return best


def evaluate(
    agent: Agent, env_id: str, preferences: np.ndarray, episodes: int, seed: int = 0
) -> np.ndarray:
    """Scalarised undiscounted returns ``(P, episodes)``, actions sampled from the policy.

    All ``P * episodes`` episodes run as one batch of ``NumpyGathering`` envs for ``max_steps``
    steps (as ``gpbppo.evaluation.rollout.evaluate`` does).
    """
    prefs = np.atleast_2d(np.asarray(preferences, np.float32))
    envs = NumpyGathering(env_id, len(prefs) * episodes, seed)
    w = np.repeat(prefs, episodes, axis=0)
    w_t = torch.from_numpy(w)
    generator = torch.Generator().manual_seed(seed)
    obs = envs.reset()
    total = np.zeros((envs.num_envs, envs.num_objectives), np.float32)
    with torch.no_grad():
        for _ in range(envs.max_steps):
            logits, _ = agent(torch.from_numpy(obs), w_t)
            action = torch.multinomial(logits.softmax(-1), 1, generator=generator).squeeze(-1)
            obs, reward, _, _, _ = envs.step(action.numpy())
            total += reward
    return (total * w).sum(-1).reshape(len(prefs), episodes)


def random_returns(env_id: str, preferences: np.ndarray, episodes: int, seed: int = 0):
    """``(P, episodes)`` returns of a uniformly random policy."""
    prefs = np.atleast_2d(np.asarray(preferences, np.float32))
    envs = NumpyGathering(env_id, len(prefs) * episodes, seed)
    w = np.repeat(prefs, episodes, axis=0)
    rng = np.random.default_rng(seed + 1)
    envs.reset()
    total = np.zeros((envs.num_envs, envs.num_objectives), np.float32)
    for _ in range(envs.max_steps):
        _, reward, _, _, _ = envs.step(rng.integers(0, envs.num_actions, envs.num_envs))
        total += reward
    return (total * w).sum(-1).reshape(len(prefs), episodes)


# ----------------------------------------------------------------------------- CLI
CHECK_PREFERENCES = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]], np.float32)


def check_learning(autocast: bool = False) -> int:
    """The JAX library's CI learning check, on this peer: 0 if it passes."""
    start = time.perf_counter()
    agent = train(
        "gather-2obj", 300_000, learning_rate=1e-3, seed=0, log_every=100, autocast=autocast
    )
    train_s = time.perf_counter() - start
    trained = evaluate(agent, "gather-2obj", CHECK_PREFERENCES, 300, seed=1).mean(1)
    random = random_returns("gather-2obj", CHECK_PREFERENCES, 300, seed=1).mean(1)
    print(f"trained 300,000 steps in {train_s:.0f} s")
    for w, r, b in zip(CHECK_PREFERENCES, trained, random, strict=True):
        print(f"preference {w.tolist()}: return {r:.3f} (random policy {b:.3f})")
    ok = bool(np.all(trained > 1.2) and np.all(trained > 2 * random))
    print("learning check", "passed" if ok else "FAILED")
    return 0 if ok else 1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--throughput", action="store_true", help="training steps/s")
    parser.add_argument("--check-learning", action="store_true", help="the CI learning check")
    parser.add_argument("--env", nargs="+", default=["gather-2obj", "gather-3obj"])
    parser.add_argument("--updates", type=int, default=40)
    parser.add_argument(
        "--threads", type=int, default=None, help="torch.set_num_threads (default: torch's own)"
    )
    parser.add_argument(
        "--autocast",
        action="store_true",
        help='forward passes under torch.autocast("cpu", dtype=torch.bfloat16)',
    )
    args = parser.parse_args()
    if not (args.throughput or args.check_learning):
        parser.error("pass --throughput and/or --check-learning")
    if args.threads:
        torch.set_num_threads(args.threads)
    status = 0
    if args.throughput:
        mode = "bf16 autocast" if args.autocast else "fp32"
        print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {mode}")
        for env_id in args.env:
            sps = train_throughput(env_id, args.updates, autocast=args.autocast)
            print(
                f"{env_id}: {sps:,.0f} training steps/s "
                f"(best of 3 x {args.updates} updates after one warm-up call)"
            )
    if args.check_learning:
        status = check_learning(args.autocast)
    return status


if __name__ == "__main__":
    sys.exit(main())
