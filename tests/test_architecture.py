"""The layout's rules, checked on the source (``ast``; nothing is imported).

Three packages in layers, each importing only the ones below it::

    vntsmc_cli  ->  tuning  ->  vntsmc_jax

* the libraries (``tuning``, ``vntsmc_jax``) print nothing, draw nothing (no matplotlib)
  and name no command-line flag in their strings (the CLI words its own errors);
* no package imports another one's private modules or names (``_x``);
* the import graph of the modules, function-level imports included, has no cycle
  (imports under ``if TYPE_CHECKING:`` do not run and are left out).
* the subcommand modules of ``vntsmc_cli`` (``SUBCOMMANDS``) only parse arguments: at
  their top level they import the job specs, ``join`` and each other, no library and
  no JAX (the job is imported when its subcommand runs).

``docs/architecture.md`` draws the graph these tests keep.
"""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Lowest layer first: a package may import the ones before it.
LAYERS = ("vntsmc_jax", "tuning", "vntsmc_cli")
LIBRARIES = ("vntsmc_jax", "tuning")
FLAG = re.compile(r"(?<![\w-])--[A-Za-z]")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@cache
def modules() -> dict[str, tuple[Path, ast.Module]]:
    out = {}
    for pkg in LAYERS:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            out[_module_name(path)] = (path, ast.parse(path.read_text(), str(path)))
    return out


def _is_package(name: str) -> bool:
    return modules()[name][0].name == "__init__.py"


def _type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _nodes(tree: ast.AST):
    """Every node, without the bodies of ``if TYPE_CHECKING:``."""
    todo = [tree]
    while todo:
        node = todo.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _type_checking(child):
                todo.extend(child.orelse)
                continue
            todo.append(child)


def imports(name: str):
    """``(target module or package, imported names, line)`` of each import in ``name``."""
    path, tree = modules()[name]
    here = name if _is_package(name) else name.rpartition(".")[0]
    for node in _nodes(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, (), node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            yield target, tuple(a.name for a in node.names), node.lineno


def _package(module: str) -> str:
    return module.split(".")[0]


def graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports (``from pkg import submodule`` included)."""
    known = modules()
    g = {m: set() for m in known}
    for m in known:
        for target, names, _ in imports(m):
            if _package(target) not in LAYERS:
                continue
            subs = [f"{target}.{n}" for n in names if f"{target}.{n}" in known]
            if subs:
                g[m].update(subs)
            if len(subs) < len(names) or not names:
                g[m].add(target)
    return g


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (or a self-import)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(g.get(v, ())):
            if w not in g:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in g[v]:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def _in(pkgs) -> list[str]:
    return [m for m in modules() if _package(m) in pkgs]


def _docstrings(tree: ast.AST) -> set[int]:
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                ids.add(id(body[0].value))
    return ids


def test_the_source_tree_is_found():
    names = set(modules())
    assert {"vntsmc_jax", "tuning", "vntsmc_cli", "tuning.driver"} <= names


def test_libraries_do_not_print():
    bad = [f"{m}:{n.lineno}" for m in _in(LIBRARIES) for n in _nodes(modules()[m][1])
           if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == "print"]
    assert not bad, f"print() in a library module: {bad}"


def test_libraries_do_not_draw():
    bad = [f"{m}:{line}" for m in _in(LIBRARIES) for target, _, line in imports(m)
           if _package(target) == "matplotlib"]
    assert not bad, f"matplotlib imported by a library module: {bad}"


def test_packages_import_only_downward():
    bad = []
    for m in modules():
        own = LAYERS.index(_package(m))
        for target, _, line in imports(m):
            if _package(target) in LAYERS and LAYERS.index(_package(target)) > own:
                bad.append(f"{m}:{line} imports {target}")
    assert not bad, bad


def _private(part: str) -> bool:
    return part.startswith("_") and not part.startswith("__")


def test_no_private_import_across_packages():
    bad = []
    for m in modules():
        for target, names, line in imports(m):
            pkg = _package(target)
            if pkg not in LAYERS or pkg == _package(m):
                continue
            if any(_private(p) for p in target.split(".")) or any(_private(n) for n in names):
                bad.append(f"{m}:{line} imports {target} {list(names)}")
    assert not bad, f"private names used across packages: {bad}"


def _private_definitions(tree: ast.AST) -> set[str]:
    """Private names a module defines: functions, methods, classes and ``self._x`` slots."""
    out = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            out.add(n.name)
        elif isinstance(n, ast.Attribute) and isinstance(n.ctx, ast.Store):
            out.add(n.attr)
    return {x for x in out if _private(x)}


def test_no_private_attribute_of_another_module():
    """``obj._name`` where ``_name`` is defined by another project module, not this one."""
    own = {m: _private_definitions(t) for m, (_, t) in modules().items()}
    bad = []
    for m, (_, tree) in modules().items():
        elsewhere = set().union(*(v for k, v in own.items() if k != m)) - own[m]
        for n in _nodes(tree):
            if (isinstance(n, ast.Attribute) and n.attr in elsewhere
                    and not (isinstance(n.value, ast.Name) and n.value.id in ("self", "cls"))):
                bad.append(f"{m}:{n.lineno} .{n.attr}")
    assert not bad, f"private attributes of another module used: {bad}"


def test_import_graph_is_acyclic():
    found = cycles(graph())
    assert not found, f"import cycles: {found}"


def test_libraries_name_no_cli_flag():
    bad = []
    for m in _in(LIBRARIES):
        tree = modules()[m][1]
        docs = _docstrings(tree)
        for n in _nodes(tree):
            if (isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs
                    and FLAG.search(n.value)):
                bad.append(f"{m}:{n.lineno} {n.value[:40]!r}")
    assert not bad, f"library strings naming a command-line flag: {bad}"


def _top_level_imports(name: str):
    """``(target, line)`` of the imports ``name`` runs when it is imported (not those in
    its functions)."""
    path, tree = modules()[name]
    here = name.rpartition(".")[0]
    todo = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        if isinstance(node, ast.If) and _type_checking(node):
            todo.extend(node.orelse)
            continue
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            base = here.split(".")[:len(here.split(".")) - node.level + 1] if node.level else []
            target = ".".join(base + ([node.module] if node.module else [])) or node.module
            for a in node.names:
                sub = f"{target}.{a.name}"
                yield (sub if sub in modules() else target), node.lineno
        else:
            todo.extend(ast.iter_child_nodes(node))


def subcommand_modules() -> list[str]:
    """The modules of ``vntsmc_cli.SUBCOMMANDS`` (read from the source)."""
    for node in modules()["vntsmc_cli"][1].body:
        targets = node.targets if isinstance(node, ast.Assign) else [getattr(node, "target", None)]
        if "SUBCOMMANDS" in {getattr(t, "id", None) for t in targets}:
            return sorted(module for module, _ in ast.literal_eval(node.value).values())
    raise AssertionError("no SUBCOMMANDS in vntsmc_cli/__init__.py")


def test_subcommand_modules_only_parse_arguments():
    subs = subcommand_modules()
    assert {"vntsmc_cli.study", "vntsmc_cli.tune", "vntsmc_cli.bench"} <= set(subs)
    allowed = {"vntsmc_cli.jobs.specs", "vntsmc_cli.join", *subs}
    bad = [f"{m}:{line} imports {target}" for m in subs for target, line in _top_level_imports(m)
           if (_package(target) in LAYERS and target not in allowed)
           or _package(target) in ("jax", "jaxlib", "numpy", "matplotlib")]
    assert not bad, f"a subcommand module imports more than argument parsing: {bad}"


@pytest.mark.parametrize("edges, expect", [
    ({"a": {"b"}, "b": {"a"}, "c": set()}, [["a", "b"]]),
    ({"a": {"b"}, "b": {"c"}, "c": set()}, []),
    ({"a": {"a"}}, [["a"]]),
])
def test_the_cycle_finder(edges, expect):
    assert cycles(edges) == expect
