"""The package's import graph and the C sources' dependency graph: no circle, and no private name
imported from another module.

Every import counts, at module level, inside a function (an import moved into a function still
ties the two modules together) or under ``if TYPE_CHECKING:`` (a reader still has to know the other
module to read this one).  The C extension ``testbench._speedups`` is a leaf, imported by its own
module only (speedups.py).

In C (fmus/ and testbench/_speedups/) a file depends on the files it ``#include``s and on the files
that define a function it calls (the linker ties them as an import does: the glue and the model are
two translation units, fmi3_glue.c and ecu.c once called each other).  A call inside a function's
body counts, through the function-like macros it expands to; a prototype, a static function and a
call a file answers itself do not."""

from __future__ import annotations

import ast
import re
from pathlib import Path

from conftest import ROOT

PACKAGE = ROOT / "testbench"
C_FOLDERS = (ROOT / "fmus", ROOT / "testbench" / "_speedups")
C_INCLUDE_DIR = ROOT / "fmus" / "common"  # (every FMU is compiled with -I fmus/common: testbench/fmubuild.py)

# Circles known and owned elsewhere, each a pair with the issue that removes it, e.g.
#     frozenset({"testbench.can.network", "testbench.can.shared"}),  # issue 45 (gone: BusHost)
# (a pair that no longer closes a circle fails the test, so that it is taken out of here).
KNOWN_CIRCLES: set[frozenset[str]] = set()


def modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def imports(name: str, path: Path, known: dict[str, Path]) -> list[tuple[str, str, int]]:
    """(imported module, imported name or "", line) of every testbench import in one module."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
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


_C_COMMENT_OR_LITERAL = re.compile(r"/\*.*?\*/|//[^\n]*|\"(?:\\.|[^\"\\\n])*\"|'(?:\\.|[^'\\\n])*'", re.S)
_C_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"', re.M)
# a function defined at file scope (static or not): its return type, name, parameters and "{"
_C_DEFINITION = re.compile(
    r"^(static\s+)?[A-Za-z_][\w \t*]*?\b([A-Za-z_]\w*)\s*\([^;{}()]*(?:\([^;{}()]*\)[^;{}()]*)*\)\s*\{", re.M
)
_C_MACRO = re.compile(r"^\s*#\s*define\s+(\w+)\(([^\n\\]*(?:\\\n[^\n\\]*)*)", re.M)
_C_CALL = re.compile(r"\b([A-Za-z_]\w*)\s*\(")


def _calls_in_bodies(code: str) -> list[str]:
    """The names called between braces (a function's body: not its own name, not a prototype)."""
    out, depth, start = [], 0, 0
    for m in re.finditer(r"[{}]", code):
        if depth:
            out += _C_CALL.findall(code[start : m.start()])
        depth = depth + 1 if m.group() == "{" else max(0, depth - 1)
        start = m.end()
    return out


def c_graph(
    root: Path = ROOT, folders: tuple[Path, ...] = C_FOLDERS, include_dir: Path = C_INCLUDE_DIR
) -> dict[str, set[str]]:
    """C file -> the files it includes (found beside it or in include_dir; a generated or system
    header is neither) and the files defining a function it calls."""
    files = sorted(p for folder in folders for p in folder.rglob("*") if p.suffix in (".c", ".h"))
    includes, code = {}, {}
    for p in files:
        text = p.read_text()
        includes[p] = _C_INCLUDE.findall(text)
        code[p] = _C_COMMENT_OR_LITERAL.sub(lambda m: '""' if m.group()[0] in "\"'" else " ", text)
    defined: dict[str, set[Path]] = {}  # a function not static -> the files defining it
    own: dict[Path, set[str]] = {}  # a file -> the functions it defines, static or not
    macros: dict[str, set[str]] = {}
    for p, text in code.items():
        for static, name in _C_DEFINITION.findall(text):
            own.setdefault(p, set()).add(name)
            if not static:
                defined.setdefault(name, set()).add(p)
        for name, body in _C_MACRO.findall(text):
            macros[name] = set(_C_CALL.findall(body))
    out = {}
    for p, text in code.items():
        deps: set[Path] = set()
        for header in includes[p]:
            found = [d / header for d in (p.parent, include_dir) if (d / header).is_file()]
            deps |= {found[0].resolve()} if found else set()
        called, todo = set(), _calls_in_bodies(text)
        while todo:  # (a macro's body, as it expands)
            name = todo.pop()
            if name not in called:
                called.add(name)
                todo += macros.get(name, ())
        for name in called - own.get(p, set()):  # (a model's own model_calculate is its own)
            deps |= defined.get(name, set())
        out[str(p.relative_to(root))] = {str(d.relative_to(root)) for d in deps if d != p.resolve()}
    return out


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_every_kind_of_import_is_an_edge(tmp_path):
    """Module level, inside a function and under TYPE_CHECKING: each ties the two modules."""
    module = tmp_path / "m.py"
    module.write_text(
        "from typing import TYPE_CHECKING\n"
        "from .sibling import thing\n"
        "if TYPE_CHECKING:\n"
        "    from testbench.typed import Kind\n"
        "def later():\n"
        "    import testbench.inner\n"
    )
    found = {(m, n) for m, n, _ in imports("testbench.pkg.m", module, {})}
    assert found == {("testbench.pkg.sibling", "thing"), ("testbench.typed", "Kind"), ("testbench.inner", "")}


def test_the_c_graph_sees_includes_calls_and_macros(tmp_path):
    (tmp_path / "api.h").write_text("int shared(int x);\n#define SHARED(x) shared(x)\n")
    (tmp_path / "glue.c").write_text(
        '#include "api.h"\nint model_step(int x);\nint shared(int x) { return x; }\n'
        "int run(void) { return model_step(1); }\n"
    )
    (tmp_path / "model.c").write_text(
        '#include "api.h"\n/* run( */\nstatic int helper(void) { return 0; }\n'
        "int model_step(int x) { return SHARED(x) + helper(); }\n"
    )
    (tmp_path / "other.c").write_text(
        "static int shared(int x) { return x; }\nint model_step(int x) { return shared(x); }\n"
    )
    g = c_graph(tmp_path, (tmp_path,), tmp_path)
    assert g["glue.c"] == {"api.h", "model.c", "other.c"}  # (a call to a function two files define: both)
    assert g["model.c"] == {"api.h", "glue.c"}  # through SHARED; not the commented run(, not its static helper
    assert g["other.c"] == set()  # its static shared answers its own call
    assert cycles(g) == [["glue.c", "model.c"]]


def test_the_package_has_no_import_circle():
    g = graph()
    assert len(g) > 50 and "testbench.can.network" in g["testbench.build"]
    assert "testbench.log" in g["testbench.check.verify"]  # (a submodule runs its package's __init__)
    assert "testbench.components.fmu.component" in g["testbench.components.fmu.exchange"]
    found = cycles(g)
    stale = [sorted(pair) for pair in KNOWN_CIRCLES if not any(pair <= set(c) for c in found)]
    assert stale == [], "no longer a circle: remove it from KNOWN_CIRCLES"
    for pair in KNOWN_CIRCLES:  # (that one pair's edges: a longer circle through it is still found)
        a, b = sorted(pair)
        g[a].discard(b)
        g[b].discard(a)
    assert cycles(g) == []


def test_the_c_sources_have_no_circle():
    g = c_graph()
    assert "fmus/common/model_common.c" in g["fmus/common/fmi3_glue.c"]  # an include
    assert "fmus/common/model_services.c" in g["fmus/pd/model.c"]  # a call, through model_error
    assert "fmus/pd/model.c" in g["fmus/common/model_common.c"]  # the glue calls the model
    assert "testbench/_speedups/speedups.h" in g["testbench/_speedups/can.c"]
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
