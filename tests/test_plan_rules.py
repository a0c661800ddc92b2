"""The stepper's command rules, stage by stage (the table in rtdpd.service.admission)."""

from __future__ import annotations

import dataclasses

import pytest

from rtdpd.mission.stepper_io import Stage
from rtdpd.mission.stepper_rules import CommandView, lambda_target, refuse_goal, refuse_release

FLYING = CommandView(Stage.TRANSPORT, planned=True, retarget=True, next_starting=False, released_here=False,
                     later_leg=True, releasing=False)  # fmt: skip


def _v(stage: Stage, **kw: bool) -> CommandView:
    return dataclasses.replace(FLYING, stage=stage, **kw)


@pytest.mark.parametrize(
    ("view", "goal", "lam", "release"),
    [
        (_v(Stage.TAKING_OFF, planned=False), "still taking off", "still taking off", "add --force"),
        (_v(Stage.PREPARING, planned=False), "still taking off", "still taking off", "add --force"),
        (_v(Stage.STARTING), None, "this leg", "add --force"),
        (_v(Stage.TRANSPORT), None, "this leg", "add --force"),
        (_v(Stage.AT_GOAL), None, "next leg", None),
        (_v(Stage.SETTLING, later_leg=False), None, "no --return", None),
        (_v(Stage.RELEASING, releasing=True), "delivered", "next leg", "right now"),
        (_v(Stage.SETTLING, released_here=True), "delivered", "next leg", None),
        (_v(Stage.PREPARING, next_starting=True), "is starting", "next leg", None),
        (_v(Stage.TRANSPORT, retarget=False, later_leg=False), "back to A", "this leg", "add --force"),
        (_v(Stage.SETTLING, retarget=False, later_leg=False), "back to A", "arrived back at A", None),
        (_v(Stage.HANDBACK), "mission is over", "mission is over", "add --force"),
        (_v(Stage.DONE), "no transport", "no transport", None),
    ],
)
def test_each_command_in_each_stage(view: CommandView, goal: str | None, lam: str, release: str | None) -> None:
    got = refuse_goal(view)
    assert got is None if goal is None else (got is not None and goal in got), got
    assert lam in lambda_target(view)
    rel = refuse_release(view, force=False)
    assert rel is None if release is None else (rel is not None and release in rel), rel
    assert refuse_release(view, force=True) is None or "right now" in (rel or "")
