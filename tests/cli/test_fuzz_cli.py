"""Property-based fuzzing of every command's numeric and text arguments (hypothesis): a bad
value is refused with one line on stderr and exit status 2, never a traceback, and before any
work starts (the cases run in process, against runs that were never trained).

Each command's options are listed with what they accept; the generated values are hostile
numbers (``inf``, ``nan``, ``1e400``, ``1e20``, ``2^63``, fractions, negatives), arbitrary
text and huge integers, and a value the option would accept is discarded (``assume``), so
nothing trains. ``test_report_counts`` prints how many inputs each command was given.
"""

from __future__ import annotations

import math
from collections import Counter

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from test_bad_inputs import run_case, untrained_run

from gpbppo.preferences import parse_preference

COUNTS: Counter = Counter()
EXAMPLES = 40  # per command: about a minute for the module on 2 busy cores
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,  # nothing written outside pytest's temporary folders
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

HOSTILE = st.sampled_from(
    [
        "inf",
        "-inf",
        "Infinity",
        "nan",
        "NaN",
        "1e400",
        "-1e400",
        "1e20",
        "1e9",
        "9223372036854775808",
        "18446744073709551616",
        "-1",
        "-0.5",
        "0",
        "1.5",
        "",
        " ",
        "1e",
        "0x10",
        "٣",
        "½",
        "1,2",
        "[1]",
        "{}",
        "null",
        '"1"',
        "7" * 5000,
    ]
)
VALUES = st.one_of(
    HOSTILE,
    st.text(max_size=24),
    st.integers(min_value=2**31, max_value=2**80).map(str),
    st.integers(max_value=-1).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)


def in_range(value: str, low: float, high: float, integral: bool) -> bool:
    """Whether a value lies in an option's documented range."""
    try:
        number = float(value)
    except ValueError:
        return False
    if not math.isfinite(number) or not low <= number <= high:
        return False
    return not integral or number == int(number)


def would_run(option: str, value: str, spec) -> bool:
    """Whether ``option=value`` is a value the command accepts (so it would start work): the
    documented range of a number; for ``--set`` / ``--grid`` the config's own check (a field
    value that parses and validates); every entry of a ``--ref-point`` vector."""
    if option.startswith(("--set=", "--grid=")):
        from gpbppo.cli.fields import parse_value, split_values
        from gpbppo.ppo import PPOConfig

        name = option.split("=", 1)[1]
        texts = split_values(value) if option.startswith("--grid=") else [value]
        try:
            for text in texts:
                PPOConfig(**{name: parse_value(name, text)}).validate()
        except (ValueError, TypeError):
            return False
        return True
    if option == "--ref-point":
        return all(in_range(part, *spec) for part in value.split(","))
    return in_range(value, *spec)


INT, FLOAT = True, False
TINY = math.ulp(0.0)  # the smallest number > 0
# command -> (argv before the option, {option: (low, high, integral)})
COMMANDS = {
    "train": (
        ["train", "--out", "{tmp}/t"],
        {
            "--steps": (512, 2**31 - 1, INT),
            "--num-envs": (1, 4096, INT),
            "--seed": (0, 2**32 - 1, INT),
            "--lr": (TINY, 1e308, FLOAT),
            "--eval-every": (0, 2**31 - 1, INT),
            "--eval-weights": (1, 10_000, INT),
            "--eval-episodes": (1, 100_000, INT),
        },
    ),
    "train --set": (
        ["train", "--out", "{tmp}/t"],
        {
            "--set=gamma": None,
            "--set=num_steps": None,
            "--set=max_grad_norm": None,
            "--set=trunk_features": None,
            "--set=resample_every": None,
            "--set=anneal_lr": None,  # the config's own check decides (would_run)
            "--set=mlp_features": None,
        },
    ),
    "quickstart": (
        ["quickstart", "--out", "{tmp}/q"],
        {
            "--steps": (1, 2**31 - 1, INT),
            "--episodes": (1, 100_000, INT),
            "--seed": (0, 2**32 - 1, INT),
        },
    ),
    "evaluate": (
        ["evaluate", "{run2}"],
        {
            "--episodes": (1, 100_000, INT),
            "--weights": (1, 10_000, INT),
            "--gamma": (0, 1, FLOAT),
            "--eum-weights": (0, 10_000, INT),
            "--seed": (0, 2**32 - 1, INT),
            "--ref-point": (-1e308, 1e308, FLOAT),
        },
    ),
    "optimum": (["optimum"], {"--episodes": (1, 100_000, INT), "--seed": (0, 2**32 - 1, INT)}),
    "play": (
        ["play", "{run2}", "--preference", "1,0"],
        {"--delay": (0, 10, FLOAT), "--seed": (0, 2**32 - 1, INT)},
    ),
    "eval": (
        ["eval", "region-shift", "{run2}", "--out", "{tmp}/e"],
        {
            "--episodes": (1, 100_000, INT),
            "--seed": (0, 2**32 - 1, INT),
            "--lookahead": (1, 1000, INT),
            "--rollouts": (1, 100, INT),
        },
    ),
    "record": (
        ["record", "{run2}", "--preference", "1,0", "--out", "{tmp}/d.npz"],
        {"--episodes": (1, 5000, INT), "--seed": (0, 2**32 - 1, INT)},
    ),
    "infer": (
        ["infer", "{run2}", "--demos", "{tmp}/missing.npz"],
        {"--grid-step": (0.001, 1, FLOAT), "--coarse-step": (0.001, 1, FLOAT)},
    ),
    "align": (
        ["align", "{run2}", "--experts", "{tmp}/missing.json"],
        {
            "--episodes": (1, 100_000, INT),
            "--front-episodes": (1, 10_000, INT),
            "--lookahead": (1, 1000, INT),
            "--rollouts": (1, 100, INT),
            "--seed": (0, 2**32 - 1, INT),
        },
    ),
    "explore": (["explore", "{run2}"], {"--port": (1, 65_535, INT)}),
    "sweep": (
        ["sweep", "--out", "{tmp}/s", "--backend", "local"],
        {
            "--steps": (1, 2**31 - 1, INT),
            "--seeds": (0, 2**32 - 1, INT),
            "--seeds-per-task": (1, 1024, INT),
            "--episodes": (1, 100_000, INT),
            "--num-cpus": (1, 4096, INT),
            "--cpus-per-task": (TINY, 4096, FLOAT),
            "--gpus-per-task": (0, 64, FLOAT),
            "--retries": (0, 100, INT),
            "--grid=num_epochs": None,
        },
    ),
    "reproduce": (
        ["reproduce", "exp1", "--out", "{tmp}/r", "--backend", "local"],
        {"--eval-blocks": (1, 5151, INT), "--seed": (0, 2**32 - 1, INT)},
    ),
}
# text arguments read by the command itself (after loading the run): a value it would accept
# is discarded; these cost a policy load each, so they get fewer examples
TEXT_OPTIONS = {
    "evaluate --preference": (["evaluate", "{run2}", "--episodes", "1", "--preference"], 2),
    "play --preference": (["play", "{run2}", "--quiet", "--preference"], 2),
    "record --preference": (["record", "{run2}", "--out", "{tmp}/d.npz", "--preference"], 2),
    "optimum --env": (["optimum", "--episodes", "1", "--env"], None),
}


@pytest.fixture(scope="module")
def paths(tmp_path_factory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("fuzz_cli")
    return {"tmp": str(root), "run2": str(untrained_run(root / "run2"))}


def check_refused(argv: list[str], command: str) -> None:
    COUNTS[command] += 1
    code, err = run_case(argv)
    lines = err.strip().splitlines()
    assert code == 2, (argv, err)
    assert len(lines) == 1 and "Traceback" not in err, (argv, err)
    assert lines[0].startswith("gpbppo"), lines[0]


@pytest.mark.parametrize("command", list(COMMANDS))
def test_bad_numbers_are_refused_on_one_line(command, paths):
    prefix, options = COMMANDS[command]

    @FUZZ
    @given(option=st.sampled_from(sorted(options)), value=VALUES)
    def refused(option, value):
        assume(not would_run(option, value, options[option]))
        assume("\x00" not in value)  # argv cannot hold a NUL byte
        argv = [part.format(**paths) for part in prefix]
        check_refused([*argv, f"{option}={value}"], command)

    refused()


@pytest.mark.parametrize("name", list(TEXT_OPTIONS))
def test_bad_text_arguments_are_refused_on_one_line(name, paths):
    prefix, objectives = TEXT_OPTIONS[name]

    @settings(FUZZ, max_examples=EXAMPLES // 3)
    @given(value=st.one_of(HOSTILE, st.text(max_size=16)))
    def refused(value):
        assume("\x00" not in value and not value.startswith("-"))
        if objectives is not None:
            try:
                parse_preference(value, objectives)
                assume(False)  # a good preference: the command would run
            except ValueError:
                pass
        else:
            assume(not value.startswith("gather"))
        argv = [part.format(**paths) for part in prefix]
        check_refused([*argv, value], name)

    refused()


def test_report_counts(capsys):
    """The generated inputs per command (for the closing note; the suite runs this last)."""
    with capsys.disabled():
        print("\nfuzzed command-line inputs:", dict(COUNTS), "total", sum(COUNTS.values()))
    assert sum(COUNTS.values()) > 0
