"""The package layering the README draws holds in the code: every import (function-level ones included) goes to
the same package or to a package below, and no two modules import each other."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent / "kgtool"

# bottom to top, as README.md's Architecture draws it; a package imports only from its own row or below (and
# never from a package that imports it back)
LAYERS = [
    {"errors", "jsonio", "vocab", "actions", "console", "cores", "figures", "builds", "hashes", "artifacts", "verify",
     "kgtool"},
    {"sim"},
    {"scenes"},
    {"graph", "embeddings", "rewards", "agents"},
    {"vision", "thor"},
    {"train"},
    {"evaluate"},
    {"pipeline"},
    {"cli", "__main__"},
]
# known exceptions, each owned by an open issue (remove the line when it is fixed)
ALLOWED_MODULE_CYCLES: list[set[str]] = []
ALLOWED_UPWARD: set[tuple[str, str]] = set()


def _modules() -> dict[str, Path]:
    out = {}
    for p in ROOT.rglob("*.py"):
        parts = p.relative_to(ROOT.parent).with_suffix("").parts
        name = ".".join(parts)
        out[name.removesuffix(".__init__")] = p
    return out


def _imports(path: Path, known: set[str]) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        names: list[str] = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        found |= {n for n in names if n in known}
    return found


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "kgtool"


def _layer(package: str) -> int:
    for i, row in enumerate(LAYERS):
        if package in row:
            return i
    raise AssertionError(f"package {package!r} is not in the README's layers (add it to LAYERS and README.md)")


def test_every_import_goes_down_or_sideways():
    mods = _modules()
    known = set(mods)
    bad = []
    for name, path in sorted(mods.items()):
        mine = _layer(_package(name))
        for target in sorted(_imports(path, known)):
            theirs = _layer(_package(target))
            if theirs > mine and (name, target) not in ALLOWED_UPWARD:
                bad.append(f"{name} -> {target}")
    assert bad == []


def test_no_package_imports_a_package_that_imports_it_back():
    mods = _modules()
    known = set(mods)
    edges: dict[str, set[str]] = {}
    for name, path in mods.items():
        for target in _imports(path, known):
            if _package(target) != _package(name):
                edges.setdefault(_package(name), set()).add(_package(target))
    allowed = {tuple(sorted((_package(a), _package(b)))) for a, b in ALLOWED_UPWARD}
    pairs = sorted((a, b) for a in edges for b in edges[a] if a < b and a in edges.get(b, ()))
    pairs = [p for p in pairs if p not in allowed]
    assert pairs == []


def test_no_module_cycles():
    mods = _modules()
    known = set(mods)
    graph = {name: _imports(path, known) - {name} for name, path in mods.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(comp)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    # a package's __init__ importing its own modules is not a cycle of jobs
    cycles = [c for c in cycles if c not in ALLOWED_MODULE_CYCLES]
    assert cycles == []


def test_every_function_level_import_says_why_it_is_lazy():
    """Imports belong at the top of a module; one inside a function is marked ``# lazy: <reason>`` (a heavy
    library it keeps unloaded, or the CLI's start-up), docs/contributing.md."""
    unmarked = []
    for _name, path in sorted(_modules().items()):
        source = path.read_text(encoding="utf-8")
        lines = source.splitlines()
        for fn in ast.walk(ast.parse(source)):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    text = "\n".join(lines[node.lineno - 1:node.end_lineno])
                    if "# lazy: " not in text:
                        unmarked.append(f"{path.relative_to(ROOT.parent)}:{node.lineno}")
    assert sorted(set(unmarked)) == []


LONGEST_FUNCTION = 80  # lines, from ``def`` to the last line of the body
KEPT_WHOLE = "Kept whole"  # the docstring marker of a longer function, with the reason and its benchmark
# functions still over the limit, each owned by an open issue (remove the line when it is split)
ALLOWED_LONG: set[str] = set()


def _unexplained_long_functions(source: str, where: str) -> list[str]:
    """``where:name (N lines)`` of every function (methods and nested ones included) in ``source`` longer than
    LONGEST_FUNCTION lines whose docstring lacks KEPT_WHOLE or a benchmarks/ script."""
    out = []
    for fn in ast.walk(ast.parse(source)):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        assert fn.end_lineno is not None
        lines = fn.end_lineno - fn.lineno + 1
        doc = ast.get_docstring(fn) or ""
        if lines > LONGEST_FUNCTION and (KEPT_WHOLE not in doc or "benchmarks/" not in doc):
            out.append(f"{where}:{fn.name} ({lines} lines)")
    return out


def test_no_function_runs_over_80_lines_without_its_reason():
    """Issue 37: a function over 80 lines is split into functions with one job each, or its docstring says
    "Kept whole" with the reason (a hot loop kept whole for speed) and names the benchmarks/ script that times
    it."""
    unexplained = []
    for _name, path in sorted(_modules().items()):
        where = path.relative_to(ROOT.parent).as_posix()
        unexplained += [u for u in _unexplained_long_functions(path.read_text(encoding="utf-8"), where)
                        if u.rsplit(" (", 1)[0] not in ALLOWED_LONG]
    assert unexplained == []


def _function(lines: int, doc: str = "", indent: str = "") -> str:
    body = "".join(f"{indent}    x{i} = {i}\n" for i in range(lines - 1 - (1 if doc else 0)))
    return f"{indent}def f():\n" + (f'{indent}    """{doc}"""\n' if doc else "") + body


def test_the_long_function_rule_flags_what_it_should():
    assert _unexplained_long_functions(_function(80), "m.py") == []
    assert _unexplained_long_functions(_function(81), "m.py") == ["m.py:f (81 lines)"]
    assert _unexplained_long_functions(_function(81, "A loop."), "m.py") == ["m.py:f (81 lines)"]
    assert _unexplained_long_functions(_function(81, "Kept whole for speed."), "m.py") == ["m.py:f (81 lines)"]
    assert _unexplained_long_functions(_function(81, "Kept whole for speed: benchmarks/b.py."), "m.py") == []
    method = "class C:\n" + _function(81, indent="    ")
    assert _unexplained_long_functions(method, "m.py") == ["m.py:f (81 lines)"]
