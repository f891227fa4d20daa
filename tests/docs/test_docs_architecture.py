"""docs/ARCHITECTURE.md against the code: the table of which unit may import which is
the import graph of rdbev_data and the CLI, and its list of exceptions to the import
rule is exactly the set of imports that break it."""

from __future__ import annotations

import ast
import functools
import importlib
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
DOC = (REPO / "docs" / "ARCHITECTURE.md").read_text("utf-8")
HINT = "update the tables of docs/ARCHITECTURE.md with the change (or undo the import)"


def _names(cell: str) -> set[str]:
    return set(re.findall(r"`([^`]+)`", cell))


def _rows(heading: str) -> list[list[str]]:
    section = DOC.split(heading, 1)[1]
    rows = []
    for line in section.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if cells[0].startswith("`"):
                rows.append(cells)
        elif rows:
            break
    return rows


def documented_graph() -> dict[str, set[str]]:
    return {
        next(iter(_names(unit))): _names(allowed)
        for unit, _job, allowed in _rows("## Packages and what each may import")
    }


def documented_exceptions() -> set[tuple[str, str, str]]:
    return {
        (next(iter(_names(where))), next(iter(_names(module))), name)
        for where, module, names in _rows("**Exceptions today.**")
        for name in _names(names)
    }


def _unit_of(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    if parts[0] == "cli":
        return "cli"
    if len(parts) == 2:
        return "rdbev_data" if parts[1] == "__init__" else parts[1]
    return parts[1]


@functools.cache
def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """(absolute module, imported names) of every import of rdbev in ``path``, lazy
    imports inside functions included."""
    rel = path.relative_to(REPO).with_suffix("").parts
    package = ["rdbev_cli", *rel[1:-1]] if rel[0] == "cli" else list(rel[:-1])
    found = []
    for node in ast.walk(ast.parse(path.read_text("utf-8"))):
        if isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            module = ".".join([*base, node.module] if node.module else base)
            found.append((module, [a.name for a in node.names]))
        elif isinstance(node, ast.Import):
            found += [(a.name, []) for a in node.names]
    return [(m, n) for m, n in found if m.split(".")[0] == "rdbev_data"]


def _target(module: str, name: str) -> str:
    """The unit that ``from module import name`` reaches."""
    parts = module.split(".")
    if len(parts) == 1:
        return (
            name
            if (REPO / "rdbev_data" / f"{name}.py").exists()
            or (REPO / "rdbev_data" / name).is_dir()
            else "rdbev_data"
        )
    return parts[1]


def _sources() -> list[Path]:
    return sorted((REPO / "rdbev_data").rglob("*.py")) + sorted((REPO / "cli").rglob("*.py"))


def actual_graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for path in _sources():
        unit = _unit_of(path)
        edges = graph.setdefault(unit, set())
        for module, names in _imports(path):
            for name in names or [""]:
                target = _target(module, name)
                if target != unit:
                    edges.add(target)
    return graph


def _exported(package: str) -> set[str]:
    """The ``__all__`` of ``rdbev_data.<package>``, read from its source (importing
    every package would pull in torch, open3d and numba compilation); a package that
    computes it (``model``, whose ``__init__`` imports nothing heavy) is imported."""
    tree = ast.parse((REPO / "rdbev_data" / package / "__init__.py").read_text("utf-8"))
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets
        ):
            try:
                return set(ast.literal_eval(node.value))
            except ValueError:
                return set(importlib.import_module(f"rdbev_data.{package}").__all__)
    return set()


def actual_exceptions() -> set[tuple[str, str, str]]:
    """Imports of a name from another unit's submodule that its ``__init__`` does not
    export (or of a private name from a module unit)."""
    found = set()
    for path in _sources():
        unit = _unit_of(path)
        for module, names in _imports(path):
            parts = module.split(".")
            if len(parts) < 2 or parts[1] == unit:
                continue
            is_package = (REPO / "rdbev_data" / parts[1]).is_dir()
            public = _exported(parts[1]) if is_package else set()
            for name in names:
                private = (len(parts) > 2 and name not in public) if is_package else name[0] == "_"
                if private:
                    found.add((path.relative_to(REPO).as_posix(), module, name))
    return found


def test_every_unit_is_in_the_table() -> None:
    units, listed = {_unit_of(p) for p in _sources()}, set(documented_graph())
    assert units - listed == set(), f"units not in the table; {HINT}"
    assert listed - units == set(), f"units in the table that are gone; {HINT}"


def test_import_graph_matches_the_table() -> None:
    documented, actual = documented_graph(), actual_graph()
    extra = {u: sorted(actual[u] - documented.get(u, set())) for u in actual}
    unused = {u: sorted(documented[u] - actual.get(u, set())) for u in documented}
    extra = {u: v for u, v in extra.items() if v}
    unused = {u: v for u, v in unused.items() if v}
    assert not extra, f"imports the table does not allow: {extra}; {HINT}"
    assert not unused, f"allowed imports no longer made: {unused}; {HINT}"


def test_exceptions_to_the_import_rule_are_listed() -> None:
    documented, actual = documented_exceptions(), actual_exceptions()
    assert actual - documented == set(), f"private imports not listed; {HINT}"
    assert documented - actual == set(), f"listed exceptions that are gone; {HINT}"


def test_the_checks_see_a_private_import() -> None:
    assert ("rdbev_data/export.py", "rdbev_data.store._records", "ROOT_KEY") in (
        actual_exceptions()
    )
    assert "sources" in actual_graph()["ingest"]
