"""The package's shape, checked: the rules ``docs/architecture.md`` states hold in the code.

- no import circle inside ``engage/`` (every import counts: module level, inside functions, and
  under ``TYPE_CHECKING``);
- no module longer than :data:`MAX_LINES`;
- matplotlib and seaborn are imported only by ``engage/plots/`` and ``engage/explore.py``;
- no private name (``_name``) is imported across a sub-package border;
- nothing in the repository cites files outside it (the workplace's design notes).
"""

from __future__ import annotations

import ast
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "engage"
MAX_LINES = 900
PLOTTING = ("matplotlib", "seaborn")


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


def test_cycle_finder_finds_a_circle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_circle():
    assert _cycle(_graph()) is None


@pytest.mark.parametrize("name", sorted(MODULES))
def test_module_size(name):
    lines = len(MODULES[name].read_text().splitlines())
    assert lines <= MAX_LINES, f"{MODULES[name].relative_to(ROOT)} has {lines} lines"


def test_only_plots_draw():
    allowed = {p for p in MODULES.values() if "plots" in p.relative_to(PACKAGE).parts[:1]}
    allowed.add(PACKAGE / "explore.py")
    offenders = sorted(
        str(path.relative_to(ROOT))
        for path in MODULES.values()
        if path not in allowed
        and any(module.split(".")[0] in PLOTTING for module, _ in _imports(path))
    )
    assert offenders == []


def _subpackage(module: str) -> str:
    return module if MODULES[module].name == "__init__.py" else module.rsplit(".", 1)[0]


def test_no_private_name_crosses_a_subpackage_border():
    crossings = []
    for name, path in MODULES.items():
        for module, names in _imports(path):
            if module not in MODULES or _subpackage(module) == _subpackage(name):
                continue
            crossings += [f"{name} <- {module}.{n}" for n in names if n.startswith("_")]
    assert crossings == []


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
