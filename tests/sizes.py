"""Modules, classes and functions over the project's size limits.

`python -m tests.sizes [PATH ...]` lists every one found below PATH (default: the
repository's packages), one line each, and exits 1 if there is any.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterator
from pathlib import Path

MODULE_LINES = 300
CLASS_LINES = 150
FUNCTION_LINES = 60
PACKAGES = ("agents", "bus", "supervisor", "dnmpc", "benchmarks", "tests")
ROOT = Path(__file__).resolve().parent.parent


def oversized(path: Path) -> Iterator[str]:
    """'path:line kind name: N lines (limit L)' for each part of one module over its limit."""
    text = path.read_text()
    n = len(text.splitlines())
    if n > MODULE_LINES:
        yield f"{path}:1 module: {n} lines (limit {MODULE_LINES})"
    for node in ast.walk(ast.parse(text, filename=str(path))):
        if isinstance(node, ast.ClassDef):
            kind, limit = "class", CLASS_LINES
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            kind, limit = "function", FUNCTION_LINES
        else:
            continue
        n = node.end_lineno - node.lineno + 1
        if n > limit:
            yield f"{path}:{node.lineno} {kind} {node.name}: {n} lines (limit {limit})"


def modules(paths: list[Path]) -> Iterator[Path]:
    for p in paths:
        yield from sorted(p.rglob("*.py")) if p.is_dir() else [p]


def main(argv: list[str]) -> int:
    paths = [Path(a) for a in argv] or [ROOT / p for p in PACKAGES]
    found = [line for m in modules(paths) for line in oversized(m)]
    print("\n".join(found) if found else "nothing over the limits")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
