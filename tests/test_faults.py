"""The fault matrix as tests: each hostile-field fault flown against the test vehicle
(tests/fault_scenarios.py; tools/fault_matrix.py prints the same figures) — in simulated time
through the virtual link where the row allows, else through the real MAVSDK in real time."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from fault_registry import FLOWN_REALTIME, FLOWN_VIRTUAL, SCENARIOS, SIMULATED_IN_SUITE
from fault_scenarios import FaultResult

from rtdpd.sim.virtual_time import run_virtual


def _report(results: list[FaultResult]) -> str:
    return "\n".join(json.dumps(r.as_dict(), default=str) for r in results)


@pytest.mark.virtual
@pytest.mark.parametrize("name", FLOWN_VIRTUAL)
def test_fault_in_simulated_time(name: str, tmp_path: Path) -> None:
    out = run_virtual(SCENARIOS[name](tmp_path), start_s=1000.0)
    results = out if isinstance(out, list) else [out]
    assert results and all(r.passed for r in results), _report(results)


@pytest.mark.e2e
@pytest.mark.parametrize("name", FLOWN_REALTIME)
async def test_fault(name: str, tmp_path: Path) -> None:
    out = await SCENARIOS[name](tmp_path)
    results = out if isinstance(out, list) else [out]
    assert results and all(r.passed for r in results), _report(results)


@pytest.mark.parametrize("name", sorted(SIMULATED_IN_SUITE))
def test_simulated_stand_in_exists(name: str) -> None:
    """A row the suite covers in simulated time names a test that exists (the matrix flies it)."""
    file_name, _, test_name = SIMULATED_IN_SUITE[name].partition("::")
    source = (Path(__file__).parent / file_name).read_text()
    assert f"def {test_name}(" in source, f"{name}: {SIMULATED_IN_SUITE[name]} not found"
