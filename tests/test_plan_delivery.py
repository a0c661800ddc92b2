"""Whole deliveries in simulated time (rtdpd.sim.delivery): the flight plan's stepper flying the
6-DOF simulator with PX4's control and PX4's Takeoff, Hold and Land; seconds of wall time each."""

from __future__ import annotations

import math

import pytest

from rtdpd.config import Config, replace_in
from rtdpd.sim.delivery import simulate_delivery
from rtdpd.sim.run import LOG_COLUMNS

PAYLOAD_KG = 0.586  # Table 1's cube
LEG_KEYS = {"leg", "lambda", "lambdas", "time_s", "arrived_after_s", "energy_measured_j", "energy_predicted_j",
            "payload", "mass_kg", "released", "goal_ne_m", "remaining_m", "replans", "note"}  # fmt: skip


def _cfg() -> Config:
    return replace_in(Config(), "payload", mass_kg=PAYLOAD_KG)


def test_a_delivery_takes_off_releases_at_b_returns_and_lands_at_a() -> None:
    cfg = _cfg()
    r = simulate_delivery(cfg, distance_m=30.0, lam=0.7, release_at_goal=True, return_home=True, land=True,
                          lambda_return=0.4, takeoff_altitude_m=8.0)  # fmt: skip
    assert (r.outcome, r.kind, r.released, r.released_where) == ("arrived", "complete", True, "at B")
    out, back = r.legs
    assert set(out) == set(back) == LEG_KEYS
    assert (out["leg"], out["lambda"], out["payload"], out["released"]) == ("outbound", 0.7, True, True)
    assert (back["leg"], back["lambda"], back["payload"], back["goal_ne_m"]) == ("return", 0.4, False, [0.0, 0.0])
    assert out["mass_kg"] == pytest.approx(cfg.airframe.mass_kg + PAYLOAD_KG)
    assert back["mass_kg"] == pytest.approx(cfg.airframe.mass_kg)
    for leg in (out, back):
        assert leg["time_s"] > leg["arrived_after_s"] > 0  # type: ignore[operator]
        assert leg["energy_measured_j"] == pytest.approx(leg["energy_predicted_j"], rel=0.15)
        assert leg["remaining_m"] < 0.5  # type: ignore[operator]
    # The outbound leg holds B through the release and the EPM's settle time.
    assert out["time_s"] - out["arrived_after_s"] >= cfg.gripper.release_s  # type: ignore[operator]
    # The legs split the mission's energy; the lighter return leg costs less per metre.
    summary = r.to_json()
    assert out["energy_measured_j"] + back["energy_measured_j"] == pytest.approx(summary["energy_measured_j"], abs=2.0)  # type: ignore[operator]
    assert back["energy_measured_j"] < out["energy_measured_j"]  # type: ignore[operator]
    assert summary["settings"] == {**summary["settings"], "return": True, "release_at_goal": True, "land": True}  # type: ignore[dict-item]
    # PX4 took off, the plan flew, PX4 landed at A and disarmed.
    stages = [s for _, s, _ in r.stages]
    assert stages[:4] == ["takeoff", "preparing", "starting offboard", "transport"] and stages[-1] == "done"
    assert r.landed_s is not None and r.landed_s > r.time_s
    log = r.log
    n, e = log[-1, LOG_COLUMNS.index("north_m")], log[-1, LOG_COLUMNS.index("east_m")]
    assert math.hypot(n, e) < 0.5
    assert log[:, LOG_COLUMNS.index("down_m")].min() < log[0, LOG_COLUMNS.index("down_m")] - 7.5  # climbed ~8 m


def test_a_delivery_from_the_hover_without_release_hands_back_in_hold() -> None:
    r = simulate_delivery(_cfg(), distance_m=20.0, lam=0.5)
    assert r.outcome == "arrived" and r.released is None and len(r.legs) == 1
    (leg,) = r.legs
    assert leg["released"] is None and leg["payload"] is True and r.landed_s is None
    assert r.to_json()["settings"]["takeoff"] is False  # type: ignore[index]


def test_a_return_without_release_keeps_the_payloads_model() -> None:
    r = simulate_delivery(_cfg(), distance_m=20.0, lam=0.5, return_home=True)
    out, back = r.legs
    assert back["payload"] is True and back["mass_kg"] == out["mass_kg"] and r.released is None
    assert back["lambda"] == 0.5  # λ of the return leg: the outbound's without lambda_return
