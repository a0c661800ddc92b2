"""No traceback from any command on any input you can type.

Walks the parser itself: every command and action, every option or positional that takes a
value, each given the values a hurried pilot types by mistake. Each command runs in-process
through ``rtdpd.cli.main`` with Python's own stream error handlers (stdout strict, stderr
backslashreplace). Nothing flies or connects: the client commands get a socket that does not
exist, and the commands that would run for good (serve, sim-vehicle, demo) stop at the point
where they would go live, after every check of their flags and configuration.
"""

from __future__ import annotations

import argparse
import io
import os
import signal
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import structlog

from rtdpd import cli
from rtdpd.cli import build_parser, main

#: A value per metavar for the arguments a command requires (the baseline the bad value joins).
GOOD = {"L": "0.5", "N,E": "10,0", "LAT,LON": "47.39,8.54", "FLIGHT.csv": "absent.csv", "PNG": "out.png",
        "YAML": "out.yaml"}  # fmt: skip


class Live(BaseException):
    """The command got past its checks to where it would fly, connect or stream (not an Exception,
    so main's own handlers let it through)."""


def _values(tmp: Path) -> list[str]:
    (tmp / "adir").mkdir(exist_ok=True)
    (tmp / "text").write_text("not what any option wants\n")
    if not (tmp / "fifo").exists():
        os.mkfifo(tmp / "fifo")  # opened blindly, it would block for ever
    # a directory, a missing file, a missing directory, a text file, a FIFO
    paths = [tmp / "adir", tmp / "absent.yaml", tmp / "nodir" / "x", tmp / "text", tmp / "fifo"]
    latin1 = [os.fsdecode(b"\xff\xfe") + ".yaml", os.fsdecode(b"\xe4") + ".png"]  # not UTF-8: surrogateescape
    return ["", " ", "nan", "inf", "-1", "1e999", "x", "9" * 5000, *map(str, paths), *latin1]


def _takes_value(action: argparse.Action) -> bool:
    return action.nargs != 0 and not isinstance(action, argparse._SubParsersAction)


def _subparsers(parser: argparse.ArgumentParser) -> argparse._SubParsersAction | None:  # type: ignore[type-arg]
    return next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)


def _good(action: argparse.Action) -> str:
    if action.choices:
        return str(next(iter(action.choices)))
    assert action.metavar in GOOD, f"no sample value for required {action.dest} ({action.metavar}): add it to GOOD"
    return GOOD[str(action.metavar)]


def _baseline(parser: argparse.ArgumentParser, tested: argparse.Action | None) -> tuple[list[str], list[str]]:
    """What ``parser`` requires besides ``tested``, as (options, then positionals and the simplest
    action of a parser with actions); client commands get a socket nobody listens on."""
    skip = {id(tested)}
    first: set[int] = set()  # of a required group, the first member stands in for all
    for group in parser._mutually_exclusive_groups:
        if tested in group._group_actions:
            skip |= {id(a) for a in group._group_actions}
        elif group.required:
            first.add(id(group._group_actions[0]))
    options: list[str] = []
    positionals: list[str] = []
    for action in parser._actions:
        if id(action) in skip or not _takes_value(action):
            continue
        if action.option_strings and (action.required or id(action) in first):
            options += [action.option_strings[-1], _good(action)]
        elif not action.option_strings:
            positionals.append(_good(action))
    flags = {a.option_strings[-1] for a in parser._actions if a.option_strings}
    if "--socket" in flags and getattr(tested, "dest", "") != "socket":
        options += ["--socket", "absent.sock"]
    if "--distance" in flags and getattr(tested, "dest", "") != "distance":
        options += ["--distance", "20"]  # a value that is accepted flies a short journey
    sub = _subparsers(parser)
    if sub is not None:
        name, child = min(sub.choices.items(), key=lambda kv: sum(a.required for a in kv[1]._actions))
        child_options, child_positionals = _baseline(child, None)
        positionals += [name, *child_options, *child_positionals]
    return options, positionals


def _cases(tmp: Path) -> Iterator[tuple[list[str], str]]:
    """(argv, what) for every value-taking argument of every command and every bad value."""

    def walk(parser: argparse.ArgumentParser, path: list[str]) -> Iterator[tuple[list[str], str]]:
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, child in action.choices.items():
                    yield from walk(child, [*path, name])
            elif _takes_value(action) and not isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
                options, tail = _baseline(parser, action)
                for value in _values(tmp):
                    given = [action.option_strings[-1], value] if action.option_strings else [value]
                    yield [*path, *options, *given, *tail], f"{' '.join(path)} {action.option_strings or action.dest}"

    yield from walk(build_parser(), [])


@pytest.fixture
def offline(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """In tmp_path, with the points where commands go live replaced by :class:`Live`."""
    import rtdpd.service.demo
    import rtdpd.service.logs
    import rtdpd.service.serve
    import rtdpd.sim.vehicle

    async def live(*_a: object, **_k: object) -> None:
        raise Live

    def start(vehicle: rtdpd.sim.vehicle.TestVehicle) -> None:
        vehicle.stop()  # its links were opened by the constructor, after every check
        raise Live

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(rtdpd.service.serve, "serve", live)
    monkeypatch.setattr(rtdpd.service.demo, "run_demo", live)
    monkeypatch.setattr(rtdpd.sim.vehicle.TestVehicle, "start", start)
    monkeypatch.setattr(rtdpd.service.logs, "route_mavsdk_log", lambda *_a, **_k: None)
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    saved = structlog.get_config()
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    yield tmp_path
    structlog.configure(**saved)
    for sig, handler in handlers.items():
        signal.signal(sig, handler)


def _run(argv: list[str]) -> tuple[int | str, str]:
    """main(argv) with stdout/stderr as Python makes them for a UTF-8 locale; (status or 'live', stderr)."""
    out = io.TextIOWrapper(io.BytesIO(), encoding="utf-8", errors="strict")
    err = io.TextIOWrapper(io.BytesIO(), encoding="utf-8", errors="backslashreplace")
    old = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = out, err
    try:
        status: int | str = main(argv)
    except Live:
        status = "live"
    except SystemExit as exc:  # --help would: nothing here asks for it
        status = f"SystemExit({exc.code})"
    finally:
        sys.stdout, sys.stderr = old
    err.flush()
    assert isinstance(err.buffer, io.BytesIO)
    return status, err.buffer.getvalue().decode("utf-8", "replace")


@pytest.mark.fuzz
def test_every_argument_refuses_every_bad_value_in_one_line(offline: Path) -> None:
    """The whole walk (the fuzz tier; the unit tier runs the one below)."""
    cases = list(_cases(offline))
    assert len(cases) > 500  # the parser's ~80 value-taking arguments, each with every bad value
    _check(cases)


def test_every_argument_refuses_a_bad_value_in_one_line(offline: Path) -> None:
    """The unit tier's share of the walk: every argument once, the bad values taken in turn (the
    k-th argument gets the (k mod n)-th value, each value goes to several arguments)."""
    n = len(_values(offline))
    cases = list(_cases(offline))
    chosen = [case for i, case in enumerate(cases) if i % n == (i // n) % n]
    assert len(chosen) == len({what for _, what in cases}) > 60
    _check(chosen)


def _check(cases: list[tuple[list[str], str]]) -> None:
    """Each case refused in one line naming rtdpd, or accepted; most refused."""
    wrong = []
    accepted: list[str] = []
    refused = 0
    for argv, what in cases:
        status, err = _run(argv)
        if status == "live" or (status == 0 and err == ""):  # accepted: a name that can be written, say
            accepted.append(f"{what} {argv[-1][:20]!r}")
            continue
        refused += 1
        one_line = err.count("\n") == 1 and err.startswith("rtdpd: ")
        if status not in (1, 2) or not one_line or "Traceback" in err or "internal error" in err:
            wrong.append(f"{what} {argv[-1][:40]!r}: status {status}, stderr {err[:300]!r}")
    assert not wrong, "\n".join(wrong[:30]) + f"\n({len(wrong)} in all)"
    assert refused > 0.8 * len(cases), accepted


def test_a_file_name_that_is_not_utf8_is_written_and_printed_as_typed(offline: Path) -> None:
    name = os.fsdecode(b"\xe4.png")  # how Python hands over the argument $'\xe4.png'
    out = io.TextIOWrapper(io.BytesIO(), encoding="utf-8", errors="strict")  # stdout in a UTF-8 locale
    old = sys.stdout
    sys.stdout = out
    try:
        assert main(["plan", "--distance", "20", "--plot", name]) == 0
        out.flush()
    finally:
        sys.stdout = old
    assert (offline / os.fsdecode(b"\xe4.png")).is_file()
    assert isinstance(out.buffer, io.BytesIO) and out.buffer.getvalue().endswith(b"/\xe4.png\n")


def test_numbers_refuse_every_non_number() -> None:
    parser = build_parser()
    plan = _subparsers(parser).choices["plan"]  # type: ignore[union-attr]
    numeric = [a for a in plan._actions if a.type is not None and a.option_strings]
    assert {"--lambda", "--distance", "--battery-wh"} <= {a.option_strings[-1] for a in numeric}
    for action in numeric:
        for text in ("", "nan", "inf", "-inf", "1e999", "x"):
            with pytest.raises((argparse.ArgumentTypeError, ValueError)):
                action.type(text)  # type: ignore[misc,operator]
    assert cli.EXIT_USAGE == 2
