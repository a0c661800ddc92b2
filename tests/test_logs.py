"""Logs for journald and jq: priority prefixes under systemd, JSON lines, MAVSDK's log routed in."""

from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path

import pytest

from rtdpd.service.logs import SYSLOG_PRIORITY, configure, event_logger, stderr_is_journal

PREFIXED = re.compile(r"^<([0-7])>(\{.*\})$")


def test_journal_lines_carry_the_priority_and_a_bare_json_object(capsys: pytest.CaptureFixture[str]) -> None:
    log = event_logger(configure(True, journal=True))
    log("mission.state", old="idle", new="takeoff")
    log("watchdog.hold", level="warning", why="planner hung")
    log("mission.failed", level="error", error="no feasible plan")
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 3
    for line, level in zip(lines, ("info", "warning", "error"), strict=True):
        m = PREFIXED.match(line)
        assert m is not None, line
        assert int(m.group(1)) == SYSLOG_PRIORITY[level]  # journalctl -p warning keeps <4> and <3>
        assert json.loads(m.group(2))["level"] == level


def test_json_lines_without_the_journal_and_a_readable_terminal(capsys: pytest.CaptureFixture[str]) -> None:
    event_logger(configure(True, journal=False))("link.lost", level="warning", age_s=1.6)
    assert json.loads(capsys.readouterr().err)["event"] == "link.lost"  # jq reads every line
    event_logger(configure(False, journal=False))("link.lost", level="warning", age_s=1.6)
    text = capsys.readouterr().err
    assert "link.lost" in text and "age_s=1.6" in text and not text.startswith("{")


def test_the_least_level_is_configurable(capsys: pytest.CaptureFixture[str]) -> None:
    log = event_logger(configure(True, journal=False, level="warning"))
    log("chatty")
    log("mavsdk", level="warning", message="heartbeats timed out")
    lines = capsys.readouterr().err.splitlines()
    assert [json.loads(x)["event"] for x in lines] == ["mavsdk"]


def test_journal_stream_is_recognised_only_for_our_stderr(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "stderr"
    with open(out, "w") as fh:
        st = os.fstat(fh.fileno())
        monkeypatch.setattr(sys, "stderr", fh)
        monkeypatch.setenv("JOURNAL_STREAM", f"{st.st_dev}:{st.st_ino}")
        assert stderr_is_journal()
        monkeypatch.setenv("JOURNAL_STREAM", f"{st.st_dev}:{st.st_ino + 1}")  # inherited by a child, redirected
        assert not stderr_is_journal()
        monkeypatch.setenv("JOURNAL_STREAM", "garbage")
        assert not stderr_is_journal()


def test_non_finite_numbers_are_null_so_every_line_stays_json(capsys: pytest.CaptureFixture[str]) -> None:
    event_logger(configure(True, journal=False))("mission.lambda", lam=1.0, remaining_m=float("nan"), v=[float("inf")])
    out = json.loads(capsys.readouterr().err)  # strict: NaN would not parse in jq
    assert out["remaining_m"] is None and out["v"] == [None]
