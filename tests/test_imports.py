"""The package's import graph: no circle, and no private name imported from another module.

Every import counts, at module level or inside a function (an import moved into a function still
ties the two modules together), but those under ``if TYPE_CHECKING:`` (types only).  The C
extension ``testbench._speedups`` is a leaf, imported by its own module only (speedups.py)."""

from __future__ import annotations

import ast
from pathlib import Path

from conftest import ROOT

PACKAGE = ROOT / "testbench"


def modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", getattr(node.test, "attr", "")) == "TYPE_CHECKING":
            skip |= {id(n) for n in ast.walk(node)}
    return skip


def imports(name: str, path: Path, known: dict[str, Path]) -> list[tuple[str, str, int]]:
    """(imported module, imported name or "", line) of every testbench import in one module."""
    tree = ast.parse(path.read_text(), str(path))
    skip = _type_checking_nodes(tree)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out += [(a.name, "", node.lineno) for a in node.names if a.name.split(".")[0] == "testbench"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "testbench":
                continue
            for a in node.names:
                sub = f"{target}.{a.name}"
                folder = ROOT.joinpath(*target.split("."))
                extension = any((folder / a.name).glob("*.c")) or any(folder.glob(f"{a.name}.*.so"))  # (C: a leaf)
                out.append((sub, "", node.lineno) if sub in known or extension else (target, a.name, node.lineno))
    return out


def graph() -> dict[str, set[str]]:
    """Module -> the modules its imports run.  Importing a.b.c runs the package a.b's __init__
    first, so that is an edge too (a package's re-exports can close a circle)."""
    known = modules()
    out = {}
    for name, path in known.items():
        deps = set()
        for m, _, _ in imports(name, path, known):
            parts = m.split(".")
            deps |= {".".join(parts[:n]) for n in range(2, len(parts) + 1)}
        out[name] = {m for m in deps if m in known and m != name and not name.startswith(m + ".")}
    return out


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    counter = 0
    for root in g:
        if root in index:
            continue
        work = [(root, iter(sorted(g[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(g[w]))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    component = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        component.append(w)
                        if w == v:
                            break
                    if len(component) > 1:
                        found.append(sorted(component))
    return found


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_package_has_no_import_circle():
    g = graph()
    assert len(g) > 50 and "testbench.can.network" in g["testbench.build"]
    assert "testbench.log" in g["testbench.check.verify"]  # (a submodule runs its package's __init__)
    assert cycles(g) == []


def test_no_private_name_is_imported_from_another_module():
    known = modules()
    private = []
    for name, path in known.items():
        for module, imported, line in imports(name, path, known):
            leaf = module.rpartition(".")[2] if not imported else imported
            if leaf.startswith("_") and not leaf.startswith("__") and leaf != "_speedups":
                private.append(f"{path.relative_to(ROOT)}:{line}: {imported or module}")
    assert private == []


def test_the_benchmarks_import_no_private_name_of_the_package():
    """Benchmarks measure the package as users call it: through its public names."""
    known = modules()
    private = []
    for path in sorted((ROOT / "benchmarks").glob("*.py")):
        for module, imported, line in imports("benchmarks." + path.stem, path, known):
            leaf = module.rpartition(".")[2] if not imported else imported
            if leaf.startswith("_") and not leaf.startswith("__") and leaf != "_speedups":
                private.append(f"{path.relative_to(ROOT)}:{line}: {imported or module}")
    assert private == []
