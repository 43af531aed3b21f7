"""The package's shape, checked: the rules ``docs/architecture.md`` states hold in the code.

- the top level holds only the package's face (``__init__``) and the paper's numbers (``paper``);
  everything else lives in a sub-package of one role;
- **the layer rule**: the sub-packages stand in the order of :data:`LAYERS`, and no import goes
  upward (every import counts: module level, inside functions, and under ``TYPE_CHECKING``);
- no import circle inside ``engage/``;
- no module longer than :data:`MAX_LINES`;
- matplotlib and seaborn are imported only by ``engage/plots/`` and ``engage/explorer/``;
- no private name (``_name``) is imported from another module, and a module's ``__all__``
  lists only what it defines (no re-exports; a package's ``__init__`` is its face);
- two modules share a name only where :data:`SHARED_NAMES` says why;
- nothing in the repository cites files outside it (the workplace's design notes).
"""

from __future__ import annotations

import ast
import subprocess
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "engage"
MAX_LINES = 900
PLOTTING = ("matplotlib", "seaborn")

#: The packages from the bottom up; a module may import from its own package and from the
#: layers below its own, never from one above (packages on one line import neither way).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("system", "paper"),
    ("world",),
    ("surrogates",),
    ("strategies",),
    ("runs",),
    ("analysis",),
    ("ope",),
    ("robot",),
    ("plots",),
    ("bench", "explorer"),
    ("report",),
    ("cli",),
)

#: Module names that stand in more than one package, and why each is not two concepts under one
#: name: the interface module of a component package, a command's entry, or a module that is
#: the figure (``plots``), the command (``cli``) or the measurement (``bench``) of a concept whose
#: home is the package or module of that name.
SHARED_NAMES: dict[str, str] = {
    "__init__": "a package's face",
    "__main__": "python -m of a package",
    "base": "the interface of a component package (surrogates.base, strategies.base)",
    "bench": "plots.bench draws what engage.bench measures",
    "change": "plots.change draws what analysis.change measures: a world that changes",
    "explorer": "plots.explorer draws what engage.explorer shows",
    "fidelity": "plots.fidelity draws analysis.fidelity",
    "fixed_vs_fitted": "plots.fixed_vs_fitted draws analysis.fixed_vs_fitted",
    "ope": "cli.ope is engage ope, plots.ope draws engage.ope",
    "ranking": "plots.ranking draws analysis.ranking",
    "robot": "cli.robot is engage robot, bench.robot times it, plots.robot draws its week",
    "runs": "plots.runs draws engage.runs' logs",
    "sensitivity": "plots.sensitivity draws analysis.sensitivity",
    "world": "plots.world draws engage.world",
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """``(module, names)`` of every ``import``/``from ... import`` in ``path``, at any depth."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = _module_name(path) if path.name == "__init__.py" else _module_name(path.parent)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.extend((alias.name, []) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found.append((base, [alias.name for alias in node.names]))
    return found


def _targets(module: str, names: list[str]) -> list[str]:
    """The engage modules an import statement reads from.

    ``from package import submodule`` depends on the submodule only (the package's ``__init__`` is
    a parent, loaded first by Python whatever is imported); a name that is not a submodule depends
    on ``module`` itself.
    """
    if not module.startswith("engage"):
        return []
    submodules = [f"{module}.{n}" for n in names if f"{module}.{n}" in MODULES]
    attributes = len(submodules) < len(names) or not names
    return submodules + ([module] if attributes and module in MODULES else [])


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {name: set() for name in MODULES}
    for name, path in MODULES.items():
        for module, names in _imports(path):
            graph[name].update(t for t in _targets(module, names) if t != name)
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` (a list of modules, first = last), or ``None``."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt) :] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def _package(module: str) -> str:
    """The top-level part of ``engage`` a module belongs to (``engage`` itself for the face)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "engage"


def _layer(package: str) -> int:
    """The layer of ``package`` (the face is above every layer)."""
    if package == "engage":
        return len(LAYERS)
    return next(i for i, names in enumerate(LAYERS) if package in names)


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """``"a -> b"`` for every import of ``graph`` that is not into the importer's own package
    or a lower layer."""
    found = []
    for name, targets in sorted(graph.items()):
        for target in sorted(targets):
            a, b = _package(name), _package(target)
            if a != b and _layer(a) <= _layer(b):
                found.append(f"{name} -> {target}")
    return found


def test_cycle_finder_finds_a_circle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_the_layer_check_finds_an_upward_import():
    graph = {"engage.runs.study": {"engage.report.index", "engage.world.scenario"}}
    assert upward_imports(graph) == ["engage.runs.study -> engage.report.index"]
    assert upward_imports({"engage.bench.suite": {"engage.explorer.session"}}) == [
        "engage.bench.suite -> engage.explorer.session"  # one layer, neither way
    ]
    assert upward_imports({"engage.cli.main": {"engage.system.errors"}}) == []


def test_every_package_has_a_layer():
    packages = {_package(name) for name in MODULES} - {"engage"}
    placed = {name for names in LAYERS for name in names}
    assert packages == placed


def test_the_top_level_holds_only_the_face_and_the_papers_numbers():
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert top == ["__init__.py", "paper.py"]


def test_no_import_goes_upward():
    assert upward_imports(_graph()) == []


def test_no_import_circle():
    assert _cycle(_graph()) is None


@pytest.mark.parametrize("name", sorted(MODULES))
def test_module_size(name):
    lines = len(MODULES[name].read_text().splitlines())
    assert lines <= MAX_LINES, f"{MODULES[name].relative_to(ROOT)} has {lines} lines"


def test_only_plots_and_the_explorer_draw():
    drawing = ("plots", "explorer")
    offenders = sorted(
        str(path.relative_to(ROOT))
        for path in MODULES.values()
        if path.relative_to(PACKAGE).parts[0] not in drawing
        and any(module.split(".")[0] in PLOTTING for module, _ in _imports(path))
    )
    assert offenders == []


def test_no_private_name_is_imported_from_another_module():
    crossings = []
    for name, path in MODULES.items():
        for module, names in _imports(path):
            if module in MODULES and module != name:
                crossings += [f"{name} <- {module}.{n}" for n in names if n.startswith("_")]
    assert crossings == []


def _public(path: Path) -> tuple[set[str], list[str]]:
    """The names a module defines at its top level, and its ``__all__``."""
    tree = ast.parse(path.read_text())
    defined: set[str] = set()
    listed: list[str] = []
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            defined.add(node.name)
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names = {n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)}
            defined |= names
            if "__all__" in names and isinstance(node.value, ast.List | ast.Tuple):
                listed = [e.value for e in node.value.elts if isinstance(e, ast.Constant)]
    return defined, listed


def test_a_module_exports_only_what_it_defines():
    """No re-export: one name, one import path (a package's ``__init__`` is its face)."""
    borrowed = {}
    for name, path in MODULES.items():
        if path.name == "__init__.py":
            continue
        defined, listed = _public(path)
        if extra := [n for n in listed if n not in defined]:
            borrowed[name] = extra
    assert borrowed == {}


def test_module_names_are_distinct_but_for_the_stated_mirrors():
    homes: dict[str, list[str]] = defaultdict(list)
    for path in MODULES.values():
        homes[path.stem].append(str(path.relative_to(PACKAGE)))
    packages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    shared = {
        stem: places
        for stem, places in homes.items()
        if len(places) > 1 or (stem in packages and stem not in ("__init__", "__main__"))
    }
    assert sorted(shared) == sorted(SHARED_NAMES), shared


def test_nothing_cites_files_outside_the_repository():
    # each pattern spelled in two parts, so that this file does not match itself
    notes, shared = "NOTES" + "-", "../" + "shared"
    hits = subprocess.run(
        ["git", "grep", "-l", "-F", "-e", notes, "-e", shared, "--", "."],
        cwd=ROOT,
        capture_output=True,
        text=True,
    ).stdout.split()
    assert hits == []
