"""Imports flow one way, floor by floor; every module of ``src/sdp`` is on a floor; no import cycles; no loops between
the parts of a package (its modules and folders).

The floors and what each package may import are the table between the ``floors`` markers of docs/design.md (section
2), read here: the one description of the layering."""

import ast
import pathlib
import re
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "sdp"
DESIGN = ROOT / "docs" / "design.md"
FLOOR_ORDER = ("base", "layers", "parts", "policies", "training", "workflows", "interface", "root")


def _floor_table() -> list[tuple[str, str, set[str]]]:
    """``(floor, package, names it may import)`` per row of docs/design.md's floors table; ``base`` expanded to the
    base floor's packages."""
    text = DESIGN.read_text()
    block = text[text.index("<!-- floors -->"):text.index("<!-- /floors -->")]
    rows = []
    for line in block.splitlines()[3:]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        floor, package, imports = cells[0], cells[1].strip("`"), cells[2]
        rows.append((floor, package, {n.strip().strip("`") for n in imports.split(",") if n.strip()}))
    base = {pkg for floor, pkg, _ in rows if floor == "base"}
    return [(floor, pkg, (names - {"base"}) | (base if "base" in names else set())) for floor, pkg, names in rows]


FLOORS = _floor_table()
BASE = {pkg for floor, pkg, _ in FLOORS if floor == "base"}
# top-level module or package of sdp -> the other top-level names of sdp it may import
ALLOWED: dict[str, set[str]] = {pkg: names for _, pkg, names in FLOORS}


def test_the_floors_table_imports_only_downwards():
    """Every name a row allows is a package on a lower floor, or on its own floor one way only (or the package root),
    and every row's floor is known."""
    floor_of = {pkg: floor for floor, pkg, _ in FLOORS}
    assert set(floor_of.values()) <= set(FLOOR_ORDER), sorted(set(floor_of.values()) - set(FLOOR_ORDER))
    assert re.search(r"\| floor \| package \| imports \|", DESIGN.read_text())
    bad = []
    for floor, pkg, names in FLOORS:
        for name in names - {"sdp"}:
            if name not in floor_of:
                bad.append(f"{pkg} may import {name}, which is not in the table")
            elif floor != "root" and FLOOR_ORDER.index(floor_of[name]) > FLOOR_ORDER.index(floor):
                bad.append(f"{pkg} ({floor}) may import {name} ({floor_of[name]}): a higher floor")
            elif pkg in ALLOWED[name]:
                bad.append(f"{pkg} and {name} may import each other")
    assert not bad, "\n".join(bad)


def _top(path: pathlib.Path) -> str:
    return path.relative_to(SRC).parts[0].removesuffix(".py")


def _imports(path: pathlib.Path, module_level_only: bool = False) -> set[str]:
    """Full names of the sdp modules ``path`` imports (relative imports resolved)."""
    tree = ast.parse(path.read_text())
    package = list(path.relative_to(SRC.parent).parts[:-1])  # the package a relative import starts from
    nodes = tree.body if module_level_only else ast.walk(tree)
    found = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name == "sdp" or a.name.startswith("sdp.")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod == "sdp" or mod.startswith("sdp."):
                found.add(mod)
                where = SRC.parent.joinpath(*mod.split("."))
                found |= {f"{mod}.{a.name}" for a in node.names  # `from pkg import module`
                          if (where / a.name).is_dir() or (where / f"{a.name}.py").is_file()}
    return found


def _files() -> list[pathlib.Path]:
    return sorted(SRC.rglob("*.py"))


def test_every_module_is_on_a_floor():
    tops = {_top(f) for f in _files()}
    assert tops <= set(ALLOWED), f"not placed on a floor in docs/design.md: {sorted(tops - set(ALLOWED))}"
    assert set(ALLOWED) <= tops, f"floors name packages that do not exist: {sorted(set(ALLOWED) - tops)}"


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_imports_flow_one_way(package):
    bad = []
    for f in _files():
        if _top(f) != package:
            continue
        for name in _imports(f):
            parts = name.split(".")
            target = parts[1] if len(parts) > 1 else "sdp"
            if target != package and target not in ALLOWED[package]:
                bad.append(f"{f.relative_to(SRC)} imports {name}")
    assert not bad, "\n".join(sorted(set(bad)))


def _module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_no_import_cycles_at_module_level():
    """Module-level imports between sdp modules form no cycle (imports inside functions are lazy and may close one)."""
    modules = {_module_name(f): f for f in _files()}
    graph = {n: sorted(m for m in _imports(f, module_level_only=True) if m in modules and m != n)
             for n, f in modules.items()}
    done: set[str] = set()

    def find_cycle(node: str, path: list[str]) -> list[str] | None:
        if node in path:
            return path[path.index(node):] + [node]
        if node in done:
            return None
        for nxt in graph[node]:
            if (cycle := find_cycle(nxt, path + [node])) is not None:
                return cycle
        done.add(node)
        return None

    for n in sorted(graph):
        cycle = find_cycle(n, [])
        assert cycle is None, "import cycle: " + " -> ".join(cycle)


def _part(package: str, module: str) -> str | None:
    """The direct part of ``package`` (a module or a folder; ``(init)`` for the package's own ``__init__``) that
    holds ``module``, or None when ``module`` is outside it."""
    if module == package:
        return "(init)"
    if not module.startswith(package + "."):
        return None
    return module[len(package) + 1:].split(".")[0]


def _first_loop(graph: dict[str, set[str]]) -> list[str] | None:
    """A cycle of ``graph`` (node -> successors) as a path that ends where it starts, or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(node: str, path: list[str]) -> list[str] | None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if state.get(nxt) is None and (loop := visit(nxt, path + [nxt])):
                return loop
        state[node] = 2
        return None

    for node in sorted(graph):
        if state.get(node) is None and (loop := visit(node, [node])):
            return loop
    return None


def test_no_loops_between_the_parts_of_any_package():
    """Inside every package (folders included), its modules and sub-folders import one another without a loop, lazy
    imports inside functions and imports of the package's own ``__init__`` counted."""
    modules = {_module_name(f): f for f in _files()}
    packages = sorted({_module_name(f) for f in _files() if f.name == "__init__.py"})
    loops = []
    for package in packages:
        graph: dict[str, set[str]] = {}
        for name, f in modules.items():
            a = _part(package, name)
            if a is None:
                continue
            for target in _imports(f):
                b = _part(package, target)
                if b is not None and b != a:
                    graph.setdefault(a, set()).add(b)
        loop = _first_loop(graph)
        if loop:
            loops.append(f"{package}: {' -> '.join(loop)}")
    assert not loops, "\n".join(loops)


def test_old_module_paths_still_import():
    import importlib
    import warnings

    from sdp._moved import MOVED

    for old, new in MOVED.items():
        sys.modules.pop(old, None)  # imported already by another test: import it again, so that it warns again
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            mod = importlib.import_module(old)
        assert mod is importlib.import_module(new), old
        assert any(new in str(w.message) for w in caught), f"importing {old} gave no warning naming {new}"


def test_package_imports_without_heavy_modules():
    import subprocess
    import sys

    code = ("import sys, sdp, sdp.cli; sdp.cli.build_parser(); "
            "print(sorted(m for m in ('mujoco','diffusers','h5py') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]", f"`sdp --help` imports heavy modules: {out}"
