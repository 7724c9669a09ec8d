"""Import structure of the installed packages: no import cycles, no reach-ins.

The graph is built statically (``ast``) from the source of every module of the five
installed packages, found through importlib/pkgutil (so it covers exactly what an install
ships). It counts every import statement, also the ones inside functions (a function-level
import hides a cycle from the interpreter, not from the design), resolves relative imports,
and adds the package ``__init__`` modules an import runs on the way (``import a.b.c`` from
outside ``a.b`` executes ``a/b/__init__.py`` first).

Private names: a ``_name`` belongs to the module that defines it. Flagged are
``from m import _x`` of a first-party module other than the importer, ``m._x`` on an
imported first-party module, and ``obj._x`` on any object that is not ``self``/``cls``/
``super()`` unless the importing module itself defines ``_x`` (e.g. ``self.ekf._model``).
Third-party private imports (``hydra._internal``) are outside this check.
"""

from __future__ import annotations

import ast
import importlib.util
import pkgutil
from dataclasses import dataclass
from pathlib import Path

import pytest

PACKAGES = ("ramiel_lab", "ramiel_lab_plugins", "ramiel_lab_trials", "ramiel_lab_analysis",
            "ramiel_lab_conf")
#: underscore names that are public API (namedtuple's methods)
PUBLIC_UNDERSCORE = {"_replace", "_asdict", "_fields", "_make", "_field_defaults"}


@dataclass(frozen=True)
class Module:
    name: str
    path: Path
    is_package: bool


@dataclass(frozen=True)
class Edge:
    src: str
    dst: str
    line: int


@dataclass(frozen=True)
class Cycle:
    edges: tuple[Edge, ...]  # src of the first = dst of the last
    component: frozenset[str]  # every module of its strongly connected component


# --------------------------------------------------------------------------- discovery


def discover(packages: tuple[str, ...] = PACKAGES) -> dict[str, Module]:
    """Every module of ``packages`` as installed: name → source file (nothing is imported
    but the top-level packages' specs)."""
    out: dict[str, Module] = {}
    for pkg in packages:
        spec = importlib.util.find_spec(pkg)
        assert spec is not None and spec.origin, f"package {pkg} is not installed"
        out[pkg] = Module(pkg, Path(spec.origin), True)
        _walk(pkg, list(spec.submodule_search_locations or []), out)
    return out


def _walk(prefix: str, paths: list[str], out: dict[str, Module]) -> None:
    for info in pkgutil.iter_modules(paths):
        name = f"{prefix}.{info.name}"
        spec = info.module_finder.find_spec(name, None)
        if spec is None or not spec.origin or not spec.origin.endswith(".py"):
            continue
        out[name] = Module(name, Path(spec.origin), info.ispkg)
        if info.ispkg:
            _walk(name, list(spec.submodule_search_locations or []), out)


# --------------------------------------------------------------------------- import graph


def _package_of(mod: Module) -> str:
    return mod.name if mod.is_package else mod.name.rpartition(".")[0]


def _resolve_from(mod: Module, node: ast.ImportFrom) -> str:
    """The absolute module name of ``from <...> import``."""
    if not node.level:
        return node.module or ""
    base = _package_of(mod)
    for _ in range(node.level - 1):
        base = base.rpartition(".")[0]
    return f"{base}.{node.module}" if node.module else base


def _known(name: str, modules: dict[str, Module]) -> str | None:
    """The longest prefix of the dotted ``name`` that is one of ``modules``."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def _ancestors(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def imports_of(mod: Module, modules: dict[str, Module]) -> list[Edge]:
    """First-party imports of one module (every statement, at any depth), with the package
    ``__init__`` modules each one runs first."""
    tree = ast.parse(mod.path.read_text(encoding="utf-8"), str(mod.path))
    targets: list[tuple[str, int]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve_from(mod, node)
            for a in node.names:  # `from pkg import submodule` imports the submodule
                sub = f"{base}.{a.name}"
                targets.append((sub if sub in modules else base, node.lineno))
    own = set(_ancestors(mod.name)) | {mod.name}  # already initialised when mod runs
    edges = []
    for name, line in targets:
        dst = _known(name, modules)
        if dst is None:
            continue
        for m in [*_ancestors(dst), dst]:
            if m not in own and m in modules:
                edges.append(Edge(mod.name, m, line))
    return edges


def import_graph(modules: dict[str, Module]) -> dict[str, list[Edge]]:
    return {name: imports_of(mod, modules) for name, mod in sorted(modules.items())}


def find_cycles(graph: dict[str, list[Edge]]) -> list[Cycle]:
    """One shortest cycle per strongly connected component with more than one module (or a
    self-import), as the edges that make it up. (Breaking it may leave another cycle in
    the same component: :func:`format_cycle` names the whole component.)"""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    sccs: list[set[str]] = []

    def strongconnect(v: str) -> None:  # Tarjan
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for e in graph.get(v, []):
            if e.dst not in index:
                strongconnect(e.dst)
                low[v] = min(low[v], low[e.dst])
            elif e.dst in on_stack:
                low[v] = min(low[v], index[e.dst])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.add(w)
                if w == v:
                    break
            sccs.append(comp)

    for v in sorted(graph):
        if v not in index:
            strongconnect(v)
    cycles = []
    for comp in sccs:
        start = min(comp)
        self_loop = [e for e in graph.get(start, []) if e.dst == start]
        if len(comp) == 1 and not self_loop:
            continue
        # breadth-first from start back to start, inside the component
        prev: dict[str, Edge] = {}
        frontier = [start]
        found = self_loop[0] if self_loop else None
        while frontier and found is None:
            nxt = []
            for v in frontier:
                for e in graph.get(v, []):
                    if e.dst == start:
                        found = e
                        break
                    if e.dst in comp and e.dst not in prev and e.dst != start:
                        prev[e.dst] = e
                        nxt.append(e.dst)
                if found is not None:
                    break
            frontier = nxt
        path = [found]
        while path[0].src != start:
            path.insert(0, prev[path[0].src])
        cycles.append(Cycle(tuple(path), frozenset(comp)))
    return cycles


def format_cycle(cycle: Cycle) -> str:
    e = cycle.edges
    text = " -> ".join(f"{x.src}:{x.line}" for x in e) + f" -> {e[-1].dst}"  # module:line
    if len(cycle.component) > len(e):  # more modules are tangled in than this loop shows
        text += f"  [strongly connected: {', '.join(sorted(cycle.component))}]"
    return text


# --------------------------------------------------------------------------- private names


def _first_party(name: str) -> bool:
    return name.split(".")[0] in PACKAGES


def _defined_private(tree: ast.AST) -> set[str]:
    """The ``_names`` a module defines: functions, classes, assigned names and attributes."""
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            out.add(node.id)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, (ast.Store, ast.Del)):
            out.add(node.attr)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out.add(node.target.id)
        elif isinstance(node, ast.alias) and node.asname:
            out.add(node.asname)
    return {n for n in out if n.startswith("_")}


def _is_private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__") and name not in PUBLIC_UNDERSCORE


def _is_own_object(node: ast.expr) -> bool:
    """``self``, ``cls`` or ``super()``: the object's own (or its class's) members."""
    if isinstance(node, ast.Name):
        return node.id in ("self", "cls")
    return (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
            and node.func.id == "super")


def private_reach_ins(mod: Module, modules: dict[str, Module]) -> list[str]:
    tree = ast.parse(mod.path.read_text(encoding="utf-8"), str(mod.path))
    own = _defined_private(tree)
    imported_modules: set[str] = set()  # local names bound to first-party modules
    found: list[tuple[int, int, str]] = []
    where = f"{mod.name}:"
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if _first_party(a.name):
                    imported_modules.add(a.asname or a.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom):
            base = _resolve_from(mod, node)
            if not _first_party(base):
                continue
            for a in node.names:
                if f"{base}.{a.name}" in modules:
                    imported_modules.add(a.asname or a.name)
                if _is_private(a.name) and base != mod.name:
                    found.append((node.lineno, node.col_offset,
                                  f"{where}{node.lineno}: from {base} import {a.name}"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _is_private(node.attr):
            base = node.value
            if isinstance(base, ast.Name) and base.id in imported_modules:
                found.append((node.lineno, node.col_offset, f"{where}{node.lineno}: "
                              f"{base.id}.{node.attr} (another module's private name)"))
            elif not _is_own_object(base) and node.attr not in own:
                found.append((node.lineno, node.col_offset, f"{where}{node.lineno}: "
                              f"{ast.unparse(node)} (another object's private attribute)"))
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
              and node.func.id in ("getattr", "setattr", "hasattr", "delattr")
              and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant)
              and isinstance(node.args[1].value, str) and _is_private(node.args[1].value)
              and not _is_own_object(node.args[0]) and node.args[1].value not in own):
            found.append((node.lineno, node.col_offset, f"{where}{node.lineno}: "
                          f"{ast.unparse(node)} (another object's private attribute)"))
    return [text for *_, text in sorted(found)]


# --------------------------------------------------------------------------- the tests


@pytest.fixture(scope="module")
def modules() -> dict[str, Module]:
    return discover()


def test_every_installed_package_is_seen(modules):
    for pkg in PACKAGES:
        assert pkg in modules
    # function-level and relative imports are in the graph (the checks below rely on it)
    graph = import_graph(modules)
    dsts = {(e.src, e.dst) for edges in graph.values() for e in edges}
    assert ("ramiel_lab.registry", "ramiel_lab.config") in dsts  # inside a function
    assert ("ramiel_lab.control.pipeline", "ramiel_lab.estimation") in dsts  # `from ..`
    assert ("ramiel_lab_trials.hop", "ramiel_lab.control") in dsts  # the package __init__
    assert len(modules) > 30


def test_no_import_cycles(modules):
    cycles = find_cycles(import_graph(modules))
    text = "\n".join(format_cycle(c) for c in cycles)
    print(f"\n{len(cycles)} import cycle(s)" + (f":\n{text}" if cycles else ""))
    assert not cycles, f"import cycles:\n{text}"


def test_no_private_reach_ins(modules):
    found = [f for mod in modules.values() for f in private_reach_ins(mod, modules)]
    print(f"\n{len(found)} reach-in(s)" + "".join(f"\n{f}" for f in found))
    assert not found, "private names used from outside their module:\n" + "\n".join(found)


# ---- the checks themselves can fail (on a throwaway package) ----------------------------


def _fake_package(root: Path, files: dict[str, str]) -> dict[str, Module]:
    mods = {}
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
        parts = rel[:-3].split("/")
        is_pkg = parts[-1] == "__init__"
        name = ".".join(parts[:-1] if is_pkg else parts)
        mods[name] = Module(name, p, is_pkg)
    return mods


def test_cycle_detection_sees_function_level_and_package_init_cycles(tmp_path):
    mods = _fake_package(tmp_path, {
        "ramiel_lab/__init__.py": "",
        "ramiel_lab/a.py": "def f():\n    from . import b\n",  # function level
        "ramiel_lab/b.py": "from .a import f\n",
        "ramiel_lab/sub/__init__.py": "from .c import g\n",
        "ramiel_lab/sub/c.py": "from ..d import h\n",
        "ramiel_lab/d.py": "from .sub.leaf import x\n",  # runs sub/__init__ → c → d
        "ramiel_lab/sub/leaf.py": "x = 1\n",
    })
    cycles = sorted(format_cycle(c) for c in find_cycles(import_graph(mods)))
    assert cycles == [
        "ramiel_lab.a:2 -> ramiel_lab.b:1 -> ramiel_lab.a",
        "ramiel_lab.d:1 -> ramiel_lab.sub:1 -> ramiel_lab.sub.c:1 -> ramiel_lab.d",
    ]


def test_private_check_sees_imports_module_attributes_and_objects(tmp_path):
    mods = _fake_package(tmp_path, {
        "ramiel_lab/__init__.py": "",
        "ramiel_lab/a.py": "def _cfg(): pass\nclass A:\n    def __init__(self):\n"
                           "        self._model = 1\n",
        "ramiel_lab/b.py": "from .a import _cfg\nfrom . import a\nx = a._cfg\n"
                           "class B:\n    def f(self):\n        return self.other._model, "
                           "self._own, getattr(self.other, '_model')\n",
    })
    found = private_reach_ins(mods["ramiel_lab.b"], mods)
    assert [f.split(" (")[0] for f in found] == [
        "ramiel_lab.b:1: from ramiel_lab.a import _cfg",
        "ramiel_lab.b:3: a._cfg",
        "ramiel_lab.b:6: self.other._model",
        "ramiel_lab.b:6: getattr(self.other, '_model')",
    ]
    assert private_reach_ins(mods["ramiel_lab.a"], mods) == []
