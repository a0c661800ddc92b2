"""A leg's measured energy far from the predicted is a warning naming both figures and the likely cause."""

from __future__ import annotations

import time
from types import SimpleNamespace
from typing import Any

import pytest

from rtdpd.config import Config, config_from_dict
from rtdpd.errors import ConfigError
from rtdpd.mission.energy_mismatch import MIN_LEG_S, mismatch
from rtdpd.service.daemon import Daemon
from rtdpd.service.summary import Leg, MissionRequest, MissionRun


def _fig(measured: float | None, predicted: float | None, *, payload: bool = True, time_s: float = 60.0) -> dict:
    return {"leg": "outbound", "time_s": time_s, "energy_measured_j": measured, "energy_predicted_j": predicted,
            "payload": payload, "mass_kg": 3.4}  # fmt: skip


def test_the_issues_figures_are_a_warning_with_both_and_the_payload_named() -> None:
    """After a release and a grab the next mission measured 15.8 kJ against 29.4 kJ predicted."""
    text = mismatch(_fig(15_800.0, 29_400.0), 25.0)
    assert text is not None
    assert "measured 15.8 kJ, predicted 29.4 kJ (-46 %, beyond power.energy_mismatch_pct 25 %)" in text
    assert "payload.attached" in text and "rtdpd calibrate" in text and "with the payload" in text


def test_more_than_modelled_asks_for_a_payload_the_model_lacks() -> None:
    text = mismatch(_fig(40_000.0, 29_400.0, payload=False), 25.0)
    assert text is not None and "(+36 %" in text and "payload.mass_kg" in text and "without a payload" in text
    assert "power sensor" in text


@pytest.mark.parametrize(
    "fig",
    [
        _fig(24_000.0, 29_400.0),  # -18 %: within the bound
        _fig(35_000.0, 29_400.0),  # +19 %
        _fig(None, 29_400.0),  # measured not trustworthy (current unknown, sensor implausible or gaps)
        _fig(15_800.0, None),  # nothing predicted
        _fig(15_800.0, 0.0),
        _fig(15_800.0, 29_400.0, time_s=MIN_LEG_S - 0.1),  # too short to judge
        _fig(float("nan"), 29_400.0),
    ],
)
def test_no_warning_within_the_bound_or_without_trustworthy_figures(fig: dict) -> None:
    assert mismatch(fig, 25.0) is None


def test_the_bound_is_a_config_key() -> None:
    assert Config().power.energy_mismatch_pct == 25.0
    assert config_from_dict({"power": {"energy_mismatch_pct": 10}}).power.energy_mismatch_pct == 10.0
    with pytest.raises(ConfigError, match=r"power\.energy_mismatch_pct"):
        config_from_dict({"power": {"energy_mismatch_pct": 0}})


def _ended_leg(daemon: Daemon, measured_j: float, covered_s: float) -> None:
    run = MissionRun(MissionRequest(0.5, (150.0, 0.0)))
    mission = SimpleNamespace(lam=0.5, remaining_m=0.0, goal_rel=(150.0, 0.0), replans=0)
    run.legs.append(Leg("outbound", mission, True, 3.4, time.monotonic() - 60.0, (0.0, 0.0), (0.0, 0.0)))
    run.energy.energy_j, run.energy.covered_s = measured_j, covered_s
    run.model_energy = SimpleNamespace(energy_j=29_400.0, covered_s=60.0)  # type: ignore[assignment]
    daemon.run = run
    daemon._end_leg(run)


def test_the_daemon_warns_at_the_end_of_a_leg() -> None:
    events: list[tuple[str, dict[str, Any]]] = []
    daemon = Daemon(Config(), log=lambda event, **kw: events.append((event, kw)))
    _ended_leg(daemon, 15_800.0, 60.0)
    ends = [kw for e, kw in events if e == "leg.end"]
    warned = [kw for e, kw in events if e == "energy.mismatch"]
    assert len(ends) == 1 and ends[0].get("level", "info") == "info"
    assert len(warned) == 1 and warned[0]["level"] == "warning" and warned[0]["leg"] == "outbound"
    assert (warned[0]["energy_measured_j"], warned[0]["energy_predicted_j"]) == (15_800.0, 29_400.0)
    assert "measured 15.8 kJ, predicted 29.4 kJ" in warned[0]["message"]


def test_the_daemon_does_not_judge_a_measurement_with_gaps() -> None:
    events: list[tuple[str, dict[str, Any]]] = []
    daemon = Daemon(Config(), log=lambda event, **kw: events.append((event, kw)))
    _ended_leg(daemon, 15_800.0, 30.0)  # the sensor covered half the leg: current unknown or rejected
    assert [e for e, _ in events if e == "leg.end"] and not [e for e, _ in events if e == "energy.mismatch"]


def test_the_ground_station_hears_it_too() -> None:
    from rtdpd.service.ground import MAX_TEXT, mission_text

    text = mission_text("energy.mismatch", {"leg": "outbound", "energy_measured_j": 15_800.0,
                                            "energy_predicted_j": 29_400.0})  # fmt: skip
    assert text == "rtdpd: outbound energy 15.8 kJ, model 29.4 kJ" and len(text) <= MAX_TEXT


def test_the_daemon_does_not_judge_a_sensor_flagged_implausible() -> None:
    events: list[tuple[str, dict[str, Any]]] = []
    daemon = Daemon(Config(), log=lambda event, **kw: events.append((event, kw)))
    daemon._power_watch = SimpleNamespace(problem="power 5000 W above full thrust")  # type: ignore[assignment]
    _ended_leg(daemon, 15_800.0, 60.0)
    assert [e for e, _ in events if e == "leg.end"] and not [e for e, _ in events if e == "energy.mismatch"]
