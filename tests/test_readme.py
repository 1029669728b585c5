"""The README's Python example runs as printed (with a smaller budget): training, reloading,
acting on the environment as the policy sees it, evaluation against the optimum, and the
inference and alignment that follow it."""

import os
from functools import partial
from pathlib import Path

import gpbppo

README = Path(__file__).resolve().parents[1] / "README.md"

# the printed budgets, and what a test affords (each must be in the README: the test fails if
# the example changes so that it no longer says them)
SMALLER = {
    "total_steps=400_000": "total_steps=4096",
    "num_episodes=1000": "num_episodes=20",
    "num_episodes=10": "num_episodes=3",
}


# ... and the budgets of what the example leaves to a default: the episodes ``align`` plays per
# alignment (500) and per preference of the max-min rule's front (100 at each of 101
# preferences, most of the test's time when it kept them: 83 of its 195 s on 2 loaded cores)
ALIGN_EPISODES, FRONT_EPISODES = 20, 4


def python_blocks(section: str) -> list[str]:
    text = README.read_text(encoding="utf-8").split(f"## {section}\n", 1)[1].split("\n## ", 1)[0]
    return [part.split("```", 1)[0] for part in text.split("```python\n")[1:]]


def test_the_python_api_example_runs(tmp_path, monkeypatch):
    blocks = python_blocks("Python API")
    assert len(blocks) >= 2  # training and evaluation; inference and alignment
    code = "\n".join(blocks[:2])
    for printed, smaller in SMALLER.items():
        assert printed in code, printed
        code = code.replace(printed, smaller)
    monkeypatch.chdir(tmp_path)  # its run directory, runs/demo, goes under the test's folder
    smaller = partial(gpbppo.align, episodes=ALIGN_EPISODES, front_episodes=FRONT_EPISODES)
    monkeypatch.setattr(gpbppo, "align", smaller)
    namespace: dict = {}
    exec(compile(code, str(README), "exec"), namespace)  # noqa: S102 - the README's own code
    assert (tmp_path / "runs" / "demo" / "run.json").is_file()
    assert namespace["policy"].config.preset == "aligned"
    assert namespace["estimate"].preference.shape == (2,)
    assert os.listdir(tmp_path) == ["runs"]
