"""The light commands start fast: they import neither numpy, mavsdk, the planner, the daemon, structlog,
yaml nor asyncio."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("numpy", "mavsdk", "matplotlib", "rtdpd.planner", "rtdpd.service.daemon", "structlog", "yaml", "asyncio")

_PROBE = """
import contextlib, io, json, sys
from rtdpd.cli import main
argv = json.loads(sys.argv[1])
if argv:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
    print(json.dumps({"code": code, "modules": sorted(sys.modules)}))
else:
    print(json.dumps({"code": None, "modules": sorted(sys.modules)}))
"""


def _loaded(argv: list[str]) -> tuple[object, set[str]]:
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(argv)], capture_output=True, text=True, timeout=60, check=True
    )
    reply = json.loads(out.stdout.strip().splitlines()[-1])
    return reply["code"], set(reply["modules"])


def _heavy(modules: set[str]) -> list[str]:
    return sorted(m for m in modules if any(m == h or m.startswith(h + ".") for h in HEAVY))


def test_importing_the_cli_loads_nothing_heavy() -> None:
    _, modules = _loaded([])
    assert "rtdpd.cli" in modules
    assert _heavy(modules) == []


@pytest.mark.parametrize(
    "argv",
    [
        ["--help"],
        ["status", "--help"],
        ["status", "--socket", "/nonexistent/rtdpd.sock"],
        ["mission", "abort", "--socket", "/nonexistent/rtdpd.sock"],
        ["mission", "lambda", "0.5", "--socket", "/nonexistent/rtdpd.sock"],
        ["gripper", "release", "--socket", "/nonexistent/rtdpd.sock"],
    ],
)
def test_light_commands_load_nothing_heavy(argv: list[str]) -> None:
    code, modules = _loaded(argv)
    assert code in (0, 1), code  # help, or "no daemon socket" (exit 1)
    if "--help" not in argv:
        assert code == 1 and "rtdpd.service.control" in modules  # it did try the socket
    assert _heavy(modules) == []
