"""Expert demonstrations: state-action trajectories, their file format, and recording them.

File format (``.npz`` or ``.json``, the same keys in both):

- ``env_id``: str, the environment the demonstrations were made in (e.g. ``"gather-2obj"``);
- ``observations``: ``(E, T, H, W, C)`` the environment's observation before each action
  (``C = 2 + K`` binary layers, see ``gpbppo.envs.gathering``; a policy that observes time
  adds its time-to-go plane from the step, ``policy_observations``); JSON: nested lists;
- ``actions``: ``(E, T)`` integers in ``[0, 8)``;
- ``mask`` (optional): ``(E, T)`` booleans, ``false`` after an episode's end when episodes
  have different lengths (default: all steps valid);
- ``preference`` (optional): ``(K,)`` the preference the expert acted under, when known (it is
  never used by the inference; evaluation compares against it).

``load_demonstrations`` validates every field and says what is wrong, within bounds: only
these members of an ``.npz`` are read, each after its declared dtype and size were checked
(``gpbppo.bounded_io``; at most ``MAX_OBSERVATION_VALUES`` observation values), and a JSON file
is at most ``MAX_JSON_BYTES`` and 64 levels deep.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from gpbppo.bounded_io import FileFormatError, NpzArchive, parse_json, read_json
from gpbppo.envs.gathering.numpy_env import time_to_go
from gpbppo.envs.registry import canonical_id, make, portable_env_id, resolve_env_id
from gpbppo.evaluation.episodes import Actor, Constant, run_episodes
from gpbppo.files import atomic_write_bytes, atomic_write_text
from gpbppo.policy import Policy
from gpbppo.preferences import validate_preference

FORMATS = (".npz", ".json")
FIELDS = ("env_id", "observations", "actions", "mask", "preference")
# 128M values: 512 MiB as float32 (about 500k steps of gather-2obj); more is refused, not
# allocated. A .npz member's data is bounded by the same budget (uint8 observations).
MAX_OBSERVATION_VALUES = 1 << 27
MAX_NPZ_BYTES = 3 * MAX_OBSERVATION_VALUES  # observations as uint8 plus actions, mask, ...
MAX_JSON_BYTES = 64 << 20
MAX_ENV_ID_BYTES = 1 << 20  # an id, or a variant's definition as JSON text


@dataclass(frozen=True)
class Demonstrations:
    """``E`` episodes of ``T`` steps of one expert.

    Attributes:
        env_id: the environment's id.
        observations: ``(E, T, H, W, C)`` float32.
        actions: ``(E, T)`` int32.
        mask: ``(E, T)`` bool, which steps are real.
        preference: ``(K,)`` float32 the expert's preference if known, else ``None``.
    """

    env_id: str
    observations: np.ndarray
    actions: np.ndarray
    mask: np.ndarray
    preference: np.ndarray | None = None

    @property
    def num_episodes(self) -> int:
        return int(self.actions.shape[0])

    @property
    def num_transitions(self) -> int:
        return int(self.mask.sum())

    def subset(self, episodes) -> Demonstrations:
        """The demonstrations of the episodes at indices ``episodes``."""
        index = np.asarray(episodes, np.int64)
        return Demonstrations(
            self.env_id,
            self.observations[index],
            self.actions[index],
            self.mask[index],
            self.preference,
        )


def validate_demonstrations(
    env_id, observations, actions, mask=None, preference=None, source: str = "demonstrations"
) -> Demonstrations:
    """Build ``Demonstrations`` from raw fields, raising ``ValueError`` on anything malformed."""
    # an id, or a variant's whole definition (a dict: what save_demonstrations stores); a
    # malformed definition read from a file is that file's error, on one line
    try:
        env_id = canonical_id(resolve_env_id(env_id if isinstance(env_id, dict) else str(env_id)))
    except (TypeError, KeyError, ValueError) as err:
        raise ValueError(f"{source}: env_id {err}") from err
    env, _ = make(env_id)
    try:
        obs = np.asarray(observations, np.float32)
        act = np.asarray(actions)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{source}: observations and actions must be numeric arrays") from err
    if obs.size > MAX_OBSERVATION_VALUES:
        raise ValueError(
            f"{source}: {obs.size:,} observation values, over the limit of "
            f"{MAX_OBSERVATION_VALUES:,}; split the demonstrations"
        )
    if obs.ndim != 5 or obs.shape[2:] != env.observation_shape:
        raise ValueError(
            f"{source}: observations have shape {obs.shape}, expected (episodes, steps, "
            f"{', '.join(map(str, env.observation_shape))}) for {env_id}"
        )
    if act.shape != obs.shape[:2]:
        raise ValueError(
            f"{source}: actions have shape {act.shape}, expected {obs.shape[:2]} "
            "(one per observation)"
        )
    if act.size == 0:
        raise ValueError(f"{source}: no steps")
    # strings, complex numbers, nulls (object arrays) or booleans are not actions
    if act.dtype.kind not in "iuf" or (
        act.dtype.kind == "f" and not np.all(np.equal(np.mod(act, 1), 0))
    ):
        raise ValueError(f"{source}: actions must be integers, got {_describe(act)}")
    if act.min() < 0 or act.max() >= env.num_actions:
        raise ValueError(
            f"{source}: actions must lie in [0, {env.num_actions}), got {act.min()}..{act.max()}"
        )
    if not np.isin(obs, (0.0, 1.0)).all():
        raise ValueError(f"{source}: observations must be binary layers (0 or 1)")
    if mask is None:
        mask = np.ones(act.shape, bool)
    try:
        mask = np.asarray(mask)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{source}: mask must be an array of booleans") from err
    if mask.shape != act.shape:
        raise ValueError(f"{source}: mask has shape {mask.shape}, expected {act.shape}")
    if mask.dtype.kind not in "biuf" or not np.isin(mask, (0, 1)).all():
        raise ValueError(f"{source}: mask must be booleans")
    mask = mask.astype(bool)
    if not mask.any(axis=1).all():
        raise ValueError(f"{source}: every episode needs at least one valid step")
    if preference is not None:
        preference = validate_preference(
            preference, env.num_objectives, name=f"{source}: preference"
        )
    return Demonstrations(env_id, obs, act.astype(np.int32), mask, preference)


def _describe(values: np.ndarray) -> str:
    """What an array that should hold numbers holds instead, for a message."""
    kind = {"U": "text", "S": "bytes", "c": "complex numbers", "O": "nulls or mixed values"}
    return kind.get(values.dtype.kind, f"dtype {values.dtype}")


def save_demonstrations(path: str | Path, demos: Demonstrations) -> Path:
    """Write ``demos`` as ``.npz`` (compressed) or ``.json``, chosen by the suffix."""
    path = Path(path)
    if path.suffix not in FORMATS:
        raise ValueError(f"demonstrations file must end in {' or '.join(FORMATS)}, got {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    env = portable_env_id(demos.env_id)  # a variant's whole definition: loads in any process
    fields = {
        "env_id": json.dumps(env) if isinstance(env, dict) and path.suffix == ".npz" else env,
        "observations": demos.observations.astype(np.uint8),
        "actions": demos.actions,
        "mask": demos.mask,
    }
    if demos.preference is not None:
        fields["preference"] = demos.preference
    if path.suffix == ".npz":
        atomic_write_bytes(path, lambda handle: np.savez_compressed(handle, **fields))
    else:
        data = {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in fields.items()}
        atomic_write_text(path, json.dumps(data))
    return path


def load_demonstrations(path: str | Path) -> Demonstrations:
    """Read and validate a demonstrations file (``.npz`` or ``.json``)."""
    path = Path(path)
    if path.suffix not in FORMATS:
        raise ValueError(f"demonstrations file must end in {' or '.join(FORMATS)}, got {path}")
    if not path.is_file():
        raise ValueError(f"demonstrations file {path} does not exist")
    if path.suffix == ".npz":
        fields = _read_npz_fields(path)
    else:
        fields = read_json(path, "demonstrations file", MAX_JSON_BYTES)
    if not isinstance(fields, dict):
        raise ValueError(f"{path}: expected an object with env_id, observations, actions")
    missing = [k for k in ("env_id", "observations", "actions") if k not in fields]
    if missing:
        raise ValueError(f"{path}: missing field(s) {', '.join(missing)}")
    unknown = set(fields) - set(FIELDS)
    if unknown:
        raise ValueError(f"{path}: unknown field(s) {', '.join(sorted(unknown))}")
    return validate_demonstrations(
        fields["env_id"],
        fields["observations"],
        fields["actions"],
        fields.get("mask"),
        fields.get("preference"),
        source=str(path),
    )


def _read_npz_fields(path: Path) -> dict:
    """The fields of a demonstrations ``.npz``: only its known members are read, each after
    its declared dtype and size were checked (``bounded_io.NpzArchive``)."""
    with NpzArchive(path, "demonstrations file", MAX_NPZ_BYTES) as archive:
        unknown = set(archive) - set(FIELDS)
        if unknown:
            raise FileFormatError(f"{path}: unknown field(s) {', '.join(sorted(unknown))}")
        for name in archive:
            spec = archive.spec(name)
            text = name == "env_id"
            if text and (spec.dtype.kind not in "US" or spec.nbytes > MAX_ENV_ID_BYTES):
                raise archive.error(f"member env_id must be a short text, got {spec.dtype}")
            if not text and spec.dtype.kind not in "biuf":
                raise archive.error(
                    f"member {name} must hold real numbers, got {spec.dtype} "
                    f"({_describe(np.empty(0, spec.dtype))})"
                )
            if name == "observations" and math.prod(spec.shape) > MAX_OBSERVATION_VALUES:
                raise archive.error(
                    f"declares {math.prod(spec.shape):,} observation values {spec.shape}, over "
                    f"the limit of {MAX_OBSERVATION_VALUES:,}"
                )
        fields = {name: archive[name] for name in archive}
    if "env_id" in fields:
        text = str(fields["env_id"])  # a variant's definition is stored as JSON text
        fields["env_id"] = parse_json(text, f"{path}: env_id") if text.startswith("{") else text
    return fields


def policy_observations(policy: Policy, observations: np.ndarray) -> np.ndarray:
    """``(E, T, H, W, C')``: demonstrations' observations ``(E, T, H, W, C)`` as ``policy``
    sees them. A policy that observes time (``PPOConfig.observe_time``) sees one more plane,
    the time to go at each step (episodes start at step 0); others see them unchanged."""
    if not policy.config.observe_time:
        return observations
    steps = observations.shape[1]
    to_go = time_to_go(np.arange(steps), policy.env.time_horizon)  # (T,), as the env's, bitwise
    plane = np.broadcast_to(to_go[None, :, None, None, None], (*observations.shape[:-1], 1))
    return np.concatenate([observations, plane.astype(observations.dtype)], axis=-1)


def _observation_and_action(env, env_params, step):
    return step.observation, step.action.astype(jnp.int32)


def record_demonstrations(
    policy: Policy,
    preference,
    num_episodes: int,
    key: jax.Array,
    greedy: bool = False,
    horizon: int | None = None,
) -> Demonstrations:
    """Demonstrations of ``policy`` acting at ``preference`` for ``num_episodes`` episodes.

    The policy may be GPB PPO or standard PPO (whose network ignores nothing: it is simply
    trained at one preference, passed here as ``preference``). The true preference is stored.
    """
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    w = validate_preference(preference, policy.num_objectives)
    horizon = int(policy.env_params.max_steps) if horizon is None else int(horizon)
    episodes = run_episodes(
        Actor(policy.network, policy.params, greedy),
        policy.env,
        policy.env_params,
        Constant(jnp.asarray(w)),
        jax.random.split(key, num_episodes),
        horizon,
        _observation_and_action,
    )
    obs, actions = episodes.steps
    obs, actions = np.asarray(obs), np.asarray(actions)
    if policy.config.observe_time:  # the environment's layers, not the policy's
        obs = obs[..., :-1]
    return Demonstrations(policy.env_id, obs, actions, np.ones(actions.shape, bool), w)
