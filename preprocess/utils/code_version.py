"""Code versions derived from the import graph: a module's version is the hash of its source and of every
project module it imports, transitively (``import`` and ``from ... import`` anywhere in the file, function
bodies included, relative imports resolved; the packages' ``__init__.py`` files along the way count too).

Read with ``ast``, never imported, so the workflow can version a stage without importing torch or OpenCV.
Project modules are those of the top-level packages ``preprocess`` and ``train``; everything else (numpy,
torch, the standard library) is outside the hash, as are data files.
"""

from __future__ import annotations

import ast
import hashlib
import re
from pathlib import Path

PACKAGES = ("preprocess", "train")
ROOT = Path(__file__).resolve().parents[2]  # the folder holding the project packages


def module_file(name: str, root: Path = ROOT) -> Path | None:
    """Source file of project module ``name`` (a package maps to its ``__init__.py``), None if not a project
    module or absent."""
    if name.split(".")[0] not in PACKAGES:
        return None
    base = root.joinpath(*name.split("."))
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    if base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    return None


def _is_package(name: str, root: Path) -> bool:
    f = module_file(name, root)
    return f is not None and f.name == "__init__.py"


def _parents(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:k]) for k in range(1, len(parts))]


_IMPORT_LINE = re.compile(r"[ \t]*(?:import|from)[ \t]")


def import_statements(source: str):
    """The ``import`` / ``from ... import`` statements of a module's source, any indentation (function bodies
    included), parsed one by one instead of parsing the whole module: each line that starts with ``import``
    or ``from``, with its continuation lines (open brackets, a trailing backslash). A line of a docstring that
    happens to start so either does not parse (skipped) or names an import (kept: a hash over one more file
    is safe). A one-line compound statement (``if x: import y``) is not seen; the project has none (tested
    against a full parse of every module)."""
    lines = source.splitlines()
    for k, line in enumerate(lines):
        if not _IMPORT_LINE.match(line):
            continue
        stmt, j = line.strip(), k
        while (stmt.count("(") > stmt.count(")") or stmt.endswith("\\")) and j + 1 < len(lines):
            j += 1
            stmt += "\n" + lines[j].strip()
        try:
            body = ast.parse(stmt).body
        except SyntaxError:
            continue
        yield from (node for node in body if isinstance(node, (ast.Import, ast.ImportFrom)))


def _direct_imports(name: str, root: Path) -> tuple[str, ...]:
    """Project modules that module ``name`` imports (those that exist), and the packages above them."""
    path = module_file(name, root)
    if path is None:
        return ()
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in import_statements(path.read_text()):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.add(mod)
            for a in node.names:  # ``from pkg import module``
                if _is_package(mod, root) and module_file(f"{mod}.{a.name}", root) is not None:
                    found.add(f"{mod}.{a.name}")
    out = set()
    for m in found:
        if module_file(m, root) is not None:
            out.add(m)
            out.update(p for p in _parents(m) if module_file(p, root) is not None)
    out.discard(name)
    return tuple(sorted(out))


def import_closure(*names: str, root: Path = ROOT) -> list[str]:
    """The modules ``names`` and every project module they import, transitively, sorted."""
    root = Path(root).resolve()
    for n in names:
        if module_file(n, root) is None:
            raise ValueError(f"{n} is not a module of {PACKAGES} under {root}")
    seen: set[str] = set()
    todo = list(names) + [p for n in names for p in _parents(n) if module_file(p, root) is not None]
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        todo.extend(_direct_imports(m, root))
    return sorted(seen)


def code_version(*names: str, root: Path = ROOT) -> str:
    """16 hex digits: the hash of the closure's module names and sources. Editing any module a stage runs
    changes it; editing a module it does not import does not."""
    root = Path(root).resolve()
    h = hashlib.sha256()
    for m in import_closure(*names, root=root):
        h.update(m.encode() + b"\0" + module_file(m, root).read_bytes() + b"\0")
    return h.hexdigest()[:16]
