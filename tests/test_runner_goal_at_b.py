"""Commands at B each have one consumer (issue 18's first bug): a λ asked while hovering at B with
``--return`` is the return leg's, and stays the return leg's when a goal change at B follows
(the outbound leg goes on to the new B with its own λ; the return leg still goes to A).

Regression: the λ went to whichever consumer read first — the outbound worker flying to the new
goal took it (and the return leg flew ``--lambda-return``), or the return leg's planning took it
and was then discarded for the goal change."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import pytest
from fault_scenarios import Bench
from runner_fakes import daemon
from support import until
from support.bench import simulated_time

from rtdpd.errors import MissionRefused
from rtdpd.mission.stepper_io import Reply
from rtdpd.service import control
from rtdpd.service.state import State
from rtdpd.service.summary import Leg, MissionRequest, MissionRun


def _at_b(req: MissionRequest) -> tuple:
    d, link, events = daemon()
    link.place(20.0, 0.0)
    run = MissionRun(req)
    mission = SimpleNamespace(lam=req.lam, remaining_m=0.1, goal_rel=req.goal_ne_m, start_ned=(0.0, 0.0, -10.0),
                              guard=SimpleNamespace(last_good=link.sample), replans=0)  # fmt: skip
    run.mission = mission
    run.legs.append(Leg("outbound", mission, False, 3.4, 0.0, (0.0, 0.0), (0.0, 0.0), lambdas=[req.lam]))
    d.run = run
    for state in (State.STARTING, State.TRANSPORT, State.AT_GOAL):
        d.sm.to(state, "test")
    return d, run, events


class _Plan:
    """The plan runner's command seam: takes what it is given, or refuses the goal."""

    def __init__(self, refuse_goal: str | None = None) -> None:
        self.taken: list[tuple[str, object]] = []
        self.refuse_goal = refuse_goal

    def command(self, kind: str, value: object) -> tuple[Reply, bool]:
        if kind == "goal" and self.refuse_goal is not None:
            return Reply(False, self.refuse_goal), False
        self.taken.append((kind, value))
        return Reply(True, "taken"), False  # hovering at B: not the leg flying now


def test_commands_at_b_reach_the_plan_once_in_the_order_accepted() -> None:
    d, run, events = _at_b(MissionRequest(0.7, (20.0, 0.0), return_home=True, lambda_return=0.9))
    d._runner = plan = _Plan()  # type: ignore[assignment]
    d.set_lambda(0.3)
    d.set_goal((32.0, 0.0))
    assert plan.taken == [("lambda", 0.3), ("goal", (32.0, 0.0))]
    assert run.pending_goal == (32.0, 0.0)  # admission sees the goal pending until the runner flies it
    assert events.named("mission.lambda")[-1]["leg"] == "return"


def test_a_goal_the_plan_refuses_is_refused_to_the_operator_not_acknowledged() -> None:
    d, run, events = _at_b(MissionRequest(0.7, (20.0, 0.0), return_home=True))
    d._runner = _Plan(refuse_goal="the return leg to A is starting")  # type: ignore[assignment]
    with pytest.raises(MissionRefused, match="the return leg to A is starting"):
        d.set_goal((32.0, 0.0))
    assert run.pending_goal is None and not events.named("mission.goal")


@simulated_time  # the daemon and the test vehicle through the virtual link
async def test_lambda_then_goal_at_b_fly_the_new_b_then_home_with_that_lambda(tmp_path: Path) -> None:
    b = Bench(tmp_path, overrides={"mission": {"handback_drift_m": 0.01}})  # the hover at B lasts
    async with b:
        await b.start((20.0, 0.0), 0.7, **{"return": True, "lambda_return": 0.9})
        await until(lambda: b.daemon.state is State.AT_GOAL or not b.daemon.sm.active, 40.0, "hover at B", 0.002)
        run = b.daemon.run
        assert run is not None and run.mission is not None and run.mission.start_ned is not None
        a = run.mission.start_ned
        lam = await control.handle_request(b.daemon, json.dumps({"cmd": "mission.lambda", "lambda": 0.3}).encode())
        goal = await control.handle_request(b.daemon, json.dumps({"cmd": "mission.goal", "goal": [32.0, 0.0]}).encode())
        assert lam.get("ok") and goal.get("ok"), (lam, goal)
        closest = math.inf

        def home_leg() -> bool:
            nonlocal closest
            closest = min(closest, math.dist(b.vehicle.position_ned[:2], (a[0] + 32.0, a[1])))
            return len(run.legs) == 2 or not b.daemon.sm.active

        await until(home_leg, 60.0, "the return leg", 0.01)
        await until(lambda: not b.daemon.sm.active, 90.0, "the mission to end")
        await until(lambda: b.daemon.last_summary is not None, 10.0, "the summary")
        summary = b.daemon.last_summary
        end_from_a = math.dist(b.vehicle.position_ned[:2], a[:2])
    assert summary is not None and summary["outcome"] == "arrived", summary.get("outcome")
    out, back = summary["legs"]
    assert out["leg"] == "outbound" and out["goal_ne_m"] == [32.0, 0.0] and out["lambdas"] == [0.7]
    assert back["leg"] == "return" and back["lambdas"] == [0.3], back
    assert closest <= 0.5, f"closest to the new B {closest:.2f} m"
    assert end_from_a <= 1.0, f"ended {end_from_a:.2f} m from A"
