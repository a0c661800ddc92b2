"""The battery check's arithmetic (rtdpd.mission.energy_budget) and ``rtdpd plan --battery-wh``."""

from __future__ import annotations

import json
import math
import re

import pytest

from rtdpd.cli import EXIT_FAILED, EXIT_OK, main
from rtdpd.config import Config
from rtdpd.mission.energy_budget import (
    CONFIRM_S,
    BatteryBudget,
    EnergyPrediction,
    ReserveWatch,
    VerticalSpeeds,
    descent_time_s,
    energy_used,
    judge,
    needed_j,
    predict_mission,
    takeoff_energy_j,
)

PRED = EnergyPrediction(distance_m=100.0, transport_j=7200.0, transport_s=20.0, takeoff_j=1800.0,
                        hover_at_goal_j=0.0, landing_j=1800.0)  # fmt: skip  # 3 Wh in all


def test_descent_follows_px4s_land_profile() -> None:
    s = VerticalSpeeds(takeoff_mps=1.5, descent_fast_mps=1.5, land_mps=0.7)
    assert descent_time_s(3.0, s) == pytest.approx(3.0 / 0.7)
    assert descent_time_s(0.0, s) == 0.0
    # The ramp between MPC_LAND_ALT2 and ALT1 is faster than the slow speed, slower than the fast one.
    ramp = descent_time_s(10.0, s) - descent_time_s(5.0, s)
    assert 5.0 / 1.5 < ramp < 5.0 / 0.7
    assert descent_time_s(20.0, s) - descent_time_s(10.0, s) == pytest.approx(10.0 / 1.5)
    same = VerticalSpeeds(1.0, 1.0, 1.0)
    assert descent_time_s(12.0, same) == pytest.approx(12.0)


def test_takeoff_is_hover_for_the_climb_plus_potential_energy() -> None:
    climb_s = 5.0 + 1.5  # 10 m at 2 m/s, and half PX4's 3 s speed ramp
    assert takeoff_energy_j(500.0, 3.0, 10.0, 2.0) == pytest.approx(500.0 * climb_s + 3.0 * 9.80665 * 10.0 / 0.5)
    assert takeoff_energy_j(500.0, 3.0, 0.0, 2.0) == 0.0


def test_verdict_names_both_numbers_and_the_keys() -> None:
    ok = judge(PRED, 1.1, BatteryBudget(10.0, 20.0, 100.0))  # 8 Wh above the reserve, 3.3 needed
    assert ok.ok and ok.needed_j == pytest.approx(3.3 * 3600) and ok.available_j == pytest.approx(8 * 3600)
    no = judge(PRED, 1.1, BatteryBudget(10.0, 20.0, 50.0))  # 3 Wh above the reserve
    assert not no.ok
    assert "needs 3.3 Wh" in no.message and "has 3.0 Wh above the 20 % reserve" in no.message
    assert "battery.reserve_pct" in no.message and "battery.capacity_wh" in no.message
    below = judge(PRED, 1.0, BatteryBudget(10.0, 20.0, 10.0))  # under the reserve already
    assert not below.ok and "has 0.0 Wh" in below.message
    assert not BatteryBudget(10.0, 20.0, None).known and math.isnan(BatteryBudget(10.0, 20.0, None).available_j)


def test_remainder_shrinks_with_the_distance_flown() -> None:
    assert PRED.total_j == pytest.approx(10800.0)
    assert PRED.remainder_j(100.0) == pytest.approx(9000.0)  # all but the take-off
    assert PRED.remainder_j(50.0) == pytest.approx(5400.0)
    assert PRED.remainder_j(0.0) == pytest.approx(1800.0)  # the landing is still to come
    assert PRED.remainder_j(math.nan) == pytest.approx(9000.0)
    back = EnergyPrediction(100.0, 7200.0, 20.0, return_j=3600.0, landing_j=1800.0)
    assert back.remainder_j(0.0) == pytest.approx(5400.0)  # at B: the whole return and the landing
    assert back.remainder_j(50.0, returning=True) == pytest.approx(3600.0)  # half way home


def test_watch_on_energy_used_acts_at_once() -> None:
    w = ReserveWatch(PRED, BatteryBudget(10.0, 20.0, 60.0), 1.0, took_off=True)  # 4 Wh above the reserve
    assert w.update(0.0, 0.0, 100.0, 60.0) is None  # 0.5 used (take-off) + 2.5 to come
    breach = w.update(1.0, 3.0 * 3600, 60.0, 60.0)  # a costly journey: 3.5 used + 1.7 to come > 4
    assert breach is not None and breach.basis == "energy used"
    assert breach.used_j == pytest.approx(3.5 * 3600) and breach.available_j == pytest.approx(0.5 * 3600)
    assert "3.5 Wh used" in breach.message and "1.7 Wh still needed" in breach.message
    assert w.update(2.0, 0.0, 60.0, 60.0) is None  # once


def test_watch_on_remaining_charge_waits_out_a_voltage_sag() -> None:
    w = ReserveWatch(PRED, BatteryBudget(10.0, 20.0, 100.0), 1.0, took_off=False)
    assert w.update(0.0, 0.0, 100.0, 30.0) is None  # 1 Wh above the reserve, 2.5 needed: low, not yet
    assert w.update(CONFIRM_S / 2, 0.0, 100.0, 90.0) is None  # the sag is over: back up
    assert w.update(CONFIRM_S, 0.0, 100.0, 30.0) is None  # low again, the clock restarts
    assert w.update(CONFIRM_S * 1.5, 0.0, 100.0, None) is None  # unknown for a moment: no verdict
    assert w.update(CONFIRM_S * 2, 0.0, 100.0, 30.0) is None
    breach = w.update(CONFIRM_S * 3, 0.0, 100.0, 30.0)
    assert breach is not None and breach.basis == "remaining charge"
    assert breach.available_j == pytest.approx(3600.0)


def test_prediction_adds_the_vertical_parts_and_the_payload_free_return() -> None:
    cfg = Config()
    one = predict_mission(cfg, 0.7, 100.0, altitude_m=10.0)
    back = predict_mission(cfg, 0.7, 100.0, altitude_m=10.0, return_home=True)
    assert one.return_j == 0.0 and one.takeoff_j > 0 and one.landing_j > 0 and one.transport_j > 0
    assert 0.0 < back.return_j <= 1.01 * one.transport_j  # no payload's drag on the way back
    no_takeoff = predict_mission(cfg, 0.7, 100.0, altitude_m=10.0, takeoff=False)
    assert no_takeoff.takeoff_j == 0.0 and no_takeoff.total_j == pytest.approx(one.total_j - one.takeoff_j)


def test_plan_battery_wh_answers_offline(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "--lambda", "0.7", "--distance", "100", "--battery-wh", "50", "--json"]) == EXIT_OK
    out = json.loads(capsys.readouterr().out)["battery"]
    assert out["suffices"] is True and out["available_wh"] == 40.0
    assert out["predicted"]["total_wh"] * 1.1 == pytest.approx(out["needed_wh"], abs=0.02)
    args = ["plan", "--lambda", "0.7", "--distance", "100", "--battery-wh", "5", "--return", "--reserve-pct", "30"]
    assert main(args) == EXIT_FAILED
    text = capsys.readouterr().out
    assert "does not suffice" in text and "3.5 Wh above the 30 % reserve (--reserve-pct)" in text


# --------------------------------------------------------------------------- one test, start and flight


def _tight(slack_wh: float, *, takeoff: bool = True) -> tuple[EnergyPrediction, BatteryBudget]:
    """A mission with ``slack_wh`` to spare at the start (issue 16: 14.06 Wh for 13.97 needed)."""
    pred = predict_mission(Config(), 0.5, 150.0, altitude_m=5.0, takeoff=takeoff)
    capacity = (pred.total_j * 1.1 / 3600.0 + slack_wh) / 0.8  # full pack, 20 % reserve
    return pred, BatteryBudget(capacity, 20.0, 100.0)


@pytest.mark.parametrize("slack_wh", [0.001, 0.01, 0.09, 0.5])
@pytest.mark.parametrize("takeoff", [True, False])
def test_a_mission_the_start_accepts_is_not_ended_when_its_transport_begins(slack_wh: float, takeoff: bool) -> None:
    pred, budget = _tight(slack_wh, takeoff=takeoff)
    verdict = judge(pred, 1.1, budget)
    assert verdict.ok and verdict.available_j - verdict.needed_j == pytest.approx(slack_wh * 3600.0, abs=1e-6)
    w = ReserveWatch(pred, budget, 1.1, took_off=takeoff)
    spent_pct = 100.0 * (pred.takeoff_j * takeoff + pred.startup_j) / (budget.capacity_wh * 3600.0)
    # The daemon's first tick of the transport: nothing counted yet (the plan's own sum is not
    # energy spent), PX4's charge down by what the take-off and the start-up really took.
    assert w.update(0.0, 0.0, 150.0, 100.0 - spent_pct) is None
    # Flown as planned to B, tick by tick: the reserve holds all the way (both tests), also
    # through the acceleration, which spends more than its share of the distance.
    assert pred.transport_j - pred.transport_left_j(140.0) > pred.transport_j * 10.0 / 150.0
    for k in range(1, 151):
        flown = pred.transport_j - pred.transport_left_j(150.0 - k)
        pct = 100.0 - spent_pct - 100.0 * flown / (budget.capacity_wh * 3600.0)
        assert w.update(0.1 * k, flown, 150.0 - k, pct, measured=True) is None, k
    assert w.breach is None and w.disagreement is None


def test_the_in_flight_test_is_the_start_test_at_the_start() -> None:
    """Nothing spent and the whole mission to come: the watch's two tests are judge()'s."""
    pred, budget = _tight(0.001, takeoff=False)
    needed = judge(pred, 1.1, budget).needed_j
    assert needed_j(0.0, pred.total_j, 1.1) == needed
    assert needed_j(pred.startup_j, pred.remainder_j(150.0), 1.1) <= needed  # the start-up: spent, not x margin
    over = ReserveWatch(pred, budget.at(99.0), 1.1, took_off=False)  # 1 % short of the pack judge() accepted
    assert not judge(pred, 1.1, budget.at(99.0)).ok
    assert over.update(0.0, 0.0, 150.0, 99.0) is not None  # and in flight the same verdict


def test_energy_used_is_what_was_counted_never_the_plan() -> None:
    # 15 ms into the transport: no tick counted yet; the plan's 521 J was taken as spent (issue 16).
    assert energy_used({"energy_measured_j": None, "energy_predicted_j": None, "energy_planned_j": 521.1}) == (
        0.0, False)  # fmt: skip
    assert energy_used({"energy_measured_j": None, "energy_predicted_j": 80.0}) == (80.0, False)
    assert energy_used({"energy_measured_j": 95.0, "energy_predicted_j": 80.0}) == (95.0, True)


def test_remainder_counts_the_distance_really_left() -> None:
    """Blown back or past the plan's length, the remainder grows with the distance (no cap at the plan's)."""
    assert PRED.remainder_j(150.0) == pytest.approx(1.5 * 7200.0 + 1800.0)
    assert PRED.remainder_j(150.0) > PRED.remainder_j(100.0) > PRED.remainder_j(50.0)
    back = EnergyPrediction(100.0, 7200.0, 20.0, return_j=3600.0, landing_j=1800.0)
    far = back.retargeted(300.0)  # B moved to 300 m from A: the return leg is 3 x as long
    assert far.return_j == pytest.approx(3 * 3600.0) and far.remainder_j(300.0, returning=True) == pytest.approx(
        3 * 3600.0 + 1800.0)  # fmt: skip
    assert PRED.retargeted(300.0) is PRED  # no return leg: nothing else changes


NEEDED = re.compile(r"needs (\d+\.\d) Wh .*the battery had (\d+\.\d) Wh above the 20 % reserve")


def test_a_goal_moved_beyond_the_battery_is_refused_with_both_numbers() -> None:
    """Issue 16: the goal moved in flight to 4,500 m with a 20 Wh pack was accepted."""
    cfg = Config()
    pred = predict_mission(cfg, 0.5, 100.0, altitude_m=5.0)
    budget = BatteryBudget(20.0, 20.0, 100.0)  # 16 Wh above the reserve
    w = ReserveWatch(pred, budget, 1.1, took_off=True)
    assert judge(pred, 1.1, budget).ok
    used = 0.3 * pred.transport_j  # 30 m flown
    no = w.goal_change(used, 4470.0, 4500.0, 96.0)
    assert not no.ok and no.needed_j > no.available_j
    got = NEEDED.search(no.message)
    assert got is not None, no.message
    assert float(got.group(1)) == pytest.approx(no.needed_j / 3600.0, abs=0.06) and float(got.group(2)) == 16.0
    assert "Keep the goal or choose a nearer one" in no.message and "battery.check_margin" in no.message
    assert w.pred is pred  # refused: the watch judges the old goal still
    # After the refusal the mission flies on to the old B with the reserve intact.
    assert w.update(1.0, used, 70.0, 96.0, measured=True) is None
    ok = w.goal_change(used, 90.0, 120.0, 96.0)  # a nearer change fits
    assert ok.ok and ok.needed_j <= ok.available_j
    # PX4's charge says otherwise (a weak pack): refused with PX4's figure.
    weak = w.goal_change(used, 90.0, 120.0, 25.0)
    assert not weak.ok and "PX4's remaining charge (25 %)" in weak.message


def test_a_power_sensor_count_does_not_act_alone_while_px4s_charge_disagrees() -> None:
    """Issue 16: a sensor reading 100 x the current ('54 Wh used') landed the vehicle short of B."""
    w = ReserveWatch(PRED, BatteryBudget(10.0, 20.0, 100.0), 1.0, took_off=True)  # 8 Wh above the reserve
    assert w.update(0.0, 54.0 * 3600.0, 60.0, 95.0, measured=True) is None  # PX4: 7.5 Wh, 1.9 needed
    assert w.disagreement is not None and "54.5 Wh used" in w.disagreement and "95 %" in w.disagreement
    assert w.update(1.0, 54.0 * 3600.0, 60.0, None, measured=True) is not None  # PX4 silent: the count decides
    model = ReserveWatch(PRED, BatteryBudget(10.0, 20.0, 100.0), 1.0, took_off=True)
    assert model.update(0.0, 54.0 * 3600.0, 60.0, 95.0, measured=False) is not None  # the model's count acts
