"""Start-up: ``import gpbppo`` / ``gpbppo.cli`` import no JAX (the Gymnasium ids are registered
by string entry points), and JAX's persistent compilation cache lets a second process load the
programs the first compiled. (tests/conftest.py gives the rest of the suite one cache in pytest's
temporary folder; the tests here use folders of their own.)"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from gpbppo import compilation_cache
from gpbppo.compilation_cache import ENV_VAR

HEAVY = ("jax", "jaxlib", "flax", "optax", "scipy", "pandas", "matplotlib", "torch")


def _env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """This environment without a JAX cache setting of the developer's, plus ``extra``."""
    jax_vars = ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS")
    return {**{k: v for k, v in os.environ.items() if k not in jax_vars}, **(extra or {})}


def _python(code: str, env: dict[str, str] | None = None, timeout: int = 600) -> str:
    """Run ``code`` in a fresh interpreter; its stdout (stripped). ``env`` adds variables."""
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout, env=_env(env)
    )
    assert result.returncode == 0, result.stderr
    return result.stdout.strip()


# --- importing ------------------------------------------------------------------------------


def test_importing_the_cli_imports_no_jax_and_registers_the_gymnasium_ids():
    code = f"""
import json, sys
import gpbppo.cli
heavy = sorted(m for m in sys.modules if m.split(".")[0] in {HEAVY!r})
ids = []
if "gymnasium" in sys.modules:
    import gymnasium
    ids = sorted(i for i in gymnasium.registry if i.startswith("gpbppo/"))
print(json.dumps({{"heavy": heavy, "ids": ids}}))
"""
    out = json.loads(_python(code))
    assert out["heavy"] == []
    pytest.importorskip("gymnasium")
    assert out["ids"] == ["gpbppo/gather-2obj-v0", "gpbppo/gather-3obj-v0"]


@pytest.mark.parametrize(
    "argv, code",
    [(["--help"], 0), (["train", "--help"], 0), (["train", "--steps", "abc"], 2)],
    ids=["help", "train help", "bad steps"],
)
def test_help_and_argument_errors_import_no_jax(argv, code, tmp_path):
    """They end before the command runs, so neither JAX nor the compilation cache is touched."""
    script = f"""
import os, sys
from gpbppo.cli import main
try:
    main({argv!r})
except SystemExit as exit_:
    print(exit_.code, "jax" in sys.modules, "JAX_COMPILATION_CACHE_DIR" in os.environ)
"""
    out = _python(script, {ENV_VAR: str(tmp_path / "cache")})
    assert out.splitlines()[-1] == f"{code} False False"
    assert not (tmp_path / "cache").exists()


def test_the_light_registration_matches_the_registry():
    """The names repeated in gym_registration (to import no JAX) are the registry's."""
    from gpbppo.envs import gym_registration
    from gpbppo.envs.registry import PRESETS, VERSION

    assert tuple(PRESETS) == gym_registration.PRESET_NAMES
    assert gym_registration.VERSION == VERSION
    module, name = gym_registration.ENTRY_POINT.split(":")
    gym_env = pytest.importorskip(module)
    assert getattr(gym_env, name).__name__ == name
    assert gym_registration.gymnasium_id("gather-3obj") == "gpbppo/gather-3obj-v0"


# --- where the cache lives ---------------------------------------------------------------------


@pytest.mark.skipif(sys.platform != "linux", reason="XDG_CACHE_HOME is the Linux convention")
def test_the_cache_folder_is_under_the_users_cache_directory(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert compilation_cache.default_dir() == tmp_path / "gpbppo" / "jax"
    assert compilation_cache.cache_dir() == tmp_path / "gpbppo" / "jax"
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "elsewhere"))
    assert compilation_cache.cache_dir() == tmp_path / "elsewhere"
    for off in ("0", "off", "False", " no "):
        monkeypatch.setenv(ENV_VAR, off)
        assert compilation_cache.cache_dir() is None


def test_turned_off_enable_changes_nothing(monkeypatch):
    """In this process JAX is imported: enable() must not touch its config when off. (The
    suite's own cache folder, set by tests/conftest.py, is taken away for the test.)"""
    import jax

    monkeypatch.setenv(ENV_VAR, "0")
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    suites = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", None)
    try:
        assert compilation_cache.enable() is None
        assert jax.config.jax_compilation_cache_dir is None
    finally:
        jax.config.update("jax_compilation_cache_dir", suites)


def test_enable_before_jax_sets_its_variables_and_leaves_a_users_own(tmp_path):
    code = """
import os, sys
from gpbppo.compilation_cache import enable
folder = enable()
assert "jax" not in sys.modules
import jax
print(folder, jax.config.jax_compilation_cache_dir,
      jax.config.jax_persistent_cache_min_compile_time_secs)
"""
    ours, theirs = tmp_path / "ours", tmp_path / "theirs"
    out = _python(code, {ENV_VAR: str(ours)}).split()
    assert out == [str(ours), str(ours), str(compilation_cache.MIN_COMPILE_TIME_SECS)]
    assert ours.is_dir()
    env = {ENV_VAR: str(ours), "JAX_COMPILATION_CACHE_DIR": str(theirs)}
    assert _python(code, env).split()[:2] == [str(theirs), str(theirs)]


def test_enable_after_jax_has_compiled_still_caches_the_next_programs(tmp_path):
    """The Python API: training.train calls enable() once JAX is imported and may have
    compiled already; JAX looks for its cache folder at each compile until it has one."""
    code = """
import jax, jax.numpy as jnp
from gpbppo.compilation_cache import enable
jax.jit(lambda x: x * 2)(jnp.ones(3)).block_until_ready()  # compiled without a cache
print(enable())
jax.jit(lambda x: jnp.sin(x) @ x.T)(jnp.ones((64, 64))).block_until_ready()
"""
    folder = tmp_path / "cache"
    env = {ENV_VAR: str(folder), "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"}
    assert _python(code, env) == str(folder)
    assert [p.name for p in folder.iterdir() if p.name.startswith("jit__lambda")]


# --- a second process loads what the first compiled --------------------------------------------

TINY_TRAIN = [
    "train",
    "--env",
    "gather-2obj",
    "--steps",
    "512",  # 8 updates of 4 x 16 steps: one chunk, one compile of the train chunk
    "--num-envs",
    "4",
    "--quiet",
    *("--set", "num_steps=16", "--set", "num_minibatches=2", "--set", "num_epochs=2"),
    *("--set", "conv_features=[8]", "--set", "trunk_features=16", "--set", "head_features=16"),
]


def _entries(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir() if p.name.endswith("-cache")}


def test_a_second_training_process_loads_every_program_from_the_cache(tmp_path):
    """``gpbppo train`` fills the cache (through the variables: JAX is not imported yet when
    the CLI enables it); the same training in a new process then compiles nothing: every
    program is a cache hit, none is written again. Every program is cached here (minimum
    compile time 0), so which ones pass the threshold cannot vary between the runs."""
    folder = tmp_path / "cache"
    env = {ENV_VAR: str(folder), "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"}
    first = subprocess.run(
        [sys.executable, "-m", "gpbppo.cli", *TINY_TRAIN, "--out", str(tmp_path / "a")],
        capture_output=True,
        text=True,
        timeout=600,
        env=_env(env),
    )
    assert first.returncode == 0, first.stderr
    written = _entries(folder)
    assert any(name.startswith("jit_") for name in written)

    code = f"""
import collections, json
import jax.monitoring
from gpbppo.cli import main
events = collections.Counter()
jax.monitoring.register_event_listener(lambda event, **kw: events.update([event]))
assert main({[*TINY_TRAIN, "--out", str(tmp_path / "b")]!r}) == 0
print(json.dumps(events))
"""
    events = json.loads(_python(code, env).splitlines()[-1])
    assert events.get("/jax/compilation_cache/cache_hits", 0) >= len(written)
    assert events.get("/jax/compilation_cache/cache_misses", 0) == 0  # nothing written again
    assert _entries(folder) == written
    a = (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()
    b = (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()
    strip = [
        {k: v for k, v in json.loads(line).items() if k != "charts/SPS"} for line in a + b
    ]  # the same numbers from the loaded programs
    assert strip[: len(a)] == strip[len(a) :]


# --- start-up work ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "preference",
    # the sampled case runs the Dirichlet sampler op by op: slow (~90 s on the loaded machine)
    [
        pytest.param(None, marks=pytest.mark.slow, id="GPB PPO"),
        pytest.param((0.25, 0.75), id="standard PPO"),
    ],
)
def test_ppo_init_is_one_program_with_the_values_op_by_op_gives(preference):
    """``PPO.init`` compiled (one program to load from the cache) makes the runner state its
    body run op by op (as ``init`` ran before) makes, bit for bit, for sampled and for fixed
    preferences; one program whatever the key and the fixed preference."""
    import jax
    import numpy as np

    from gpbppo.ppo import PPOConfig
    from gpbppo.ppo.train import PPO

    fixed = {} if preference is None else {"preference": (1.0, 0.0)}
    config = PPOConfig(env_id="gather-2obj", num_envs=4, conv_features=(8,), **fixed)
    ppo = PPO.create(config.replace(trunk_features=16, head_features=16))
    key = jax.random.PRNGKey(7)
    compiled = ppo.init(key, preference)
    rows = None if preference is None else ppo.initial_preferences(None, preference)
    op_by_op = ppo._fresh_runner(key, rows)  # not jitted: each op its own program
    leaves = jax.tree_util.tree_leaves_with_path(compiled)
    assert len(leaves) == len(jax.tree.leaves(op_by_op))
    for (path, a), b in zip(leaves, jax.tree.leaves(op_by_op), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=str(path))
    if preference is not None:  # the override, not the config's (1, 0)
        np.testing.assert_array_equal(compiled.preference, np.tile(preference, (4, 1)))
    ppo.init(jax.random.PRNGKey(8), preference)
    assert ppo._init._cache_size() == 1


def test_training_commands_ask_for_one_blas_thread_before_jax_unless_the_user_chose(monkeypatch):
    from gpbppo.cli.train import one_blas_thread

    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "3")
    one_blas_thread()
    assert os.environ["OPENBLAS_NUM_THREADS"] == "3"
    code = """
import os, sys
from gpbppo.cli import main
main(["train", "--env", "gather-2obj", "--out", " "])  # refused after the command's imports
print(os.environ.get("OPENBLAS_NUM_THREADS"), "jax" in sys.modules)
"""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=600, env=env
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["1", "True"]
