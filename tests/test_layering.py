"""The architecture holds: imports flow down the layers of ``scripts/import_graph.py``, no
module or package imports back, and importing the environments stays light."""

import subprocess
import sys
from pathlib import Path

import pytest
from conftest import load_script

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"


ig = load_script("import_graph")


@pytest.fixture(scope="module")
def graph():
    return ig.build_graph(SRC)


def test_every_module_has_a_layer(graph):
    assert len(graph.modules) > 40
    assert ig.unassigned(graph) == []


def test_no_module_imports_a_higher_layer(graph):
    upward = [f"{i.source} -> {i.target} (line {i.line})" for i in ig.upward(graph)]
    assert upward == [], "imports that go up the layers:\n" + "\n".join(upward)


def test_no_import_cycles_between_modules_or_packages(graph):
    found = {kind: cycles for kind, cycles in ig.all_cycles(graph).items() if cycles}
    assert found == {}


def _graph_of(tmp_path, files: dict[str, str]):
    for name, text in files.items():
        path = tmp_path / "gpbppo" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return ig.build_graph(tmp_path)


def test_the_checker_sees_deferred_upward_imports_and_cycles(tmp_path):
    """The checks can fail: a function-level import up the layers and the cycle it closes are
    found, a TYPE_CHECKING import is not an edge, lazy export tables are."""
    graph = _graph_of(
        tmp_path,
        {
            "__init__.py": 'import importlib\n_EXPORTS = {"x": "gpbppo.policy"}\n'
            "def __getattr__(name):\n    return importlib.import_module(_EXPORTS[name])\n",
            "envs/__init__.py": "",
            "envs/registry.py": "from typing import TYPE_CHECKING\n"
            "if TYPE_CHECKING:\n    from gpbppo.policy import Policy\n"
            "def make():\n    from gpbppo import policy\n",
            "policy.py": "from gpbppo.envs.registry import make\n",
        },
    )
    edges = {(i.source, i.target, i.deferred) for i in graph.imports}
    assert edges == {
        ("gpbppo", "gpbppo.policy", True),
        ("gpbppo.envs.registry", "gpbppo.policy", True),
        ("gpbppo.policy", "gpbppo.envs.registry", False),
    }
    assert [(i.source, i.target) for i in ig.upward(graph)] == [
        ("gpbppo.envs.registry", "gpbppo.policy")
    ]
    cycles = ig.all_cycles(graph)
    assert cycles["module-level imports, between modules"] == []
    assert cycles["all imports, between modules"] == [["gpbppo.envs.registry", "gpbppo.policy"]]
    assert cycles["all imports, between packages"] == [["gpbppo.envs", "gpbppo.policy"]]


def _fresh_python(code: str) -> str:
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300
    )
    return result.stdout.strip()


def test_importing_the_environments_loads_no_flax_optax_or_trainer():
    code = (
        "import sys, gpbppo.envs.registry, gpbppo\n"
        "gpbppo.make('gather-2obj')\n"
        "print(sorted(m for m in ('flax', 'optax', 'gpbppo.ppo', 'gpbppo.policy') "
        "if m in sys.modules))"
    )
    assert _fresh_python(code) == "[]"


def test_public_names_load_on_first_use():
    code = (
        "import sys, gpbppo\n"
        "assert 'gpbppo.policy' not in sys.modules\n"
        "from gpbppo import Policy, load_policy, make, align\n"
        "print(Policy.__module__, 'flax' in sys.modules, all(getattr(gpbppo, n) is not None "
        "for n in gpbppo.__all__))"
    )
    assert _fresh_python(code) == "gpbppo.policy True True"
    import gpbppo

    assert set(gpbppo.__all__) <= set(dir(gpbppo))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        gpbppo.nope  # noqa: B018
