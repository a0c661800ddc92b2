"""The house rules that keep rtdpd readable: small modules with one job, short functions.

No module in rtdpd/ above 500 lines, no function above 80 (a docstring included): the next
engineer reads a room at a time. A module that grows past it is split by job, not trimmed.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent / "rtdpd"
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80


def _modules() -> list[Path]:
    return sorted(ROOT.rglob("*.py"))


def test_no_module_above_500_lines() -> None:
    big = {str(p.relative_to(ROOT)): n for p in _modules() if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}
    assert big == {}


def test_no_function_above_80_lines() -> None:
    long = {}
    for path in _modules():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.end_lineno is not None:
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long[f"{path.relative_to(ROOT)}:{node.lineno} {node.name}"] = lines
    assert long == {}


def test_the_rules_see_every_module() -> None:
    assert len(_modules()) > 150  # the walk found the package, not an empty folder
