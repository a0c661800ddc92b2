"""``rtdpd simulate --release-at-goal --return [--land]``: a whole delivery in simulated time, reported
with the daemon's summary and leg fields."""

from __future__ import annotations

import json

import pytest

from rtdpd.cli import main


def test_simulate_reports_both_legs_of_a_delivery(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["simulate", "--distance", "60", "--lambda", "0.7", "--payload-mass", "0.5",
            "--release-at-goal", "--return", "--lambda-return", "0.4", "--land", "--json"]  # fmt: skip
    assert main(args) == 0
    doc = json.loads(capsys.readouterr().out)
    (run,) = doc["runs"]
    assert run["outcome"] == "arrived" and run["released"] is True and run["released_where"] is not None
    legs = {leg["leg"]: leg for leg in run["legs"]}
    assert list(legs) == ["outbound", "return"]
    out, back = legs["outbound"], legs["return"]
    assert out["lambda"] == 0.7 and back["lambda"] == 0.4
    assert out["payload"] is True and back["payload"] is False  # dropped at B
    assert out["goal_ne_m"] == [60.0, 0.0] and back["goal_ne_m"] == [0.0, 0.0]  # home is A
    for leg in (out, back):
        assert leg["time_s"] > 5.0 and leg["energy_measured_j"] > 0 and leg["remaining_m"] < 1.0
    # the payload's mass costs energy on the way out; the way home flies bare
    assert out["energy_measured_j"] / out["time_s"] > back["energy_measured_j"] / back["time_s"]
    assert run["landed_s"] is not None  # --land: on the ground at A


def test_simulate_refuses_transport_only_flags_with_a_delivery(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--release-at-goal", "--goal-change", "3:5"]) == 2
    assert "--goal-change flies the transport alone" in capsys.readouterr().err
    assert main(["simulate", "--lambda-return", "0.3"]) == 2
    assert "--lambda-return needs --return" in capsys.readouterr().err
