"""Fatal start-up errors as journal entries: one JSON line with its syslog priority under systemd.

systemd connects a unit's stderr to the journal and names that stream in ``JOURNAL_STREAM``
(device:inode); the tests set it to the captured stderr's, exactly as systemd does.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import pytest

from rtdpd import cli
from rtdpd.cli import main, root

UNIT = Path(__file__).resolve().parents[1] / "systemd" / "rtdpd.service"


@pytest.fixture
def journal(capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> pytest.CaptureFixture[str]:
    """stderr is "the journal": JOURNAL_STREAM names the file descriptor 2 points at."""
    st = os.fstat(2)
    monkeypatch.setenv("JOURNAL_STREAM", f"{st.st_dev}:{st.st_ino}")
    return capfd


def _entry(err: str, traceback_field: bool = False) -> tuple[int, dict[str, object]]:
    """The single journal line: its priority prefix and its JSON object (a traceback only as a field)."""
    assert err.count("\n") == 1 and (traceback_field or "Traceback" not in err), err
    match = re.fullmatch(r"<(\d)>(\{.*\})\n", err)
    assert match, err
    return int(match.group(1)), json.loads(match.group(2))


def test_a_config_error_under_systemd_is_one_json_line_at_priority_err(
    journal: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    missing = tmp_path / "rtdpd.yaml"
    assert main(["serve", "--config", str(missing)]) == 2
    priority, entry = _entry(journal.readouterr().err)
    assert priority == 3 and entry["level"] == "error" and entry["event"] == "rtdpd.failed"
    assert entry["kind"] == "config" and entry["exit_status"] == 2 and entry["command"] == "serve"
    assert str(entry["error"]).startswith(f"{missing}: (file): cannot read")
    assert entry["error_class"] == "ConfigError" and "timestamp" in entry


def test_a_link_error_under_systemd_is_one_json_line_at_priority_err(
    journal: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    config = tmp_path / "rtdpd.yaml"
    config.write_text(
        f"link:\n  url: serial://{tmp_path / 'ttyACM1'}:921600\n"
        f"service:\n  socket_path: {tmp_path / 'rtdpd.sock'}\n  log_dir: {tmp_path / 'flights'}\n"
    )
    assert main(["serve", "--config", str(config)]) == 1
    lines = journal.readouterr().err.splitlines(keepends=True)
    failed = [line for line in lines if '"rtdpd.failed"' in line]
    assert len(failed) == 1 and not any("Traceback" in line for line in lines), lines
    priority, entry = _entry(failed[0])
    assert priority == 3 and entry["kind"] == "failed" and entry["exit_status"] == 1
    assert f"{tmp_path / 'ttyACM1'} does not exist" in str(entry["error"]) and entry["error_class"] == "LinkError"
    assert all(re.match(r"<\d>\{", line) for line in lines), lines  # every line of serve is a journal entry


def test_a_bad_flag_under_systemd_is_an_entry_too(journal: pytest.CaptureFixture[str]) -> None:
    assert main(["serve", "--config"]) == 2
    priority, entry = _entry(journal.readouterr().err)
    assert priority == 3 and entry["kind"] == "usage" and "--config" in str(entry["error"])


def test_json_logs_without_the_journal_has_no_prefix(capfd: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["serve", "--json-logs", "--config", str(tmp_path / "none.yaml")]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and json.loads(err)["level"] == "error"


def test_on_a_terminal_the_line_is_for_a_person(capfd: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["serve", "--config", str(tmp_path / "none.yaml")]) == 2
    err = capfd.readouterr().err
    assert err.startswith(f"rtdpd: config error: {tmp_path / 'none.yaml'}: ") and err.count("\n") == 1


def test_a_stale_journal_stream_is_not_the_journal(
    capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """A shell started by a systemd user service inherits JOURNAL_STREAM for a stream it does not write to."""
    monkeypatch.setenv("JOURNAL_STREAM", "1:1")
    assert main(["plan", "--lambda", "x"]) == 2
    assert capfd.readouterr().err == "rtdpd: error: --lambda must be a number, got 'x'\n"


def _bug(args: object) -> int:
    raise ZeroDivisionError("float division by zero")


def test_a_bug_is_one_line_and_critical_in_the_journal(
    journal: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    parser = cli.build_parser()
    monkeypatch.setattr(root, "build_parser", lambda only=None: parser)
    parser.set_defaults(run=_bug)
    assert main([]) == 1
    priority, entry = _entry(journal.readouterr().err, traceback_field=True)
    assert priority == 2 and entry["level"] == "critical" and entry["kind"] == "bug"
    assert entry["error"] == "ZeroDivisionError: float division by zero"
    assert "Traceback" not in str(entry["error"]) and "in _bug" in str(entry["traceback"])


def test_a_bug_on_a_terminal_says_how_to_see_where(
    capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    parser = cli.build_parser()
    monkeypatch.setattr(root, "build_parser", lambda only=None: parser)
    parser.set_defaults(run=_bug)
    assert main([]) == 1
    err = capfd.readouterr().err
    assert err == (
        "rtdpd: internal error: ZeroDivisionError: float division by zero "
        "(a bug in rtdpd: please report it; RTDPD_TRACEBACK=1 shows where)\n"
    )
    monkeypatch.setenv("RTDPD_TRACEBACK", "1")
    with pytest.raises(ZeroDivisionError):
        main([])


def test_the_unit_does_not_restart_on_a_config_error() -> None:
    lines = [line.strip() for line in UNIT.read_text().splitlines()]
    assert "Restart=on-failure" in lines and "RestartPreventExitStatus=2" in lines
    assert cli.EXIT_USAGE == 2  # what a config error exits with (the tests above)
