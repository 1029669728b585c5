"""The import graph of ``src/gpbppo``: its layers, the imports that go up, and the cycles.

Reads the sources with ``ast`` (nothing is imported), so it runs on any checkout::

    python scripts/import_graph.py [--src SRC]

Every ``import`` / ``from ... import`` of a ``gpbppo`` module is an edge, marked
*module-level* (runs when the importing module is imported: top level, also inside a top-level
``try``/``if``/``class``) or *function-level* (inside a function: runs when it is called).
Imports under ``if TYPE_CHECKING:`` are for annotations only and are not edges.
``importlib.import_module(X)`` counts too where ``X`` is a string literal or a lookup in a
module-level dict of module names (PEP 562 lazy exports).

``LAYERS`` states the architecture: a module may import its own layer and the layers below.
The output lists each layer's modules, the upward imports (module-level ones break the
architecture; function-level ones are deferred, and listed too), and the cycles between
modules and between packages (``gpbppo.envs``, ``gpbppo.ppo``, ...; a top-level module is its
own package here), first over module-level imports, then over all imports.
``tests/test_layering.py`` asserts there is no upward module-level import and no cycle.
"""

from __future__ import annotations

import argparse
import ast
import sys
from dataclasses import dataclass, field
from pathlib import Path

ROOT = "gpbppo"

# (layer, name, modules or packages): a module belongs to the entry naming it or its closest
# enclosing package. Lower layers never import higher ones at module level.
LAYERS: tuple[tuple[int, str, tuple[str, ...]], ...] = (
    (
        0,
        "foundations: pytrees, version, files, results files, reference numbers, compile "
        "cache, config presets, the check of a named option's choices",
        (
            "gpbppo._version",
            "gpbppo.presets",
            "gpbppo.compilation_cache",
            "gpbppo.struct",
            "gpbppo.choices",
            "gpbppo.files",
            "gpbppo.bounded_io",  # bounded readers of untrusted .npz and JSON files
            "gpbppo.results_io",
            "gpbppo.reference",
        ),
    ),
    (1, "environments", ("gpbppo.envs",)),
    (2, "preferences", ("gpbppo.preferences",)),
    (
        3,
        "networks (their convolution's shared parts, mixed-precision ops, action distributions) "
        "and the PPO trainer",
        (
            "gpbppo.convolution",
            "gpbppo.mixed_precision",
            "gpbppo.distributions",
            "gpbppo.networks",
            "gpbppo.ppo",
        ),
    ),
    (
        4,
        "checkpoints, trained policies, the training loop",
        ("gpbppo.checkpoint", "gpbppo.policy", "gpbppo.run_dir", "gpbppo.training"),
    ),
    (5, "evaluation", ("gpbppo.evaluation",)),
    (
        6,
        "applications: alignment, experiments, scale-out, plots, play, tracking, explorer",
        (
            "gpbppo.alignment",
            "gpbppo.experiments",
            "gpbppo.scale",
            "gpbppo.plots",
            "gpbppo.play",
            "gpbppo.tracking",
            "gpbppo.explorer",
        ),
    ),
    # the package's own __init__ is a facade over every layer (lazy exports), like the CLI
    (7, "command line and the package facade", ("gpbppo.cli", "gpbppo")),
)


@dataclass(frozen=True)
class Import:
    """``source`` imports ``target`` at ``line``; ``deferred``: inside a function."""

    source: str
    target: str
    line: int
    deferred: bool


@dataclass
class Graph:
    modules: dict[str, Path] = field(default_factory=dict)  # name -> file
    imports: list[Import] = field(default_factory=list)


# ------------------------------------------------------------------ parsing
def module_name(src: Path, path: Path) -> str:
    parts = list(path.relative_to(src).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _string_dict_values(tree: ast.Module) -> dict[str, list[str]]:
    """Module-level ``NAME = {...: "module", ...}`` dicts of strings (lazy export tables)."""
    tables = {}
    for node in tree.body:
        if isinstance(node, ast.Assign | ast.AnnAssign) and isinstance(node.value, ast.Dict):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            values = [v.value for v in node.value.values if isinstance(v, ast.Constant)]
            if values and all(isinstance(v, str) for v in values):
                for target in targets:
                    if isinstance(target, ast.Name):
                        tables[target.id] = values
    return tables


class _Collector(ast.NodeVisitor):
    """Every import statement of one module with whether it sits inside a function."""

    def __init__(self, module: str, is_package: bool, tables: dict[str, list[str]]):
        self.module, self.is_package, self.tables = module, is_package, tables
        self.depth = 0  # functions entered
        self.found: list[tuple[str, str | None, int, bool]] = []  # (module, name, line, deferred)

    def _function(self, node) -> None:
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _function

    def visit_If(self, node: ast.If) -> None:
        if _is_type_checking(node.test):  # annotations only
            for child in node.orelse:
                self.visit(child)
            return
        self.generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self.found.append((alias.name, None, node.lineno, self.depth > 0))

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        base = node.module or ""
        if node.level:  # relative: from the module's package, up level - 1 packages
            package = self.module.split(".")
            if not self.is_package:
                package = package[:-1]
            package = package[: len(package) - (node.level - 1)]
            base = ".".join(package + ([base] if base else []))
        for alias in node.names:
            self.found.append((base, alias.name, node.lineno, self.depth > 0))

    def visit_Call(self, node: ast.Call) -> None:
        func = node.func
        name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
        if name == "import_module" and node.args:
            arg = node.args[0]
            targets: list[str] = []
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                targets = [arg.value]
            else:  # TABLE[name] or TABLE.get(name) over a module-level dict of module names
                table = arg
                if isinstance(arg, ast.Subscript):
                    table = arg.value
                elif isinstance(arg, ast.Call) and isinstance(arg.func, ast.Attribute):
                    table = arg.func.value
                if isinstance(table, ast.Name):
                    targets = self.tables.get(table.id, [])
            for target in dict.fromkeys(targets):
                self.found.append((target, None, node.lineno, self.depth > 0))
        self.generic_visit(node)


def build_graph(src: Path) -> Graph:
    graph = Graph()
    files = sorted((src / ROOT).rglob("*.py"))
    for path in files:
        graph.modules[module_name(src, path)] = path
    for path in files:
        source = module_name(src, path)
        tree = ast.parse(path.read_text(), str(path))
        collector = _Collector(source, path.name == "__init__.py", _string_dict_values(tree))
        collector.visit(tree)
        for base, name, line, deferred in collector.found:
            if base != ROOT and not base.startswith(ROOT + "."):
                continue
            # `from package import submodule` imports the submodule
            target = f"{base}.{name}" if name and f"{base}.{name}" in graph.modules else base
            while target not in graph.modules and "." in target:
                target = target.rsplit(".", 1)[0]
            imp = Import(source, target, line, deferred)
            if target != source and imp not in graph.imports:  # one edge per statement
                graph.imports.append(imp)
    return graph


# ------------------------------------------------------------------- layers
def layer_of(module: str) -> tuple[int, str] | None:
    """``(layer, name)`` of the closest ``LAYERS`` entry naming ``module`` or a package above."""
    best = None
    for number, name, members in LAYERS:
        for member in members:
            inside = module == member or module.startswith(member + ".")
            if inside and (best is None or len(member) > best[0]):
                best = (len(member), number, name)
    return None if best is None else (best[1], best[2])


def package_of(module: str) -> str:
    """``gpbppo.envs.gathering.env`` -> ``gpbppo.envs``; top-level modules are their own."""
    parts = module.split(".")
    return ".".join(parts[:2])


def upward(graph: Graph) -> list[Import]:
    out = []
    for imp in graph.imports:
        source, target = layer_of(imp.source), layer_of(imp.target)
        if source and target and target[0] > source[0]:
            out.append(imp)
    return out


def unassigned(graph: Graph) -> list[str]:
    return [m for m in graph.modules if layer_of(m) is None]


# ------------------------------------------------------------------- cycles
def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0
    nodes = sorted(set(edges) | {t for ts in edges.values() for t in ts})

    def visit(node: str) -> None:
        nonlocal counter
        index[node] = low[node] = counter
        counter += 1
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(edges.get(node, ())):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(nodes) + 100))
    for node in nodes:
        if node not in index:
            visit(node)
    return sorted(found)


def edges_of(graph: Graph, deferred: bool, packages: bool) -> dict[str, set[str]]:
    """The adjacency of module-level imports (``deferred`` False) or of all of them, between
    modules or between packages."""
    out: dict[str, set[str]] = {}
    for imp in graph.imports:
        if imp.deferred and not deferred:
            continue
        source, target = imp.source, imp.target
        if packages:
            source, target = package_of(source), package_of(target)
            if source == target:
                continue
        out.setdefault(source, set()).add(target)
    return out


def all_cycles(graph: Graph) -> dict[str, list[list[str]]]:
    """Cycles by kind: ``{"module-level imports, between modules": [...], ...}``."""
    out = {}
    for deferred in (False, True):
        for packages in (False, True):
            what = "all imports" if deferred else "module-level imports"
            between = "packages" if packages else "modules"
            out[f"{what}, between {between}"] = cycles(edges_of(graph, deferred, packages))
    return out


# ------------------------------------------------------------------- report
def _fmt(imp: Import, graph: Graph, src: Path) -> str:
    where = graph.modules[imp.source].relative_to(src)
    s, t = layer_of(imp.source), layer_of(imp.target)
    return f"  {imp.source} (L{s[0]}) -> {imp.target} (L{t[0]})   {where}:{imp.line}"


def report(src: Path) -> str:
    graph = build_graph(src)
    lines = [f"import graph of {src / ROOT}: {len(graph.modules)} modules, "]
    module_level = sum(not i.deferred for i in graph.imports)
    lines[0] += f"{module_level} module-level and {len(graph.imports) - module_level} "
    lines[0] += "function-level imports between them"
    lines.append("")
    lines.append("LAYERS (a module imports its own layer and those below)")
    for number, name, _ in LAYERS:
        members = sorted(m for m in graph.modules if layer_of(m)[0:1] == (number,))
        lines.append(f"  {number} {name}:")
        for member in members:
            lines.append(f"      {member}")
    missing = unassigned(graph)
    if missing:
        lines.append("  NO LAYER: " + ", ".join(missing))
    lines.append("")
    up = upward(graph)
    for deferred, title in ((False, "module-level"), (True, "function-level (deferred)")):
        found = [i for i in up if i.deferred == deferred]
        lines.append(f"UPWARD IMPORTS, {title}: {len(found)}")
        lines.extend(_fmt(i, graph, src) for i in found)
        lines.append("")
    for kind, found in all_cycles(graph).items():
        lines.append(f"CYCLES over {kind}: {len(found)}")
        for cycle in found:
            lines.append("  " + " <-> ".join(cycle))
            members = set(cycle)
            packages = kind.endswith("packages")
            for imp in graph.imports:
                if imp.deferred and kind.startswith("module-level"):
                    continue
                s, t = imp.source, imp.target
                if packages:
                    s, t = package_of(s), package_of(t)
                if s in members and t in members and s != t:
                    mark = ", in a function" if imp.deferred else ""
                    where = graph.modules[imp.source].relative_to(src)
                    lines.append(f"      {imp.source} -> {imp.target}   {where}:{imp.line}{mark}")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(__file__).resolve().parents[1] / "src"
    parser.add_argument("--src", type=Path, default=default, help="the src/ folder holding gpbppo")
    args = parser.parse_args(argv)
    sys.stdout.write(report(args.src.resolve()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
