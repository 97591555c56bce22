"""The package's shape (issue 12): imports flow one way, the backends' private names stay inside the backends, and
modules and functions stay small.

Parsed with :mod:`ast` from the source (nothing is imported):

* (a) no import cycle among fgnav's modules, counting module-level imports (absolute and relative; an
  ``if TYPE_CHECKING:`` block is not an import at run time); each cycle found is printed as a path;
* (b) no module under ``fgnav/`` outside ``fgnav/backends/`` uses a private name (``_x``) of ``fgnav.backends.*``:
  ``from fgnav.backends.x import _y`` (or the relative form), or ``m._y`` on a name bound to a backends module;
* (c) no file under ``fgnav/`` over :data:`MAX_FILE_LINES` lines, no function over :data:`MAX_FUNCTION_LINES`.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "fgnav"
MAX_FILE_LINES = 800
MAX_FUNCTION_LINES = 100
#: known exceptions, each an xfail(strict=True) so that it flips when fixed (none left)
PRIVATE_XFAIL: dict[str, str] = {}
SIZE_XFAIL: dict[str, str] = {}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES: dict[str, Path] = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _base(module: str, level: int) -> str:
    """The package a relative import of ``level`` dots in ``module`` starts from."""
    parts = module.split(".")
    if not _is_package(module):
        parts.pop()
    return ".".join(parts[: len(parts) - (level - 1)] if level > 1 else parts)


def _known(name: str) -> str | None:
    """``name`` or its nearest enclosing fgnav module (None outside fgnav)."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _targets(module: str, node: ast.Import | ast.ImportFrom) -> list[str]:
    """The fgnav modules an import statement in ``module`` loads (a ``from pkg import sub`` names ``pkg.sub``)."""
    out = []
    if isinstance(node, ast.Import):
        for a in node.names:
            out.append(_known(a.name))
        return [t for t in out if t]
    src = node.module or ""
    if node.level:
        src = _base(module, node.level) + (f".{src}" if src else "")
    for a in node.names:
        sub = f"{src}.{a.name}"
        out.append(sub if sub in MODULES else _known(src))
    return [t for t in out if t]


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _module_level_imports(tree: ast.Module):
    """Import statements executed when the module is imported (top level, inside top-level try/if/with blocks;
    not inside functions, classes or ``if TYPE_CHECKING:``)."""
    stack = list(tree.body)
    while stack:
        node = stack.pop(0)
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, ast.If):
            stack += ([] if _is_type_checking(node.test) else node.body) + node.orelse
        elif isinstance(node, ast.Try):
            stack += node.body + node.orelse + node.finalbody + [s for h in node.handlers for s in h.body]
        elif isinstance(node, ast.With):
            stack += node.body


def _parse(name: str) -> ast.Module:
    return ast.parse(MODULES[name].read_text(encoding="utf-8"), str(MODULES[name]))


def import_graph() -> dict[str, set[str]]:
    """module -> the fgnav modules it imports at module level."""
    graph = {}
    for name in MODULES:
        tree = _parse(name)
        graph[name] = {t for node in _module_level_imports(tree) for t in _targets(name, node) if t != name}
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle (a path returning to its start) per strongly connected component of more than one module."""
    index, low, on_stack, stack, comps = {}, {}, set(), [], []

    def connect(v: str) -> None:  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return [_cycle_in(comp, graph) for comp in comps]


def _cycle_in(comp: list[str], graph: dict[str, set[str]]) -> list[str]:
    """A shortest path from ``comp[0]`` back to itself inside the component (breadth first)."""
    start, members = comp[0], set(comp)
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v] & members):
                if w == start:
                    return paths[v] + [start]
                if w not in paths:
                    paths[w] = paths[v] + [w]
                    nxt.append(w)
        frontier = nxt
    return comp


def test_the_import_graph_sees_relative_and_absolute_imports():
    """The parser itself: known edges of the package are found (else the cycle test could not fail)."""
    g = import_graph()
    assert "fgnav.schema" in g["fgnav.io.checks"]            # from .. import schema as S
    assert "fgnav.io.rtklib" in g["fgnav.datasets.real"] or "fgnav.io.rtklib_car" in g["fgnav.datasets.real"]
    assert "fgnav.backends" in g["fgnav.pipeline"]           # from .backends import ...
    assert not {"fgnav.config", "fgnav.types"} & g["fgnav.backends"]  # TYPE_CHECKING imports are not edges
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]


def test_no_import_cycles():
    cycles = import_cycles(import_graph())
    for c in cycles:
        print("import cycle: " + " -> ".join(c))
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


# --- (b) private names of the backends ------------------------------------------------------------------------

def _backends_module(name: str | None) -> bool:
    return name is not None and (name == "fgnav.backends" or name.startswith("fgnav.backends."))


def _private(attr: str) -> bool:
    return attr.startswith("_") and not attr.startswith("__")


def private_backend_uses(module: str) -> list[str]:
    """``file:line`` and the name of every use of a private ``fgnav.backends.*`` name in ``module`` (any scope)."""
    tree = _parse(module)
    found, bound = [], {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            src = node.module or ""
            if node.level:
                src = _base(module, node.level) + (f".{src}" if src else "")
            for a in node.names:
                sub = f"{src}.{a.name}"
                if _backends_module(sub) and sub in MODULES:
                    bound[a.asname or a.name] = sub        # from fgnav.backends import ekf
                elif _backends_module(src) and _private(a.name):
                    found.append(f"{MODULES[module].name}:{node.lineno} from {src} import {a.name}")
        elif isinstance(node, ast.Import):
            for a in node.names:
                if _backends_module(a.name):  # import fgnav.backends.ekf [as e]
                    bound[a.asname or "fgnav"] = a.name if a.asname else "fgnav"
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            chain, base = [node.attr], node.value
            while isinstance(base, ast.Attribute):
                chain.append(base.attr)
                base = base.value
            through = bound.get(base.id) if isinstance(base, ast.Name) else None
            if through == "fgnav" and chain[-1] != "backends":  # fgnav.<not backends>._x
                through = None
            if through is not None:
                found.append(f"{MODULES[module].name}:{node.lineno} {base.id}.{'.'.join(reversed(chain))}")
    return found


def _private_cases():
    for name in MODULES:
        if _backends_module(name):
            continue
        reason = PRIVATE_XFAIL.get(name)
        yield pytest.param(name, marks=pytest.mark.xfail(strict=True, reason=reason)) if reason else name


def test_the_private_name_check_finds_private_uses(tmp_path, monkeypatch):
    """The checker itself, on a module written for the purpose."""
    monkeypatch.setitem(MODULES, "fgnav.zz_architecture_probe", tmp_path / "probe.py")
    (tmp_path / "probe.py").write_text("from .backends import ekf\nfrom .backends.graph import _smooth\n"
                                       "def f():\n    from fgnav.backends import gnss as g\n"
                                       "    return ekf._Filter, g._x.y, ekf.run\n", encoding="utf-8")
    uses = private_backend_uses("fgnav.zz_architecture_probe")
    assert [u.split(" ", 1)[1] for u in uses] == ["from fgnav.backends.graph import _smooth", "ekf._Filter", "g._x"]


@pytest.mark.parametrize("module", list(_private_cases()))
def test_no_private_backend_names_outside_the_backends(module):
    uses = private_backend_uses(module)
    assert not uses, f"{module} uses private names of fgnav.backends: {uses}"


# --- (c) sizes -------------------------------------------------------------------------------------------------

def _size_cases():
    for name, path in MODULES.items():
        rel = str(path.relative_to(PACKAGE.parent))
        reason = SIZE_XFAIL.get(rel)
        yield pytest.param(rel, marks=pytest.mark.xfail(strict=True, reason=reason)) if reason else rel


def oversize(rel: str) -> list[str]:
    """What in file ``rel`` is over the limits (the file's line count, functions by name and length)."""
    path = PACKAGE.parent / rel
    text = path.read_text(encoding="utf-8")
    out = []
    n = len(text.splitlines())
    if n > MAX_FILE_LINES:
        out.append(f"{rel}: {n} lines > {MAX_FILE_LINES}")
    for node in ast.walk(ast.parse(text, rel)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = node.end_lineno - node.lineno + 1
            if length > MAX_FUNCTION_LINES:
                out.append(f"{rel}:{node.lineno} {node.name}: {length} lines > {MAX_FUNCTION_LINES}")
    return out


@pytest.mark.parametrize("rel", list(_size_cases()))
def test_files_and_functions_are_small(rel):
    big = oversize(rel)
    assert not big, "; ".join(big)
