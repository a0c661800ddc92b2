"""--lambda is one option: every command parses, validates and explains it the same way."""

from __future__ import annotations

import pytest

from rtdpd.cli import LAMBDA_MEANING, build_parser, main

COMMANDS = {
    "plan": [],
    "simulate": [],
    "demo": [],
    "mission start": ["--goal", "1,0"],
}


def _parse(argv: list[str]):  # type: ignore[no-untyped-def]
    return build_parser().parse_args(argv)


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_takes_the_same_lambda(command: str) -> None:
    args = _parse([*command.split(), *COMMANDS[command], "--lambda", "0.25"])
    got = args.lams if command == "simulate" else args.lam
    assert got == ([[0.25]] if command == "simulate" else 0.25)


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("bad", ["1.5", "-0.1", "nan", "x"])
def test_every_command_refuses_a_bad_lambda_alike(
    command: str, bad: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([*command.split(), *COMMANDS[command], f"--lambda={bad}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rtdpd: error: --lambda must be ") and err.count("\n") == 1, err


@pytest.mark.parametrize("command", ["plan", "demo", "mission start"])
def test_help_says_what_lambda_weighs_and_its_default(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        _parse([*command.split(), "--help"])
    flat = " ".join(capsys.readouterr().out.split())
    assert f"--lambda L {LAMBDA_MEANING} (default: " in flat


def test_defaults_where_lambda_is_left_out() -> None:
    assert _parse(["demo"]).lam == 0.7
    assert _parse(["plan"]).lam is None  # planner.default_lambda, from the config
    assert _parse(["mission", "start", "--goal", "1,0"]).lam is None  # the daemon's default
    assert _parse(["simulate", "--lambda", "0.2,0.5", "--lambda", "0.7"]).lams == [[0.2, 0.5], [0.7]]
