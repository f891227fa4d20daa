"""docs/ARCHITECTURE.md against the code: the table of which unit may import which is
the import graph of rdbev_data and the CLI, and no unit imports a name another unit does
not export (the import rule has no exceptions; tests and benchmarks are not checked)."""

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
    return _imports_in(path.relative_to(REPO).as_posix(), path.read_text("utf-8"))


def _imports_in(rel_path: str, text: str) -> list[tuple[str, list[str]]]:
    """:func:`_imports` of the source ``text`` of the file ``rel_path`` (from the repo root)."""
    rel = Path(rel_path).with_suffix("").parts
    package = ["rdbev_cli", *rel[1:-1]] if rel[0] == "cli" else list(rel[:-1])
    found = []
    for node in ast.walk(ast.parse(text)):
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


def private_imports(
    rel_path: str, imports: list[tuple[str, list[str]]]
) -> set[tuple[str, str, str]]:
    """The ``imports`` of the file ``rel_path`` that break the rule, as (file, module,
    name): anything from another unit's private module (``_x.py``), a name from its
    public submodule that the unit's ``__init__`` does not export, a private name from a
    module unit."""
    unit = _unit_of(REPO / rel_path)
    found = set()
    for module, names in imports:
        parts = module.split(".")
        if len(parts) < 2 or parts[1] == unit:
            continue
        is_package = (REPO / "rdbev_data" / parts[1]).is_dir()
        public = _exported(parts[1]) if is_package else set()
        in_private_module = any(part.startswith("_") for part in parts[2:])
        for name in names:
            if is_package:
                private = in_private_module or (len(parts) > 2 and name not in public)
            else:
                private = name.startswith("_")
            if private:
                found.add((rel_path, module, name))
    return found


def actual_private_imports() -> set[tuple[str, str, str]]:
    found: set[tuple[str, str, str]] = set()
    for path in _sources():
        rel_path = path.relative_to(REPO).as_posix()
        found |= private_imports(rel_path, _imports(path))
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


def test_no_unit_imports_another_units_private_names() -> None:
    found = sorted(actual_private_imports())
    assert found == [], (
        f"private imports across units (file, module, name): {found}; import the name "
        "from the unit's package, exporting it there (its __init__'s __all__) if need be"
    )


def test_the_checks_see_a_private_import() -> None:
    source = (
        "from .store import open_dataset\n"
        "from .store._records import ROOT_KEY\n"
        "from .split import _private\n"
        "from .eval.metrics import average_precision\n"
        "def f():\n"
        "    from rdbev_data.store._remote import local_path\n"
    )
    found = private_imports("rdbev_data/export.py", _imports_in("rdbev_data/export.py", source))
    assert found == {
        ("rdbev_data/export.py", "rdbev_data.store._records", "ROOT_KEY"),
        ("rdbev_data/export.py", "rdbev_data.split", "_private"),
        ("rdbev_data/export.py", "rdbev_data.store._remote", "local_path"),
    }
    assert private_imports("cli/commands/eval.py", [("rdbev_data.eval.evaluation", ["x"])])
    assert not private_imports("rdbev_data/store/_x.py", [("rdbev_data.store._fsops", ["x"])])
    assert "sources" in actual_graph()["ingest"]
