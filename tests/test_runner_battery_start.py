"""The battery check of a start before the vehicle's position is fully known: a clear refusal
or a finite figure, never "needs nan Wh" (regression: a height not yet reported was planned as nan)."""

from __future__ import annotations

import asyncio
import math

import pytest
from runner_fakes import daemon

from rtdpd.errors import MissionRefused
from rtdpd.service.summary import MissionRequest


def _check(req: MissionRequest, *, altitude_m: float, placed: bool) -> tuple[str | None, dict | None]:
    async def go() -> tuple[str | None, dict | None]:
        d, link, events = daemon()
        link.relative_altitude_m = altitude_m
        if placed:
            link.place(0.0, 0.0)
        try:
            await d.check_battery(req)
        except MissionRefused as exc:
            return str(exc), None
        checks = events.named("battery.check")
        return None, checks[-1] if checks else None

    return asyncio.run(go())


def test_no_height_yet_is_a_clear_refusal_not_nan() -> None:
    refusal, _ = _check(MissionRequest(0.5, (60.0, 0.0)), altitude_m=math.nan, placed=True)
    assert refusal is not None and "nan" not in refusal.lower()
    assert "altitude" in refusal and "try again" in refusal


def test_no_position_yet_leaves_the_refusal_to_start_mission() -> None:
    refusal, check = _check(MissionRequest(0.5, (60.0, 0.0)), altitude_m=math.nan, placed=False)
    assert refusal is None and check is None  # start_mission says "no position telemetry"


@pytest.mark.parametrize("takeoff", [False, True])
def test_a_known_height_gives_finite_figures(takeoff: bool) -> None:
    altitude = math.nan if takeoff else 12.0  # a take-off plans the configured height
    refusal, check = _check(MissionRequest(0.5, (60.0, 0.0), takeoff=takeoff), altitude_m=altitude, placed=True)
    text = refusal or ""
    assert "nan" not in text.lower()
    if refusal is None:
        assert check is not None
        assert all(not isinstance(v, float) or math.isfinite(v) for v in check.values()), check
