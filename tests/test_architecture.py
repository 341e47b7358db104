"""Imports run one way, as docs/INTERFACES.md ("Import order") promises; no module imports itself back.

The package's source is parsed with :mod:`ast` (nothing is imported): every ``import`` and ``from ...
import`` anywhere in a module (top level, inside functions and classes, under ``TYPE_CHECKING``)
and every lazy string that names a module (``"dearllava.x.y"`` or a registry entry
``"dearllava.x.y:function"``, as in :mod:`dearllava.lazy` registries and ``cli/main.py``'s
``SUBCOMMAND_MODULES``) is an arrow from the module that holds it to the module it names.

* **Layers**: an arrow may point from a package to a package of a lower layer, to a shared leaf
  module, or inside one package; within a layer only the arrows in :data:`SAME_LAYER` are allowed.
* **Cycles**: no two modules may reach each other through arrows (a hidden function-level import
  that closes a loop counts).
* **Lazy strings** name modules (and functions) that exist.
* **Adapter names** (``*_ADAPTER = "..."``) are defined once, in ``models/vlm/adapters.py``.
"""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from functools import cache, lru_cache
from pathlib import Path

import dearllava

SRC = Path(dearllava.__file__).resolve().parent
ROOT = SRC.name  # "dearllava"

#: Top to bottom (docs/INTERFACES.md): cli -> console/robot -> agent/eval/train -> models/sim/data ->
#: control -> losses/costmap -> geometry. A new package must be placed here (and in the docs).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("cli",),
    ("console", "robot"),
    ("agent", "eval", "train"),
    ("models", "sim", "data", "refine"),
    ("control",),
    ("losses", "costmap"),
    ("geometry",),
)
#: Modules anyone may import; they import only each other (errors at the bottom).
SHARED_LEAVES = ("errors", "planning", "lazy", "safeio")
#: The only arrows allowed between two packages of one layer.
SAME_LAYER = {
    ("console", "robot"),  # the operator page shows the robot runtime's events
    ("agent", "eval"),  # the agent drives through eval's closed loop (never the other way)
    ("models", "data"),  # datasets' items / grounding samples feed the models
    ("sim", "data"),  # the simulator writes iPlanner folders and grounding samples
    ("losses", "costmap"),  # the imperative loss looks up cost maps
}
#: Cycles being broken elsewhere, each with its owner; the test fails once one is gone (remove it).
KNOWN_CYCLES: dict[frozenset[str], str] = {}

LAZY_STRING = re.compile(r"dearllava(?:\.\w+)+(?::\w+)?")
ADAPTER_HOME = "dearllava.models.vlm.adapters"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@lru_cache(maxsize=1)
def modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(SRC.rglob("*.py"))}


@cache
def tree(name: str) -> ast.Module:
    path = modules()[name]
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def _existing(name: str) -> str | None:
    """``name`` or its nearest enclosing module that exists (``a.b.func`` -> ``a.b``)."""
    mods = modules()
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def package_of(module: str) -> str:
    """``dearllava.eval.runner`` -> ``eval``; ``dearllava.errors`` -> ``errors``; the root -> ``""``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def imports_of(module: str) -> list[tuple[str, int, str]]:
    """``(target module, line, how)`` for every arrow out of ``module`` (how: ``import`` | ``string``)."""
    mods = modules()
    is_pkg = mods[module].name == "__init__.py"
    out = []
    for node in ast.walk(tree(module)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == ROOT:
                    out.append((_existing(alias.name), node.lineno, "import"))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_pkg else module.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                src = ".".join(base + ([node.module] if node.module else []))
            else:
                src = node.module or ""
            if src.split(".")[0] != ROOT:
                continue
            for alias in node.names:
                sub = f"{src}.{alias.name}"
                # `from pkg import submodule` names the submodule; `from pkg import name` the package
                out.append((sub if sub in mods else _existing(src), node.lineno, "import"))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and LAZY_STRING.fullmatch(node.value):
            out.append((_existing(node.value.partition(":")[0]), node.lineno, "string"))
    return [(t, line, how) for t, line, how in out if t is not None and t != module]


def graph() -> dict[str, set[str]]:
    return {m: {t for t, _, _ in imports_of(m)} for m in modules()}


def _rank() -> dict[str, int]:
    return {pkg: i for i, layer in enumerate(LAYERS) for pkg in layer}


def arrow_allowed(src_pkg: str, dst_pkg: str) -> bool:
    if src_pkg == dst_pkg or dst_pkg == "":
        return src_pkg == dst_pkg
    if dst_pkg in SHARED_LEAVES:
        return True
    if src_pkg in SHARED_LEAVES or src_pkg == "":
        return False
    rank = _rank()
    if rank[src_pkg] == rank[dst_pkg]:
        return (src_pkg, dst_pkg) in SAME_LAYER
    return rank[src_pkg] < rank[dst_pkg]


def test_every_package_has_a_layer():
    placed = set(_rank()) | set(SHARED_LEAVES) | {""}
    found = {package_of(m) for m in modules()}
    assert found - placed == set(), (
        f"packages without a place in the import order: {sorted(found - placed)}; add them to LAYERS here "
        "and to docs/INTERFACES.md"
    )


def test_imports_follow_the_layers():
    bad = []
    for m in modules():
        for target, line, how in imports_of(m):
            a, b = package_of(m), package_of(target)
            if a != b and not arrow_allowed(a, b):
                bad.append(f"{modules()[m].relative_to(SRC.parent)}:{line}: {a or ROOT} -> {b} ({how} {target})")
    assert not bad, "imports against the documented order (docs/INTERFACES.md):\n" + "\n".join(sorted(set(bad)))


def _cycles(g: dict[str, set[str]]) -> list[set[str]]:
    """Strongly connected components with more than one module (iterative Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found = []
    counter = 0
    for root, succ in g.items():
        if root in index:
            continue
        work = [(root, iter(sorted(succ)))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(g.get(w, ())))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = set()
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.add(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        found.append(comp)
    return found


def test_cycle_finder_finds_hidden_cycles():
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert _cycles(g) == [{"a", "b", "c"}]


def test_no_import_cycles():
    cycles = [frozenset(c) for c in _cycles(graph())]
    new = [sorted(c) for c in cycles if c not in KNOWN_CYCLES]
    gone = [sorted(c) for c in KNOWN_CYCLES if c not in cycles]
    assert not new, "modules that import each other (directly or through others, in functions too):\n" + \
        "\n".join(" <-> ".join(c) for c in new)
    assert not gone, f"known cycles now broken, remove them from KNOWN_CYCLES: {gone}"


def _top_level_names(module: str) -> set[str]:
    names = set()
    for node in tree(module).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for t in node.targets if isinstance(node, ast.Assign) else [node.target]:
                names |= {n.id for n in ast.walk(t) if isinstance(n, ast.Name)}
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names |= {(a.asname or a.name).split(".")[0] for a in node.names}
    return names


def test_lazy_strings_name_what_exists():
    mods = modules()
    bad = []
    for m in mods:
        for node in ast.walk(tree(m)):
            if not (isinstance(node, ast.Constant) and isinstance(node.value, str)
                    and LAZY_STRING.fullmatch(node.value)):
                continue
            name, _, func = node.value.partition(":")
            where = f"{mods[m].relative_to(SRC.parent)}:{node.lineno}"
            if func:
                if name not in mods:
                    bad.append(f"{where}: {node.value!r}: no module {name}")
                elif func not in _top_level_names(name):
                    bad.append(f"{where}: {node.value!r}: {name} defines no {func}")
            elif name not in mods:
                bad.append(f"{where}: {node.value!r}: no such module")
    assert not bad, "\n".join(bad)


def test_subcommand_modules_exist():
    from dearllava.cli.main import SUBCOMMAND_MODULES

    assert [m for m in SUBCOMMAND_MODULES if m not in modules()] == []


def test_adapter_names_are_defined_once():
    """``PLANNING_ADAPTER`` / ``GROUNDING_ADAPTER`` (any ``*_ADAPTER`` string constant) live in
    ``models/vlm/adapters.py``; everyone else imports them."""
    defined = defaultdict(list)
    for m in modules():
        for node in tree(m).body:
            if isinstance(node, (ast.Assign, ast.AnnAssign)) and isinstance(node.value, ast.Constant) \
                    and isinstance(node.value.value, str):
                for t in node.targets if isinstance(node, ast.Assign) else [node.target]:
                    if isinstance(t, ast.Name) and t.id.endswith("_ADAPTER"):
                        defined[t.id].append(m)
    assert defined, "no adapter names found"
    elsewhere = {k: v for k, v in defined.items() if v != [ADAPTER_HOME]}
    assert not elsewhere, f"adapter names defined outside {ADAPTER_HOME} (import them from there): {elsewhere}"


def test_the_rules_catch_known_bad_arrows():
    assert not arrow_allowed("eval", "agent") and arrow_allowed("agent", "eval")
    assert not arrow_allowed("models", "sim") and not arrow_allowed("sim", "models")
    assert not arrow_allowed("train", "eval") and not arrow_allowed("data", "models")
    assert not arrow_allowed("geometry", "costmap") and not arrow_allowed("errors", "geometry")
    assert arrow_allowed("cli", "geometry") and arrow_allowed("sim", "control") and arrow_allowed("control", "errors")
    assert not arrow_allowed("control", "sim") and not arrow_allowed("robot", "console")
