"""The fault matrix as tests: each hostile-field fault flown against the test vehicle through
the real MAVSDK (tests/fault_scenarios.py; tools/fault_matrix.py prints the same figures)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from fault_scenarios import SCENARIOS, FaultResult


def _report(results: list[FaultResult]) -> str:
    return "\n".join(json.dumps(r.as_dict(), default=str) for r in results)


@pytest.mark.parametrize("name", list(SCENARIOS))
async def test_fault(name: str, tmp_path: Path) -> None:
    out = await SCENARIOS[name](tmp_path)
    results = out if isinstance(out, list) else [out]
    assert results and all(r.passed for r in results), _report(results)
