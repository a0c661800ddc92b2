"""Errors of the link layer: what timed out is named, and every error class lives in rtdpd.errors."""

from __future__ import annotations

import ast
import pathlib
import threading

import pytest

import rtdpd
from rtdpd import errors
from rtdpd.errors import LinkError, LinkTimeout, PlannerTimeout
from rtdpd.io.calls import DaemonThreadPool, bounded


async def test_a_planner_timeout_says_so_and_is_no_link_error() -> None:
    pool = DaemonThreadPool(1, "test-planner")
    stuck = threading.Event()
    try:
        with pytest.raises(PlannerTimeout, match=r"^building the planner's tables: the planner did not finish "
                                                 r"within 0\.05 s$") as err:  # fmt: skip
            await bounded(pool, stuck.wait, 30.0, timeout_s=0.05, what="building the planner's tables",
                          unanswered="the planner did not finish", error=PlannerTimeout)  # fmt: skip
        assert not isinstance(err.value, LinkError) and isinstance(err.value, TimeoutError)
        assert "vehicle" not in str(err.value)
    finally:
        stuck.set()
        pool.shutdown(wait=False)


async def test_a_vehicle_timeout_is_a_link_timeout_and_a_timeout_error() -> None:
    pool = DaemonThreadPool(1, "test-vehicle")
    stuck = threading.Event()
    try:
        with pytest.raises(TimeoutError, match=r"^arm: no answer from the vehicle within 0\.05 s$") as err:
            await bounded(pool, stuck.wait, 30.0, timeout_s=0.05, what="arm")
        assert isinstance(err.value, LinkTimeout) and isinstance(err.value.__cause__, TimeoutError)
    finally:
        stuck.set()
        pool.shutdown(wait=False)


async def test_a_timeout_raised_by_the_call_itself_is_not_renamed() -> None:
    def socket_timeout() -> None:
        raise TimeoutError("the socket's own")

    pool = DaemonThreadPool(1, "test-own")
    try:
        with pytest.raises(TimeoutError, match="the socket's own") as err:
            await bounded(pool, socket_timeout, timeout_s=5.0, what="reading")
        assert not isinstance(err.value, LinkTimeout)
    finally:
        pool.shutdown(wait=False)


def _exception_classes(path: pathlib.Path) -> list[str]:
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef):
            bases = {ast.unparse(b).rsplit(".", 1)[-1] for b in node.bases}
            if bases & ({"Exception", "BaseException", "ValueError", "TimeoutError"} | set(vars(errors))):
                out.append(node.name)
    return out


def test_the_io_layer_defines_no_exception_class_of_its_own() -> None:
    io = pathlib.Path(rtdpd.__file__).parent / "io"
    found = {str(p.relative_to(io)): _exception_classes(p) for p in sorted(io.rglob("*.py"))}
    assert {p: c for p, c in found.items() if c} == {}


def test_the_new_errors_are_in_the_tree() -> None:
    for name in ("PlannerTimeout", "MissionFailed", "ClientGone", "ULogExhausted", "CommandFailed"):
        assert issubclass(getattr(errors, name), errors.RtdpdError)
        assert name in (errors.__doc__ or "")
