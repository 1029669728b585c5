"""Every bad input of issue 20, replayed: each ends in one line on stderr naming the problem and
exit status 2, never a traceback (``CASES``; ``scripts``-free: ``python
tests/cli/test_bad_inputs.py`` prints the table of cases and messages for the closing note).

The runs are written without training (an initial checkpoint, as ``train`` writes before its
first update), and every case is refused before any work starts, so the module runs in
seconds.
"""

from __future__ import annotations

import contextlib
import io
import json
import sys
import zipfile
from pathlib import Path

import jax
import numpy as np
import pytest
from conftest import TINY

from gpbppo.checkpoint import META_KEY, list_checkpoints, read_checkpoint
from gpbppo.cli import main
from gpbppo.ppo import PPOConfig
from gpbppo.ppo.factory import make_trainer
from gpbppo.run_dir import save_run_checkpoint, write_run_file

# conftest's tiny network, shorter: these runs only need to exist
TINY_NET = {**TINY, "total_steps": 512, "num_epochs": 1}


def untrained_run(out: Path, env_id: str = "gather-2obj", seed: int = 0, preference=None) -> Path:
    """A run directory as ``train`` leaves it before its first update: run.json and the
    initial checkpoint."""
    config = PPOConfig(env_id=env_id, preference=preference, **TINY_NET)
    runner = make_trainer(config).init(jax.random.PRNGKey(seed))
    save_run_checkpoint(out, config, seed, runner, keep=1)
    write_run_file(out, config, seed, 0)
    return out


def rewrite_checkpoint(source: Path, target: Path, meta=None, arrays=None, extra=None) -> Path:
    """``source``'s checkpoint written to ``target`` with its header replaced by ``meta``,
    arrays updated from ``arrays`` and ``extra`` raw archive members added."""
    old_meta, old_arrays = read_checkpoint(source)
    header = json.dumps(old_meta if meta is None else meta).encode()
    members = {**old_arrays, **(arrays or {}), META_KEY: np.frombuffer(header, np.uint8)}
    target.parent.mkdir(parents=True, exist_ok=True)
    np.savez(target, **members)
    if extra:
        with zipfile.ZipFile(target, "a", compression=zipfile.ZIP_DEFLATED) as archive:
            for name, data in extra.items():
                archive.writestr(name, data)
    return target


def run_with_checkpoint(root: Path, name: str, checkpoint: Path, good: Path) -> Path:
    """A run directory ``root/name`` whose only checkpoint is ``checkpoint`` (run.json copied
    from ``good``'s run)."""
    run = root / name
    (run / "checkpoints").mkdir(parents=True)
    (run / "run.json").write_text((good / "run.json").read_text())
    checkpoint.rename(run / "checkpoints" / list_checkpoints(good)[-1].name)
    return run


def npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def bomb_npz(path: Path, name: str, shape: tuple[int, ...]) -> Path:
    """An archive whose member ``name`` declares ``shape`` uint8 in its header and its zip
    entry but holds few bytes: a decompression bomb's profile, cheap to write."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "|u1", "fortran_order": False, "shape": shape}
    )
    data = header.getvalue()
    info = zipfile.ZipInfo(f"{name}.npy")
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr(info, data)
    # make the entry claim the size the header declares (the data never follows)
    raw = bytearray(path.read_bytes())
    size = len(data) + int(np.prod(shape))
    for signature, offset in ((b"PK\x03\x04", 22), (b"PK\x01\x02", 24)):
        at = raw.find(signature)
        raw[at + offset : at + offset + 4] = (size & 0xFFFFFFFF).to_bytes(4, "little")
    path.write_bytes(bytes(raw))
    return path


def demos_json(path: Path, **changes) -> Path:
    obs = np.zeros((1, 2, 8, 8, 4), int)
    obs[..., 0] = 1
    data = {"env_id": "gather-2obj", "observations": obs.tolist(), "actions": [[0, 1]]}
    data.update(changes)
    path.write_text(json.dumps(data))
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, str]:
    return make_files(tmp_path_factory.mktemp("bad_inputs"))


def make_files(root: Path) -> dict[str, str]:
    """The runs and hostile files the cases name, by placeholder, written under ``root``."""
    run2 = untrained_run(root / "run2")
    run3 = untrained_run(root / "run3", "gather-3obj")
    ppo2 = untrained_run(root / "ppo2", preference=(1.0, 0.0))
    good = list_checkpoints(run2)[-1]
    meta, _ = read_checkpoint(good)
    crafted = root / "crafted"
    paths = {"tmp": root, "run2": run2, "run3": run3, "ppo2": ppo2, "good": good}

    def header_case(name, **config_changes):
        config = {**meta["config"], **config_changes}
        for key in [k for k, v in config_changes.items() if v is ...]:
            del config[key]
        file = rewrite_checkpoint(good, crafted / f"{name}.npz", {**meta, "config": config})
        return run_with_checkpoint(root, name, file, run2)

    paths["huge_trunk"] = header_case("huge_trunk", trunk_features=200_000_000)
    paths["float_trunk"] = header_case("float_trunk", trunk_features=2e8)
    paths["string_gamma"] = header_case("string_gamma", gamma="abc")
    no_config = {k: v for k, v in meta.items() if k != "config"}
    file = rewrite_checkpoint(good, crafted / "no_config.npz", no_config)
    paths["no_config"] = run_with_checkpoint(root, "no_config", file, run2)
    no_seed = {k: v for k, v in meta.items() if k != "seed"}
    file = rewrite_checkpoint(good, crafted / "no_seed.npz", no_seed)
    paths["no_seed"] = run_with_checkpoint(root, "no_seed", file, run2)
    _, arrays = read_checkpoint(good)
    name = next(n for n in arrays if n.startswith("state/params/") and n.endswith("kernel"))
    paths["nan_params"] = rewrite_checkpoint(
        good, crafted / "nan.npz", arrays={name: np.full_like(arrays[name], np.nan)}
    )
    deep = b"[" * 100_000 + b"]" * 100_000
    paths["deep_header"] = crafted / "deep_header.npz"
    np.savez(paths["deep_header"], **{**arrays, META_KEY: np.frombuffer(deep, np.uint8)})
    paths["deep_run"] = run_with_checkpoint(
        root, "deep_run", rewrite_checkpoint(good, crafted / "for_deep_run.npz"), run2
    )
    (paths["deep_run"] / "run.json").write_text("[" * 100_000)
    # demonstrations
    demos = root / "demos"
    demos.mkdir()
    paths["demos_string"] = demos_json(demos / "string.json", actions=[["up", "down"]])
    paths["demos_complex"] = demos / "complex.npz"
    np.savez(
        paths["demos_complex"],
        env_id="gather-2obj",
        observations=np.zeros((1, 2, 8, 8, 4), np.uint8),
        actions=np.array([[1j, 2j]]),
    )
    paths["demos_null"] = demos_json(demos / "null.json", actions=[[None, None]])
    paths["demos_empty"] = demos / "empty.npz"
    np.savez(paths["demos_empty"])
    paths["demos_truncated"] = demos / "truncated.npz"
    np.savez_compressed(
        paths["demos_truncated"],
        env_id="gather-2obj",
        observations=np.ones((50, 25, 8, 8, 4), np.uint8),
        actions=np.zeros((50, 25), np.int32),
    )
    data = paths["demos_truncated"].read_bytes()
    paths["demos_truncated"].write_bytes(data[: len(data) // 2])
    paths["demos_deep"] = demos / "deep.json"
    paths["demos_deep"].write_bytes(b'{"actions": ' + deep + b"}")
    paths["demos_bomb"] = bomb_npz(demos / "bomb.npz", "observations", (2**31,))
    # experts
    for kind, value in (("int", 5), ("null", None), ("list", ["a.npz"])):
        path = demos / f"experts_{kind}.json"
        path.write_text(json.dumps({"experts": [{"name": "a", "demos": value}]}))
        paths[f"experts_{kind}"] = path
    # fronts
    paths["front_garbage"] = root / "garbage.csv"
    paths["front_garbage"].write_text("a,b\nzz,\x01\x02\nnot,a front,at all\n")
    paths["front_2obj"] = root / "front2.csv"
    paths["front_2obj"].write_text(
        "index,preference_0,preference_1,objective_0,objective_1\n0,1.0,0.0,5.0,0.0\n"
    )
    return {key: str(value) for key, value in paths.items()}


# (id, argv with {placeholders}, what the one line must say)
CASES: list[tuple[str, str, str]] = [
    # numbers: inf, 1e400, 1e20 and seeds >= 2^63 in every numeric option
    (
        "train --steps inf",
        "train --steps inf --out {tmp}/x",
        "--steps: expected a positive integer",
    ),
    ("train --steps 1e400", "train --steps 1e400 --out {tmp}/x", "--steps: expected a positive"),
    ("train --num-envs 1e20", "train --num-envs 1e20 --out {tmp}/x", "at most 4,096"),
    (
        "train --seed 2^63",
        "train --seed 9223372036854775808 --out {tmp}/x",
        "--seed: expected a seed in [0, 4294967295]",
    ),
    ("train --lr inf", "train --lr inf --out {tmp}/x", "--lr: expected a finite number > 0"),
    (
        "train --keep-every -1",
        "train --keep-every -1 --out {tmp}/x",
        "--keep-every: expected a number of steps >= 0",
    ),
    (
        "eval curve --preference 2,0",
        "eval curve {run2} --preference 2,0 --out {tmp}/e",
        "preference [2.0, 0.0] sums to 2; weights must sum to 1",
    ),
    (
        "evaluate --episodes inf",
        "evaluate {run2} --episodes inf",
        "--episodes: expected a number of episodes",
    ),
    ("evaluate --episodes 1e9", "evaluate {run2} --episodes 1e9", "in [1, 100000], got '1e9'"),
    (
        "evaluate --weights 1e20",
        "evaluate {run2} --weights 1e20",
        "--weights: expected a positive integer in [1, 10000]",
    ),
    (
        "eval front --episodes 1e20",
        "eval front {run2} --episodes 1e20 --out {tmp}/e",
        "in [1, 10000]",
    ),
    (
        "eval compare --seed inf",
        "eval compare {run2} --seed inf --out {tmp}/e",
        "--seed: expected a seed",
    ),
    (
        "eval region-shift --rollouts 1e400",
        "eval region-shift {run2} --rollouts 1e400 --out {tmp}/e",
        "--rollouts: expected a positive integer in [1, 100]",
    ),
    (
        "record --episodes inf",
        "record {run2} --preference 1,0 --episodes inf --out {tmp}/d.npz",
        "--episodes: expected a number of episodes",
    ),
    (
        "play --delay inf",
        "play {run2} --preference 1,0 --delay inf",
        "--delay: expected a number in [0, 10]",
    ),
    (
        "play --delay nan",
        "play {run2} --preference 1,0 --delay nan",
        "--delay: expected a number in [0, 10]",
    ),
    ("explore --port inf", "explore {run2} --port inf", "--port: expected a TCP port"),
    (
        "explore --port 70000",
        "explore {run2} --port 70000",
        "--port: expected a TCP port in [1, 65535]",
    ),
    (
        "sweep --grid num_epochs=inf",
        "sweep --grid num_epochs=inf --out {tmp}/s --backend local",
        "--grid num_epochs: expected a positive integer",
    ),
    (
        "reproduce --eval-blocks 1e20",
        "reproduce exp1 --eval-blocks 1e20 --out {tmp}/r --backend local",
        "--eval-blocks: expected a positive integer in [1, 5151]",
    ),
    # --set values of the wrong type, and degenerate settings
    (
        '--set gamma="abc"',
        'train --set gamma="abc" --out {tmp}/x',
        "--set gamma: expected a finite number",
    ),
    (
        "--set gamma=null",
        "train --set gamma=null --out {tmp}/x",
        "--set gamma: expected a finite number, got 'null'",
    ),
    (
        "--set gamma=[1]",
        "train --set gamma=[1] --out {tmp}/x",
        "--set gamma: expected a finite number",
    ),
    (
        "--set gae_lambda={}",
        "train --set gae_lambda={{}} --out {tmp}/x",
        "--set gae_lambda: expected a finite number",
    ),
    (
        "--set resample_every=1e20",
        "train --set resample_every=1e20 --out {tmp}/x",
        "at most 2,147,483,647",
    ),
    (
        '--set anneal_lr="false"',
        'train --set anneal_lr="false" --out {tmp}/x',
        "--set anneal_lr: expected true or false",
    ),
    (
        "--set max_grad_norm=0",
        "train --set max_grad_norm=0 --out {tmp}/x",
        "--set max_grad_norm: expected a finite number > 0",
    ),
    (
        "--set trunk_features=2e8",
        "train --set trunk_features=2e8 --out {tmp}/x",
        "at most 8,192 (a memory guard)",
    ),
    ("evaluate --gamma nan", "evaluate {run2} --gamma nan", "--gamma: expected a number in [0, 1]"),
    ("evaluate --gamma inf", "evaluate {run2} --gamma inf", "--gamma: expected a number in [0, 1]"),
    ("evaluate --gamma -1", "evaluate {run2} --gamma=-1", "--gamma: expected a number in [0, 1]"),
    (
        "evaluate --ref-point nan,nan",
        "evaluate {run2} --ref-point nan,nan",
        "--ref-point: expected comma-separated finite numbers",
    ),
    (
        "infer --grid-step 0",
        "infer {run2} --demos {demos_null} --grid-step 0",
        "--grid-step: expected a number in [0.001, 1]",
    ),
    (
        "infer 3-objective --grid-step 1e-4",
        "infer {run3} --demos {demos_null} --grid-step 1e-4",
        "--grid-step: expected a number in [0.001, 1]",
    ),
    (
        "infer --coarse-step nan",
        "infer {run2} --demos {demos_null} --coarse-step nan",
        "--coarse-step: expected auto, none or a number",
    ),
    # checkpoints and run headers
    (
        "checkpoint with trunk_features=200000000",
        "train --resume {huge_trunk}",
        "asks for a training state of",
    ),
    (
        "evaluate a trunk_features=200000000 header",
        "evaluate {huge_trunk}",
        "asks for a network of",
    ),
    (
        "checkpoint with trunk_features=2e8 (float)",
        "train --resume {float_trunk}",
        "trunk_features is 200000000.0, expected int",
    ),
    (
        "checkpoint header without config",
        "train --resume {no_config}",
        "has no config in its header",
    ),
    (
        "checkpoint header without seed",
        "train --resume {no_seed}",
        "has no valid seed in its header",
    ),
    (
        "checkpoint header with a string gamma",
        "train --resume {string_gamma}",
        "gamma is 'abc', expected float",
    ),
    (
        "checkpoint with NaN parameters (evaluate)",
        "evaluate {nan_params}",
        "holds non-finite values (NaN or infinity)",
    ),
    (
        "checkpoint with NaN parameters (infer)",
        "infer {nan_params} --demos {demos_null}",
        "holds non-finite values",
    ),
    ("checkpoint with a 100k-deep header", "evaluate {deep_header}", "nests deeper than 64 levels"),
    ("run.json 100k deep", "train --resume {deep_run}", "cannot be read"),
    # demonstrations
    (
        "demonstrations with string actions",
        "infer {run2} --demos {demos_string}",
        "actions must be integers, got text",
    ),
    (
        "demonstrations with complex actions",
        "infer {run2} --demos {demos_complex}",
        "member actions must hold real numbers",
    ),
    (
        "demonstrations with null actions",
        "infer {run2} --demos {demos_null}",
        "actions must be integers, got nulls",
    ),
    (
        "empty demonstrations .npz",
        "infer {run2} --demos {demos_empty}",
        "missing field(s) env_id, observations, actions",
    ),
    (
        "truncated demonstrations .npz",
        "infer {run2} --demos {demos_truncated}",
        "is not an .npz archive (or it is truncated)",
    ),
    (
        "100k-deep demonstrations JSON",
        "infer {run2} --demos {demos_deep}",
        "nests deeper than 64 levels",
    ),
    (
        "demonstrations declaring 2 GiB",
        "infer {run2} --demos {demos_bomb}",
        "over the limit of 134,217,728",
    ),
    # experts (gpbppo.alignment.align reads them)
    ("experts whose demos is an int", "align {run2} --experts {experts_int}", "demos"),
    ("experts whose demos is null", "align {run2} --experts {experts_null}", "demos"),
    ("experts whose demos is a list", "align {run2} --experts {experts_list}", "demos"),
    # fronts
    (
        "explore --front garbage",
        "explore {run2} --front {front_garbage}",
        "lacks the column(s) preference_0",
    ),
    (
        "explore --front of 2 objectives on a 3-objective run",
        "explore {run3} --front {front_2obj}",
        "lacks the column(s) preference_2",
    ),
    # baselines of another number of objectives
    (
        "eval compare with 2-objective baselines on a 3-objective run",
        "eval compare {run3} --ppo {ppo2} --episodes 1 --out {tmp}/c",
        "objectives",
    ),
]

# cases whose refusal belongs to a module this change does not own: they fail today and must
# start passing (strict) once that module checks its input
# cases still answered wrongly (strict xfail: a fix turns them into failures to remove here)
KNOWN_GAPS: dict[str, str] = {}


def run_case(argv: list[str], monkeypatch=None) -> tuple[int, str]:
    """``main(argv)`` in process: ``(exit status, stderr)``; the explorer's server is never
    started (a case that got that far fails)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exit_:
            code = exit_.code
    return code, err.getvalue()


@pytest.fixture
def no_server(monkeypatch):
    import uvicorn

    def refuse(*args, **kwargs):
        raise AssertionError("the explorer was started: its input was accepted")

    monkeypatch.setattr(uvicorn, "run", refuse)


@pytest.mark.parametrize(
    "case, template, message",
    [
        pytest.param(*case, marks=pytest.mark.xfail(reason=KNOWN_GAPS[case[0]], strict=True))
        if case[0] in KNOWN_GAPS
        else case
        for case in CASES
    ],
    ids=[case[0] for case in CASES],
)
def test_bad_input_is_one_line_and_exit_2(case, template, message, files, no_server):
    argv = [part.format(**files) for part in template.split()]
    code, err = run_case(argv)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert message in lines[0], lines[0]


def test_an_extra_compressed_member_is_never_read(files, tmp_path, monkeypatch):
    """A checkpoint with a 200 MB member beside the model loads reading the model alone."""
    from gpbppo.bounded_io import NpzArchive
    from gpbppo.policy import load_policy

    extra = {"huge.npy": npy_bytes(np.zeros(200 << 20, np.uint8))}
    file = rewrite_checkpoint(Path(files["good"]), tmp_path / "extra.npz", extra=extra)
    assert file.stat().st_size < 2 << 20  # compressed: the bomb's profile
    read = []
    original = NpzArchive.__getitem__
    monkeypatch.setattr(
        NpzArchive, "__getitem__", lambda self, name: read.append(name) or original(self, name)
    )
    policy = load_policy(file)
    assert "huge" not in read and all(
        name.startswith("state/params/") or name == META_KEY for name in read
    )
    assert policy.num_objectives == 2


def test_without_mujoco_the_environment_is_one_line(monkeypatch, tmp_path):
    gymnasium = pytest.importorskip("gymnasium")
    mo_gymnasium = pytest.importorskip("mo_gymnasium")

    def missing(env_id, **kwargs):
        raise gymnasium.error.DependencyNotInstalled(
            'MuJoCo is not installed, run `pip install "mujoco"`'
        )

    monkeypatch.setattr(mo_gymnasium, "make", missing)
    code, err = run_case(
        ["train", "--env", "mo-halfcheetah-v5", "--steps", "2048", "--out", str(tmp_path / "m")]
    )
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "pip install 'gpbppo[mujoco]'" in err


def test_a_bug_still_shows_its_traceback_with_a_hint(monkeypatch):
    import gpbppo.cli.optimum as optimum_module

    def broken(args):
        raise KeyError("a bug")

    monkeypatch.setattr(optimum_module, "cmd_optimum", broken)
    code, err = run_case(["optimum", "--episodes", "1"])
    assert code == 1 and "Traceback" in err and "KeyError" in err
    assert "internal error (a bug, not a bad input)" in err.strip().splitlines()[-1]


def table(files: dict[str, str]) -> str:
    """The cases and the line each now gets, as a Markdown table."""
    rows = ["| case | command | exit | message |", "|---|---|---|---|"]
    for case, template, _ in CASES:
        argv = [part.format(**files) for part in template.split()]
        code, err = run_case(argv)
        line = err.strip().splitlines()[-1] if err.strip() else ""
        for name, path in sorted(files.items(), key=lambda item: -len(item[1])):
            line = line.replace(path, f"{{{name}}}")
        command = " ".join(template.split()).replace("|", "\\|")
        line = line.replace("|", "\\|")
        rows.append(f"| {case} | `{command}` | {code} | {line} |")
    return "\n".join(rows)


if __name__ == "__main__":  # the table for the closing note
    import tempfile

    with tempfile.TemporaryDirectory() as root:
        print(table(make_files(Path(root))))
        sys.exit(0)


@pytest.mark.parametrize("many", ["train_seeds", "train_many"])
def test_stacked_training_takes_each_run_directory_lock(many, tmp_path):
    """``train_seeds`` / ``train_many`` are refused, before any work, when another process
    trains one of their run directories (the message names its PID)."""
    import subprocess

    from gpbppo import training
    from gpbppo.files import RunLocked

    held = tmp_path / "b"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time\n"
            "from gpbppo.files import run_lock\n"
            "with run_lock(sys.argv[1]):\n"
            "    print('held', flush=True)\n"
            "    time.sleep(120)\n",
            str(held),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        config = PPOConfig(**TINY_NET)
        outs = [tmp_path / "a", held]
        with pytest.raises(RunLocked, match=f"PID {holder.pid}"):
            if many == "train_seeds":
                training.train_seeds(config, [0, 1], outs, progress=False)
            else:
                training.train_many(config, [(1.0, 0.0), (0.0, 1.0)], 0, outs, progress=False)
        assert not (tmp_path / "a" / "checkpoints").exists()  # refused before any work
    finally:
        holder.kill()
        holder.wait()


def test_a_rollout_larger_than_the_devices_memory_is_one_line(monkeypatch, tmp_path):
    """Each field within its limit, the whole over the device's memory (here made 1 GiB):
    refused when the trainer is built, before any work, not by XLA's allocator or the OOM
    killer. 4,096 x 1,024 transitions of two 8x8x4 float32 observations: 8 GiB at least."""
    from gpbppo.ppo import train as trainer

    monkeypatch.setattr(trainer, "memory_bytes", lambda: 2**30)
    argv = ["train", "--num-envs", "4096", "--set", "num_steps=1024", "--steps", "4194304"]
    argv += ["--preset", "thesis"]  # the thesis' observation: 4 planes (observe_time adds one)
    code, err = run_case([*argv, "--out", str(tmp_path / "x")])
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert "4,096 x 1,024 transitions needs at least 8.0 GiB" in lines[0]
    assert "more than the 1.0 GiB of this device's memory" in lines[0]
    assert not list(tmp_path.glob("x/checkpoints/*"))
    monkeypatch.setattr(trainer, "memory_bytes", lambda: None)  # unknown: not refused
    assert trainer.check_rollout_memory(PPOConfig(num_envs=4096, num_steps=1024), (8, 8, 4)) is None
