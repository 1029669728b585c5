import faulthandler
import gc
import importlib.util
import os
import site
import sys
import tempfile
from pathlib import Path

# no persistent compilation cache while the tests are collected (nothing written to the home
# directory); `isolated_home_and_temp` then turns it on in pytest's temporary folder, for this
# process and every process a test starts
os.environ["GPBPPO_COMPILATION_CACHE"] = "0"
# XLA:CPU's LLVM back end at optimisation level 1 (XLA's default is 3): the suite's programs are
# small and mostly run for moments, so compiling them is most of a test's time; level 1 compiles
# faster (benchmarks/suite_compile.py: tests/cli 1.21x), where level 0 made the learning test,
# which runs longest, slower. Before JAX is imported, so this process and every process a test
# starts (they inherit the variable) compile alike; a level already in XLA_FLAGS wins.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    flags = os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=1"
    os.environ["XLA_FLAGS"] = flags.strip()

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gpbppo import compilation_cache
from gpbppo.envs.gathering import EnvParams, EnvState, GatheringEnv, parse_layout
from gpbppo.networks import ActorCritic, init_params, layer_names
from gpbppo.policy import policy_from_params
from gpbppo.ppo import PPOConfig
from gpbppo.ppo.train import PPO
from gpbppo.scale.runner import release_compiled_programs

ROOT = Path(__file__).resolve().parents[1]

# a small network for policies built by hand in tests
SMALL_NET = dict(conv_features=(8,), trunk_features=16, head_features=16)

# a network and batch small enough for fast tests of the trainer's mechanics
TINY = dict(
    total_steps=4096,
    num_envs=4,
    num_steps=16,
    num_minibatches=2,
    num_epochs=2,
    conv_features=(8,),
    trunk_features=16,
    head_features=16,
)


def load_script(name: str):
    """The module ``scripts/NAME.py`` (the scripts are not a package), registered in
    ``sys.modules`` so that its dataclasses can find their module."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def scene(text: str, num_objectives: int = 2, max_steps: int = 25, items_per_objective: int = 1):
    """(env, params, state) from an ASCII scene: '#' wall, 'A' agent, digits items."""
    walls, agent, items = parse_layout(text)
    env = GatheringEnv(walls.shape[0], walls.shape[1], num_objectives, items_per_objective)
    params = EnvParams(
        walls=jnp.asarray(walls),
        max_steps=jnp.asarray(max_steps, jnp.int32),
        region_map=jnp.zeros(walls.shape, jnp.int32),
    )
    state = EnvState(
        agent_pos=jnp.asarray(agent, jnp.int32),
        items=jnp.asarray(items),
        time=jnp.zeros((), jnp.int32),
    )
    return env, params, state


@pytest.fixture(autouse=True, scope="session")
def isolated_home_and_temp(tmp_path_factory):
    """Every test, and every process it starts (the CLI in a subprocess, Ray workers), writes
    under pytest's temporary folder, never in the home directory or the system temp folder:
    HOME and the XDG folders (caches, Ray's auth token under ~/.ray, matplotlib's config),
    Ray's temp dir (RAY_TMPDIR, ``ray.init``'s default ``/tmp/ray``), W&B's folders and TMPDIR
    point into it. Ray's sockets need short paths (at most 107 bytes), so its folder sits at the
    base of pytest's: the run's base under pytest-xdist too, not the longer worker's folder inside
    it (Ray names each session by time and process, so workers cannot collide there)."""
    base = tmp_path_factory.getbasetemp()
    run_base = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    home = base / "home"
    folders = {
        "HOME": home,
        "XDG_CACHE_HOME": home / ".cache",
        "XDG_CONFIG_HOME": home / ".config",
        "XDG_DATA_HOME": home / ".local" / "share",
        "MPLCONFIGDIR": home / ".config" / "matplotlib",
        "RAY_TMPDIR": run_base / "ray",
        "WANDB_DIR": base / "wandb",
        "WANDB_CACHE_DIR": base / "wandb" / "cache",
        "WANDB_CONFIG_DIR": base / "wandb" / "config",
        "WANDB_DATA_DIR": base / "wandb" / "data",
        "TMPDIR": base / "tmp",
    }
    patch = pytest.MonkeyPatch()
    # installed browsers (playwright) and packages stay where the real home has them
    patch.setenv(
        "PLAYWRIGHT_BROWSERS_PATH",
        os.environ.get("PLAYWRIGHT_BROWSERS_PATH", os.path.expanduser("~/.cache/ms-playwright")),
    )
    patch.setenv("PYTHONUSERBASE", os.environ.get("PYTHONUSERBASE", site.getuserbase()))
    for name, folder in folders.items():
        folder.mkdir(parents=True, exist_ok=True)
        patch.setenv(name, str(folder))
    tempfile.tempdir = None  # tempfile reads TMPDIR again
    # One persistent compilation cache for the whole run: most tests build the same few small
    # trainers, and the CLI's subprocesses and Ray workers compile the same programs again; a
    # program compiled once is loaded by every later test and process (the executables are the
    # compiler's own, so no number changes; tests/test_startup.py checks that). It lives in
    # pytest's temporary folder, so each run starts empty and nothing outlives it. Under
    # pytest-xdist each worker has its own folder inside the run's: the cache sits beside them,
    # shared, as it already is by the CLI's subprocesses and Ray workers (an entry read while
    # another process still writes it fails to decompress: JAX warns and compiles it again).
    cache = run_base / "jax-cache"
    patch.setenv(compilation_cache.ENV_VAR, str(cache))
    compilation_cache.enable(cache)  # JAX is imported: this sets its config, not its variables
    # ... so JAX's own variables too, for processes that never call enable() (Ray workers)
    patch.setenv("JAX_COMPILATION_CACHE_DIR", str(cache))
    patch.setenv(
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", str(compilation_cache.MIN_COMPILE_TIME_SECS)
    )
    yield folders
    patch.undo()
    tempfile.tempdir = None


@pytest.fixture(autouse=True, scope="module")
def compiled_programs_released():
    """After each test module, drop JAX's compiled programs (as the task runner does after
    each task: ``scale.runner.release_compiled_programs`` says why). The suite builds hundreds
    of distinct programs in one process: without this, at ~94% of it the process reached
    ``vm.max_map_count`` and died inside a compile (SIGSEGV in CI, SIGABRT here). Programs a
    later module needs again load from the persistent compilation cache."""
    yield
    release_compiled_programs()
    gc.collect()


def reinstate_faulthandler(config: pytest.Config) -> None:
    """Put pytest's faulthandler back after ``ray.shutdown()``.

    ``ray.init`` installs Ray's own SIGSEGV/SIGABRT handlers in this process over
    faulthandler's, and shutting Ray down leaves them there: a later crash then ends the run
    with no traceback at all (Ray's handler writes to the log of a session that is gone).
    pytest keeps the stderr it reports to under a private key; without it this does nothing."""
    try:
        from _pytest.faulthandler import fault_handler_stderr_fd_key

        stderr = config.stash[fault_handler_stderr_fd_key]
    except (ImportError, KeyError):
        return
    faulthandler.disable()  # enable() alone is a no-op while the module thinks it is on
    faulthandler.enable(file=stderr)


@pytest.fixture
def key():
    return jax.random.PRNGKey(0)


def agent_of(state) -> tuple[int, int]:
    return tuple(int(v) for v in np.asarray(state.agent_pos))


def reading_policy(env_id="gather-2obj", beta=6.0, seed=0):
    """Logits ``beta * w`` on actions ``0..K-1`` and 0 elsewhere, for every observation."""
    config = PPOConfig(env_id=env_id, **SMALL_NET)
    ppo = PPO.create(config)
    params = init_params(ppo.network, jax.random.PRNGKey(seed), ppo.env.observation_shape)
    p = jax.tree.map(np.array, params)["params"]
    k, trunk = ppo.env.num_objectives, SMALL_NET["trunk_features"]
    names = layer_names(ppo.network)
    hidden_layer, output_layer = names["actor_hidden"], names["actor_output"]
    hidden = np.zeros_like(p[hidden_layer]["kernel"])
    hidden[trunk : trunk + k, :k] = np.eye(k)  # the raw preference, passed through the relu
    p[hidden_layer] = {"kernel": hidden, "bias": np.zeros_like(p[hidden_layer]["bias"])}
    logits = np.zeros_like(p[output_layer]["kernel"])
    logits[:k, :k] = beta * np.eye(k)
    p[output_layer] = {"kernel": logits, "bias": np.zeros_like(p[output_layer]["bias"])}
    params = {"params": jax.tree.map(jnp.asarray, p)}
    return policy_from_params(config, params, {"file": f"reading-{env_id}"})


def fixed_action_params(net_params, action):
    """Parameters of the 8-action, 2-objective ``ActorCritic`` whose actor always prefers
    ``action`` overwhelmingly."""
    head = layer_names(ActorCritic(num_actions=8, num_objectives=2))["actor_output"]
    p = jax.tree.map(lambda x: x, net_params)
    p["params"][head]["kernel"] = jnp.zeros_like(p["params"][head]["kernel"])
    p["params"][head]["bias"] = jnp.zeros(8).at[action].set(100.0)
    return p
