"""The daemon's model of the payload between missions: a release leaves it out until a grab on the ground."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

from rtdpd.config import Config, config_from_dict
from rtdpd.planner import Planner, environment_from_config
from rtdpd.service.daemon import Daemon
from rtdpd.service.payload_state import PayloadOnBoard, apply_payload_state, payload_heard

CARRIED = config_from_dict({"payload": {"mass_kg": 0.586}})


def _daemon(cfg: Config, *, active: bool = False) -> Any:
    events: list[tuple[str, dict[str, Any]]] = []
    planner = Planner.from_config(cfg)
    return SimpleNamespace(
        cfg=cfg, payload=PayloadOnBoard(cfg.payload), sm=SimpleNamespace(active=active), _planner=planner,
        _env=environment_from_config(cfg), events=events, log=lambda e, **kw: events.append((e, kw)),
    )  # fmt: skip


async def test_a_release_leaves_the_payload_out_of_the_next_mission_until_a_grab_on_the_ground() -> None:
    d = _daemon(CARRIED)
    assert d._planner.model.mass_kg == 3.4 + 0.586
    payload_heard(d, "release", True, False, in_mission=False)
    await apply_payload_state(d)
    assert not d.cfg.payload.carried and d._planner.model.mass_kg == 3.4  # planned bare
    model = [kw for e, kw in d.events if e == "payload.model"]
    assert model[-1]["level"] == "warning" and "without the payload" in model[-1]["note"]
    payload_heard(d, "grab", True, True, in_mission=False)  # in the air: grips nothing
    await apply_payload_state(d)
    assert not d.cfg.payload.carried and [e for e, _ in d.events][-1] == "payload.grab_in_air"
    payload_heard(d, "grab", True, False, in_mission=False)  # on the ground: hung on again
    await apply_payload_state(d)
    assert d.cfg.payload.carried and d.cfg.payload == CARRIED.payload and d._planner.model.mass_kg == 3.4 + 0.586
    assert d.events[-1][0] == "payload.model" and d.events[-1][1]["carried"] is True


async def test_nothing_changes_during_a_mission_or_without_confirmation() -> None:
    d = _daemon(CARRIED, active=True)
    payload_heard(d, "release", False, False, in_mission=True)  # MAVLink's IN_PROGRESS: not known to be done
    assert d.payload.on
    payload_heard(d, "release", True, True, in_mission=True)
    planner = d._planner
    await apply_payload_state(d)  # the mission's legs handle it (rtdpd.service.payload_gone)
    assert d._planner is planner and d.cfg.payload.carried
    d.sm.active = False
    await apply_payload_state(d)  # once it is over, the next one is planned bare
    assert not d.cfg.payload.carried


async def test_without_a_payload_configured_there_is_nothing_to_track() -> None:
    d = _daemon(Config())
    payload_heard(d, "grab", True, False, in_mission=False)
    planner = d._planner
    await apply_payload_state(d)
    assert d._planner is planner and not d.cfg.payload.carried and not d.events


def test_the_daemon_starts_with_the_configured_payload() -> None:
    assert Daemon(CARRIED).payload.on and not Daemon(Config()).payload.on
    paper = config_from_dict({"payload": {"attached": True}})  # the weightless cube: drag only
    assert Daemon(paper).payload.configured and Daemon(paper).payload.setting is True


def test_status_says_whether_the_payload_is_on_board() -> None:
    daemon = Daemon(CARRIED)  # never started: no vehicle
    assert daemon.status()["payload"] == {"on_board": True, "why": "as configured"}
    daemon.payload.released("at B")
    assert daemon.status()["payload"] == {"on_board": False, "why": "released at B, no grab since"}
    assert "payload" not in Daemon(Config()).status()  # nothing to carry, nothing to say
