"""Our errors keep their root cause (``raise ... from exc``) while the CLI still prints one line."""

from __future__ import annotations

import asyncio
import concurrent.futures
import threading
from pathlib import Path

import pytest

from rtdpd.cli import main
from rtdpd.config import config_from_dict, load_config
from rtdpd.errors import ConfigError, ControlError, LinkTimeout
from rtdpd.io.calls import bounded
from rtdpd.service.control import exchange


def _chain(exc: BaseException) -> list[BaseException]:
    """``exc`` and its explicit causes, outermost first (stops on a cycle)."""
    seen: list[BaseException] = []
    cur: BaseException | None = exc
    while cur is not None and all(cur is not s for s in seen):
        seen.append(cur)
        cur = cur.__cause__
    return seen


def test_a_missing_config_file_keeps_the_os_error_as_its_root_cause(tmp_path: Path) -> None:
    missing = tmp_path / "missing.yaml"
    with pytest.raises(ConfigError) as err:
        load_config(missing)
    chain = _chain(err.value)
    assert isinstance(chain[-1], FileNotFoundError), [type(e).__name__ for e in chain]
    assert str(missing) in str(err.value) and "\n" not in str(err.value)


def test_naming_the_source_chains_from_the_sourceless_error_and_never_from_itself() -> None:
    bad = {"airframe": {"mass_kg": "heavy"}}
    with pytest.raises(ConfigError) as named:
        config_from_dict(bad, "site.yaml")
    assert named.value.source == "site.yaml"
    cause = named.value.__cause__
    assert isinstance(cause, ConfigError) and cause.source is None
    assert cause.path == named.value.path
    with pytest.raises(ConfigError) as plain:
        config_from_dict(bad)
    assert plain.value.__cause__ is not plain.value  # re-raised as it was, not chained to itself


def test_a_link_timeout_is_chained_from_the_timeout() -> None:
    release = threading.Event()
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        try:
            with pytest.raises(LinkTimeout, match=r"arm: no answer from the vehicle within 0.05 s") as err:
                asyncio.run(bounded(pool, release.wait, 30.0, timeout_s=0.05, what="arm"))
        finally:
            release.set()
    assert isinstance(err.value.__cause__, TimeoutError)


def test_no_daemon_socket_names_the_os_error_it_came_from(tmp_path: Path) -> None:
    with pytest.raises(ControlError, match="no daemon socket") as err:
        exchange(tmp_path / "nope.sock", b'{"cmd": "status"}\n', timeout_s=1.0)
    assert isinstance(err.value.__cause__, FileNotFoundError)


def test_the_cli_still_prints_one_line_for_a_chained_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status = main(["plan", "--distance", "20", "--config", str(tmp_path / "missing.yaml")])
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and err.startswith("rtdpd: config error: "), err
    assert "Traceback" not in err and "direct cause" not in err


def test_the_journal_line_names_the_root_cause(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from rtdpd.service.fatal import report

    with pytest.raises(ConfigError) as err:
        load_config(tmp_path / "missing.yaml")
    assert report("config", str(err.value), service=True, exc=err.value) == 2
    line = capsys.readouterr().err
    assert line.count("\n") == 1
    entry = json.loads(line)
    assert entry["error_class"] == "ConfigError"
    assert str(entry["cause"]).startswith("FileNotFoundError: ")
    assert report("config", "no cause", service=True, exc=ConfigError("x", "bad")) == 2
    assert "cause" not in json.loads(capsys.readouterr().err)
