"""The command line's package: each option defined in one place, one function that talks to the
daemon, and the old import paths."""

from __future__ import annotations

import argparse
import ast
import json
import subprocess
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest

import rtdpd.cli
from rtdpd.cli import build_parser, client, main, root

PACKAGE = Path(rtdpd.cli.__file__).parent


def _commands(parser: argparse.ArgumentParser, name: str = "rtdpd") -> dict[str, argparse.ArgumentParser]:
    out = {name: parser}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                out |= _commands(sub, f"{name} {sub_name}")
    return out


def _flag_sites() -> dict[str, list[str]]:
    """Flag -> the modules of rtdpd/cli/ with an ``add_argument`` call naming it (once per call)."""
    sites: dict[str, list[str]] = defaultdict(list)
    for path in sorted(PACKAGE.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "add_argument":
                for arg in node.args:
                    if isinstance(arg, ast.Constant) and isinstance(arg.value, str) and arg.value.startswith("-"):
                        sites[arg.value].append(path.name)
    return sites


def test_every_flag_is_defined_once_and_a_shared_one_in_options() -> None:
    sites = _flag_sites()
    users: dict[str, set[str]] = defaultdict(set)
    for name, parser in _commands(build_parser()).items():
        for action in parser._actions:
            for flag in action.option_strings:
                users[flag].add(name)
    assert {flag for flag in users if flag not in ("-h", "--help")} <= set(sites)  # the walk sees every flag
    assert {flag: where for flag, where in sites.items() if len(where) != 1} == {}
    shared = {flag for flag, names in users.items() if len(names) > 1 and flag not in ("-h", "--help")}
    assert {"--config", "--airframe", "--json", "--lambda", "--plot", "--socket", "--distance", "--alt"} <= shared
    assert {flag: sites[flag] for flag in shared if sites[flag] != ["options.py"]} == {}


def test_only_the_client_module_talks_to_the_daemon() -> None:
    importers = []
    for path in sorted(PACKAGE.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("rtdpd.service.control"):
                importers.append(path.name)
    assert importers == ["client.py"]


def test_every_client_command_sends_one_request_through_ask(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    sent: list[dict[str, Any]] = []

    def ask(args: argparse.Namespace, payload: dict[str, Any], *, pick: str | None = None) -> dict[str, Any]:
        sent.append(payload)
        return {"ok": True, "state": "idle", "status": {"state": "idle", "reason": "waiting"}, "gripper": "held"}

    monkeypatch.setattr(client, "ask", ask)
    argv = [
        ["mission", "start", "--goal", "250,0", "--lambda", "0.7", "--return", "--lambda-return", "0.2"],
        ["mission", "goal", "--gps", "47.5,8.5"],
        ["mission", "lambda", "0.5"],
        ["mission", "abort"],
        ["status"],
        ["gripper", "status"],
    ]
    for args in argv:
        assert main(args) == 0, capsys.readouterr().err
    assert sent == [
        {
            "cmd": "mission.start",
            "lambda": 0.7,
            "goal": [250.0, 0.0],
            "takeoff": False,
            "release_at_goal": False,
            "land": False,
            "return": True,
            "lambda_return": 0.2,
        },
        {"cmd": "mission.goal", "goal_gps": [47.5, 8.5]},
        {"cmd": "mission.lambda", "lambda": 0.5},
        {"cmd": "mission.abort"},
        {"cmd": "status"},
        {"cmd": "gripper", "action": "status"},
    ]
    out = capsys.readouterr().out.splitlines()
    assert out[:4] == ["mission started (idle)", "goal now 47.5000000, 8.5000000", "λ now 0.5", "aborted (idle)"]


def test_the_old_import_paths_still_work() -> None:
    from rtdpd.cli import EXIT_FAILED, EXIT_OK, EXIT_USAGE, LAMBDA_MEANING, names, root
    from rtdpd.cli_names import print_names_as_typed, refuse_empty_names

    assert (EXIT_OK, EXIT_FAILED, EXIT_USAGE) == (0, 1, 2) and LAMBDA_MEANING.startswith("energy/time weight λ")
    assert main is root.main and build_parser is root.build_parser
    assert refuse_empty_names is names.refuse_empty_names and print_names_as_typed is names.print_names_as_typed


def _choices(parser: argparse.ArgumentParser) -> list[str]:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return list(sub.choices)


def test_main_builds_only_the_command_it_runs_and_the_same_parser_for_it() -> None:
    assert _choices(build_parser()) == list(root.COMMANDS)  # the order of rtdpd --help
    full = _commands(build_parser())
    for name in root.COMMANDS:
        alone = _commands(build_parser(name))
        assert _choices(build_parser(name)) == [name]
        for line, parser in alone.items():
            if line != "rtdpd":
                assert parser.format_help() == full[line].format_help(), line
    assert root._command(["status", "--json"]) == "status"
    assert root._command(["--help", "status"]) is None and root._command(["statu"]) is None
    assert root._command([]) is None


def test_a_misspelt_command_is_told_with_every_choice(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["statu"]) == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'statu'" in err and all(repr(name) in err for name in root.COMMANDS)


def test_a_light_command_imports_only_its_own_family() -> None:
    probe = (
        "import contextlib, io, json, sys\n"
        "from rtdpd.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):\n"
        "    code = main(['status', '--socket', '/nonexistent/rtdpd.sock'])\n"
        "print(json.dumps([code, sorted(m for m in sys.modules if m.startswith('rtdpd.cli.'))]))\n"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, check=True)
    code, modules = json.loads(out.stdout.strip().splitlines()[-1])
    assert code == 1  # no daemon there
    assert {"rtdpd.cli.status", "rtdpd.cli.client"} <= set(modules)
    others = {f"rtdpd.cli.{module}" for module, _ in root.COMMANDS.values()} - {"rtdpd.cli.status"}
    assert sorted(others & set(modules)) == []
