"""The test vehicle against a real PX4 v1.15.4 SITL (SIH quadrotor, airframe 10040): the recorded
set-points replayed in simulated time, the answers compared (tools/compare_px4_trace.py prints them).

The recording is ``tests/data/px4_v1.15.4_sih_velocity_steps.csv``, a copy of
``shared/data/px4_sitl`` (its README: conditions, columns). Bounds are the issue's: RMS over the
whole file, each 63 % rise time within ±25 %, the speed left after the stop and the overshoot of
the position + velocity trajectory each within ±40 % of the recorded value.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from rtdpd.config import load_config
from rtdpd.errors import InvalidArgument
from rtdpd.sim.trace import compare, read_trace, replay

TRACE = Path(__file__).parent / "data" / "px4_v1.15.4_sih_velocity_steps.csv"


@pytest.fixture(scope="module")
def fidelity():  # type: ignore[no-untyped-def]
    rows = read_trace(TRACE)
    return compare(rows, replay(load_config(None, airframe="sih_quadx"), rows))


def test_velocity_rms_over_the_whole_recording(fidelity) -> None:  # type: ignore[no-untyped-def]
    assert fidelity.rms_mps <= 0.3


def test_every_step_rises_like_px4(fidelity) -> None:  # type: ignore[no-untyped-def]
    assert len(fidelity.steps) == 6  # 0→2, 2→5, 5→8, 8→0, 0→-3, -3→0 (the 0.5 m/s steps are too small)
    for st in fidelity.steps:
        assert math.isfinite(st["rise_s"]), st
        assert st["rise_s"] == pytest.approx(st["rise_recorded_s"], rel=0.25), st


def test_the_integrator_unwinds_like_px4(fidelity) -> None:  # type: ignore[no-untyped-def]
    assert fidelity.leftover_rec_mps == pytest.approx(0.62, abs=0.01)  # the README's figure
    assert fidelity.leftover_mps == pytest.approx(fidelity.leftover_rec_mps, rel=0.4)


def test_the_trajectory_overshoots_like_px4(fidelity) -> None:  # type: ignore[no-untyped-def]
    assert fidelity.overshoot_rec_m == pytest.approx(2.2, abs=0.1)
    assert fidelity.overshoot_m == pytest.approx(fidelity.overshoot_rec_m, rel=0.4)


def test_a_broken_trace_names_its_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text(TRACE.read_text().splitlines()[0] + "\n0.0,OFFBOARD,vel,fast,,0,0,-10,0,0,0\n")
    with pytest.raises(InvalidArgument, match="line 2"):
        read_trace(bad)
