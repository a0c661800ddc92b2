"""``rtdpd plan``: its JSON, its plots, and one-line errors with exit status 2; the help and
shell completion of every command."""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rtdpd.cli import build_parser, main


def test_plan_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "--lambda", "0.7", "--distance", "50", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"lambda", "time_s", "energy_kj", "replans", "profile", "limits"}
    assert out["limits"] == []  # the default config is within PX4's default limits
    assert out["lambda"] == 0.7 and out["replans"] == 50
    assert out["profile"][0] == {"s_m": 0.0, "v_mps": 0.0} and out["profile"][-1]["s_m"] == 50.0
    assert out["profile"][-1]["v_mps"] == 0.0
    assert out["time_s"] > 0 and out["energy_kj"] > 0


def test_plan_text_and_overrides(capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(
            [
                "plan",
                "--lambda",
                "0.2",
                "--distance",
                "40",
                "--interval",
                "2",
                "--dv",
                "0.5",
                "--vmax",
                "10",
                "--horizon",
                "5",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "Δx 2 m" in text and "horizon 5" in text and "replans 20 (" in text


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--lambda", "1.5"], "--lambda must be within [0.0, 1.0], got 1.5"),
        (["--distance", "-3"], "--distance must be within (0.0, 100000.0], got -3"),
        (["--distance", "nan"], "--distance must be a finite number"),
        (["--dv", "x"], "--dv must be a number"),
        (["--horizon", "0"], "--horizon must be within [1, 200]"),
        (["--vmax", "20"], "planner.v_max_mps: 20.0 m/s exceeds airframe.max_velocity_mps"),
        (["--frobnicate"], "unrecognized arguments: --frobnicate"),
    ],
)
def test_bad_flags_exit_2_with_one_line(args: list[str], fragment: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", *args]) == 2
    err = capsys.readouterr().err
    assert fragment in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_misspelt_config_key_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "rtdpd.yaml"
    bad.write_text("planner:\n  interval_mm: 2\n")
    assert main(["plan", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "planner.interval_mm: unknown key" in err and err.count("\n") == 1


def test_infeasible_plan_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    weak = tmp_path / "weak.yaml"
    weak.write_text("airframe:\n  max_accel_mps2: 0.05\nplanner:\n  dv_mps: 1.0\n")
    assert main(["plan", "--config", str(weak), "--distance", "10"]) == 1
    assert "cannot plan" in capsys.readouterr().err


def test_plots_are_written(tmp_path: Path) -> None:
    profile, space = tmp_path / "profile.png", tmp_path / "space.png"
    assert main(["plan", "--distance", "30", "--plot", str(profile)]) == 0
    assert main(["plan", "--dv", "1", "--sweep-plot", str(space), "--initial-speed", "2"]) == 0
    for png in (profile, space):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_module_entry_point_runs() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "rtdpd", "plan", "--lambda", "1.5"], capture_output=True, text=True, check=False
    )
    assert done.returncode == 2 and done.stderr.strip() == "rtdpd: error: --lambda must be within [0.0, 1.0], got 1.5"


def test_sim_vehicle_refuses_other_addresses(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim-vehicle", "--listen", "192.168.1.20:14540"]) == 2
    assert "only talks on loopback" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv",
    [
        ["mission", "--socket", "{s}", "start", "--lambda", "0.5", "--goal", "1,0"],
        ["mission", "start", "--lambda", "0.5", "--goal", "1,0", "--socket", "{s}"],
        ["mission", "abort", "--socket", "{s}"],
        ["mission", "lambda", "0.4", "--socket", "{s}"],
    ],
)
def test_client_options_before_or_after_the_action(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sock = str(tmp_path / "elsewhere.sock")
    assert main([a.format(s=sock) for a in argv]) == 1  # no daemon there: the socket given was the one tried
    assert f"no daemon socket at {sock}" in capsys.readouterr().err


# --------------------------------------------------------------------------- help and completion


def all_parsers() -> dict[str, argparse.ArgumentParser]:
    """Every parser of the command line by its command path ("rtdpd mission start")."""
    found: dict[str, argparse.ArgumentParser] = {}

    def walk(name: str, parser: argparse.ArgumentParser) -> None:
        found[name] = parser
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub_name, sub in action.choices.items():
                    walk(f"{name} {sub_name}", sub)

    walk("rtdpd", build_parser())
    return found


def test_every_option_says_what_it_is_and_its_default() -> None:
    parsers = all_parsers()
    assert {"rtdpd mission start", "rtdpd status", "rtdpd completion", "rtdpd demo"} <= set(parsers)
    for name, parser in parsers.items():
        assert parser.epilog and "rtdpd " in parser.epilog, f"{name}: no example in its epilog"
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction, argparse._VersionAction)):
                continue
            what = f"{name} {'/'.join(action.option_strings) or action.dest}"
            assert action.help, f"{what}: no help"
            if action.option_strings:
                assert "default" in action.help or "required" in action.help, f"{what}: help gives no default"


def test_planner_flags_are_defined_once() -> None:
    parsers = all_parsers()

    def options(name: str) -> dict[str, str | None]:
        return {s: a.help for a in parsers[name]._actions for s in a.option_strings}

    plan, simulate = options("rtdpd plan"), options("rtdpd simulate")
    for flag in ("--distance", "--interval", "--horizon", "--dv", "--config", "--airframe"):
        assert plan[flag] == simulate[flag], flag


def test_bash_completion_names_every_command(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["completion", "bash"]) == 0
    script = capsys.readouterr().out
    commands = {name.split()[-1] for name in all_parsers() if name != "rtdpd"}
    assert commands >= {"plan", "simulate", "serve", "mission", "start", "abort", "status", "gripper", "completion"}
    for command in commands:
        assert re.search(rf"[( ]{re.escape(command)}[ )]", script), f"{command} not completed"
    assert "complete -o bashdefault -F _shtab_rtdpd rtdpd" in script
    for shell in ("zsh", "tcsh"):
        assert main(["completion", shell]) == 0
        assert "rtdpd" in capsys.readouterr().out


def test_completion_of_an_unknown_shell_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["completion", "fish-and-chips"]) == 2
    assert "invalid choice: 'fish-and-chips'" in capsys.readouterr().err
