"""benchmarks/xla_cpu_kernels.py's kernel sides: ``xla`` adds no flag, ``LIB=TYPES`` becomes
XLA:CPU's experimental fusion flag for that library, anything else is refused in one line."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import xla_cpu_kernels  # noqa: E402


def test_xla_side_adds_no_flag():
    assert xla_cpu_kernels.side_flags("xla") == ""


@pytest.mark.parametrize(
    ("side", "flag"),
    [
        ("ynn=dot", "--xla_cpu_experimental_ynn_fusion_type=dot"),
        ("xnn=dot,eltwise,reduce", "--xla_cpu_experimental_xnn_fusion_type=dot,eltwise,reduce"),
    ],
)
def test_library_side_becomes_its_fusion_flag(side, flag):
    assert xla_cpu_kernels.side_flags(side) == flag


@pytest.mark.parametrize("side", ["ynn", "ynn=", "dot"])
def test_malformed_side_is_refused(side):
    with pytest.raises(SystemExit, match="a side is 'xla' or LIB=TYPES"):
        xla_cpu_kernels.side_flags(side)
