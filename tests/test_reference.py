"""The thesis' figures the reports print beside ours are docs/spec.md's tables, as data."""

import re
from pathlib import Path

import pytest

from gpbppo.preferences import SELECTED_PREFERENCES
from gpbppo.reference import thesis_gpb

SPEC = Path(__file__).resolve().parents[1] / "docs" / "spec.md"


def spec_table(title: str) -> dict[tuple[float, ...], tuple[float, float]]:
    """``{preference: (standard PPO, GPB PPO)}`` read from the spec's table under ``title``."""
    after = SPEC.read_text(encoding="utf-8").split(title, 1)[1].splitlines()[1:]
    rows = [line for line in after[: after.index("", 2) + 1] if line.startswith("|")]
    header, ppo, gpb = rows[0], rows[2], rows[3]
    prefs = [tuple(float(v) for v in p.split(",")) for p in re.findall(r"\[([^\]]+)\]", header)]
    means = [[float(m) for m in re.findall(r"(\d\.\d\d) \(", row)] for row in (ppo, gpb)]
    assert ppo.startswith("| standard PPO") and gpb.startswith("| GPB PPO")
    return dict(zip(prefs, zip(*means, strict=True), strict=True))


@pytest.mark.parametrize(
    ("env_id", "title", "k"),
    [("gather-2obj", "Table 5.3**", 2), ("gather-3obj-v0", "Table 5.10**", 3)],
)
def test_thesis_compare_tables_are_the_specs(env_id, title, k):
    table = spec_table(title)
    assert sorted(table) == sorted(SELECTED_PREFERENCES[k])
    for preference, means in table.items():
        assert thesis_gpb(env_id, preference) == means
    assert thesis_gpb(env_id, (0.6,) + (0.4 / (k - 1),) * (k - 1)) is None  # not reported
    assert thesis_gpb("deep-sea-treasure-v0", (1.0, 0.0)) is None
