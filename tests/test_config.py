"""Configuration loading: the shipped YAML is the embedded default, and every kind of bad
value is an error that names its key path."""

from __future__ import annotations

import datetime
import os
import re
from pathlib import Path

import pytest
from support import free_udp_port

from rtdpd.cli import main
from rtdpd.config import MAX_FILE_BYTES, Config, config_from_dict, load_config, parse_yaml, replace_in
from rtdpd.errors import ConfigError, PlanInfeasible
from rtdpd.planner import validate_config

SHIPPED = Path(__file__).resolve().parents[1] / "config" / "rtdpd.yaml"


def test_shipped_yaml_equals_embedded_default() -> None:
    assert load_config(SHIPPED) == Config()
    assert load_config(None) == Config()


def test_default_is_table_1_f550() -> None:
    cfg = Config()
    a = cfg.airframe
    assert (a.mass_kg, a.arm_length_m, a.rotor_count) == (3.4, 0.27, 6)
    assert (a.thrust_coefficient, a.power_coefficient, a.power_exponent) == (9.85e-6, 2e-8, 3.3659)
    assert a.max_velocity_mps == 12.0 and a.inertia_kgm2 == (0.037, 0.037, 0.05)
    assert cfg.payload.frontal_area_m2 == 0.12
    assert (cfg.controller.velocity_kp, cfg.controller.attitude_kd, cfg.controller.position_kp) == (0.15, 8.0, 0.4)


@pytest.mark.parametrize(
    ("data", "path", "fragment"),
    [
        ({"planner": {"horizon_stagse": 10}}, "planner.horizon_stagse", "unknown key; allowed here: interval_m"),
        ({"plannr": {}}, "plannr", "unknown key"),
        ({"planner": {"horizon_stages": "ten"}}, "planner.horizon_stages", "must be an integer"),
        ({"planner": {"horizon_stages": 2.5}}, "planner.horizon_stages", "must be an integer"),
        ({"planner": {"dv_mps": True}}, "planner.dv_mps", "must be a number"),
        ({"planner": {"default_lambda": 1.5}}, "planner.default_lambda", "within [0.0, 1.0]"),
        ({"airframe": {"mass_kg": 0}}, "airframe.mass_kg", "within (0.0, 100.0] kg"),
        ({"airframe": {"mass_kg": float("nan")}}, "airframe.mass_kg", "finite"),
        ({"airframe": {"inertia_kgm2": [1, 2]}}, "airframe.inertia_kgm2", "list of 3 numbers"),
        ({"airframe": {"inertia_kgm2": [1, "x", 2]}}, "airframe.inertia_kgm2[1]", "must be a number"),
        ({"airframe": {"frame_drag": {"coefficent": 1}}}, "airframe.frame_drag.coefficent", "unknown key"),
        ({"airframe": {"frame_drag": 3}}, "airframe.frame_drag", "must be a mapping"),
        ({"environment": {"hellman": "windy"}}, "environment.hellman", "must be one of unstable-open-water"),
        ({"environment": {"hellman": 1.2}}, "environment.hellman", "within [0.0, 1.0]"),
        ({"planner": {"energy_norm_j": "lots"}}, "planner.energy_norm_j", "a number or auto"),
        ({"planner": {"v_max_mps": 13.0}}, "planner.v_max_mps", "exceeds airframe.max_velocity_mps"),
        ({"environment": {"altitude_m": 5, "ground_elevation_m": 10}}, "environment.altitude_m", "not above"),
        ([1, 2], "(top level)", "must be a mapping"),
    ],
)
def test_bad_values_name_their_key(data: object, path: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        config_from_dict(data)
    assert err.value.path == path
    assert fragment in str(err.value)
    assert "\n" not in str(err.value)


def test_good_values_are_coerced() -> None:
    cfg = config_from_dict(
        {
            "planner": {"interval_m": 2, "energy_norm_j": 5000, "time_norm_s": 20},
            "environment": {"hellman": 0.3},
            "airframe": {"inertia_kgm2": [1, 2, 3]},
        }
    )
    assert cfg.planner.interval_m == 2.0 and isinstance(cfg.planner.interval_m, float)
    assert cfg.planner.energy_norm_j == 5000.0 and cfg.planner.time_norm_s == 20.0
    auto = config_from_dict({"planner": {"energy_norm_j": "auto", "time_norm_s": None}}).planner
    assert auto.energy_norm_j is None and auto.time_norm_s is None
    assert cfg.environment.hellman_exponent == 0.3
    assert cfg.airframe.inertia_kgm2 == (1.0, 2.0, 3.0)
    assert config_from_dict({"environment": {"hellman": "stable-inhabited"}}).environment.hellman_exponent == 0.60


def test_file_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("planner:\n  horizon_stagse: 10\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: planner\.horizon_stagse: unknown key"):
        load_config(bad)
    broken = tmp_path / "broken.yaml"
    broken.write_text("planner: [\n")
    with pytest.raises(ConfigError, match=r"broken\.yaml: line \d+: not valid YAML"):
        load_config(broken)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert load_config(empty) == Config()


def test_replace_in_validates() -> None:
    cfg = replace_in(Config(), "planner", dv_mps=0.5)
    assert cfg.planner.dv_mps == 0.5
    with pytest.raises(ConfigError, match=r"planner\.dv_mps"):
        replace_in(Config(), "planner", dv_mps=-1.0)


# --------------------------------------------------------------------------- files that used to crash
# Each class of bad file a tester found (19 tracebacks, a FIFO that blocked forever, an alias
# bomb that took 46 s and 2.5 GB) with the one line a pilot now reads.

BOMB = "".join(
    f"{name}: &{name} [{', '.join([f'*{prev}'] * 9 if prev else ['lol'] * 9)}]\n"
    for prev, name in zip([None, *"abcdefgh"], "abcdefghi", strict=True)
)


#: A list of 9**10 "lol"s that shares its parts, as the bomb's aliases build it.
LAUGHS: list[object] = ["lol"] * 9
for _ in range(9):
    LAUGHS = [LAUGHS] * 9


def pilot_line(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """Run the CLI in-process; its exit status and the single stderr line it printed."""
    status = main(argv)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return status, err.rstrip("\n")


def test_alias_bomb_fixture_is_the_small_file_that_exploded() -> None:
    assert len(BOMB.encode()) < 500 and BOMB.count("*") == 72


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"airframe:\n  name: F\xe4550\n", "line 2: not UTF-8: byte 0xe4 at byte offset 19; save it as UTF-8"),
        (
            "planner: {}\n".encode("utf-16"),
            "(file): is UTF-16 (it starts with a UTF-16 byte-order mark); save it as UTF-8",
        ),
        (
            b"planner:\n  horizon_stages: " + b"9" * 4000 + b"\n",
            "line 2: a number written with more than 30 digits: '" + "9" * 27 + "...",
        ),
        (b"planner:\n  dv_mps: 1." + b"5" * 4000 + b"\n", "line 2: a number written with more than 30 digits"),
        (BOMB.encode(), "line 1: YAML anchors and aliases (&name, *name) are not allowed in an rtdpd config"),
        (b"a: &x 1\n", "line 1: YAML anchors and aliases (&name, *name) are not allowed in an rtdpd config"),
        (b"planner: " + b"[" * 100 + b"]" * 100 + b"\n", "line 1: nested deeper than 32 levels"),
        (b"".join(b" " * i + b"k%d:\n" % i for i in range(40)), "line 32: nested deeper than 32 levels"),
        (b"airframe:\n  name: " + b"x" * 5000 + b"\n", "line 2: a value of 5000 characters; at most 4096 are allowed"),
        (b"[" + b"0," * 20000 + b"0]\n", "line 1: more than 10000 YAML values; a config has a few hundred"),
        (
            b"airframe:\n  name: !!binary aGVsbG8=\n",
            "line 2: the YAML tag '!!binary' is not allowed in an rtdpd config",
        ),
        (b"airframe: !!set {a: null}\n", "line 1: the YAML tag '!!set' is not allowed in an rtdpd config"),
        (b"airframe:\n  name: !!timestamp 2024-13-45\n", "line 2: the YAML tag '!!timestamp' is not allowed"),
        (
            b"x: !!python/object/apply:os.system [ls]\n",
            "line 1: the YAML tag '!!python/object/apply:os.system' is not allowed",
        ),
        (b"planner:\n  horizon_stages: !!int ten\n", "line 2: 'ten' is not an integer"),
        (b"planner:\n  horizon_stages: 0x_\n", "line 2: '0x_' is not an integer"),
        (b"payload:\n  attached: !!bool maybe\n", "line 2: 'maybe' is not true or false"),
        (b"planner:\n  dv_mps: 0.2\nplanner:\n  dv_mps: 0.3\n", "line 3: duplicate key planner (first on line 1)"),
        (b"airframe:\n  name: a\x07b\n", "line 2: control character U+0007 is not allowed in YAML"),
        (
            b"planner: {}\n---\nlink: {}\n",
            "line 2: not valid YAML: expected a single document in the stream, but found",
        ),
        (b'service:\n  socket_path: "/run/a\\0b"\n', "service.socket_path: must not contain a NUL character"),
        (b"planner:\n  dv_mps: .inf\n", "planner.dv_mps: must be a finite number, got inf"),
        (
            b"planner:\n  energy_norm_j: 9000\n",
            "planner.time_norm_s: set both energy_norm_j and time_norm_s, or neither",
        ),
    ],
)
def test_bad_files_are_one_line_for_the_pilot(
    content: bytes, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "rtdpd.yaml"
    bad.write_bytes(content)
    with pytest.raises(ConfigError) as err:
        load_config(bad)
    assert err.value.source == str(bad)
    assert len(str(err.value)) < len(str(bad)) + 200  # never a 4000-character value
    status, line = pilot_line(["plan", "--config", str(bad)], capsys)
    assert status == 2
    assert line.startswith(f"rtdpd: config error: {bad}: {message}")


def test_special_files_are_refused_by_name(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)  # opening it for reading would wait for a writer forever
    link = tmp_path / "dangling.yaml"
    link.symlink_to(tmp_path / "gone.yaml")
    cases = {
        fifo: "(file): is a FIFO (named pipe), not a regular file",
        Path("/dev/zero"): "(file): is a character device, not a regular file",
        tmp_path: "(file): is a directory, not a regular file",
        link: "(file): cannot read: No such file or directory",
        tmp_path / "missing.yaml": "(file): cannot read: No such file or directory",
    }
    for path, message in cases.items():
        status, line = pilot_line(["plan", "--config", str(path)], capsys)
        assert (status, line) == (2, f"rtdpd: config error: {path}: {message}")


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads any file")
def test_unreadable_file(tmp_path: Path) -> None:
    secret = tmp_path / "rtdpd.yaml"
    secret.write_text("planner: {}\n")
    secret.chmod(0)
    with pytest.raises(ConfigError, match=r"\(file\): cannot read: Permission denied"):
        load_config(secret)


def test_size_cap(tmp_path: Path) -> None:
    big = tmp_path / "big.yaml"
    big.write_bytes(b"#" * (MAX_FILE_BYTES + 1))
    with pytest.raises(ConfigError, match=r"\(file\): is 262145 bytes; a config file may be at most 262144 bytes"):
        load_config(big)
    big.write_bytes(b"#" * (MAX_FILE_BYTES - 20) + b"\nplanner: {}\n")  # just under the cap: fine
    assert load_config(big) == Config()


def test_harmless_oddities_still_load(tmp_path: Path) -> None:
    f = tmp_path / "rtdpd.yaml"
    f.write_bytes(b"\xef\xbb\xbfairframe:\n  name: 2024-05-01\n")  # a UTF-8 BOM; a name that looks like a date
    assert load_config(f).airframe.name == "2024-05-01"
    f.write_text("# only a comment\n")
    assert load_config(f) == Config()
    f.write_text("planner:\n  horizon_stages: " + "0" * 29 + "7\n")  # 30 digits is still a number
    assert load_config(f).planner.horizon_stages == 7


def test_pure_python_loader_has_the_same_limits() -> None:
    from rtdpd.config.bounded_yaml import _PythonLoader

    for text, fragment in [
        (BOMB, "anchors and aliases"),
        ("a: " + "[" * 40 + "]" * 40, "nested deeper than 32 levels"),
        ("a: " + "9" * 40, "more than 30 digits"),
        ("a: !!binary aGk=", "'!!binary' is not allowed"),
        ("a: 1\na: 2\n", "duplicate key a"),
    ]:
        with pytest.raises(ConfigError, match=re.escape(fragment)):
            parse_yaml(text, loader=_PythonLoader)
    assert parse_yaml("a: 2024-05-01\nb: [1, 2.5, yes, ~]\n", loader=_PythonLoader) == {
        "a": "2024-05-01",
        "b": [1, 2.5, True, None],
    }


@pytest.mark.parametrize(
    ("data", "path", "fragment"),
    [
        ({"planner": {"horizon_stages": 10**4000}}, "planner.horizon_stages", "got an integer of about 4001 digits"),
        ({"planner": {"dv_mps": -(10**400)}}, "planner.dv_mps", "got a negative integer of about 401 digits"),
        ({"airframe": {"inertia_kgm2": [1, 10**999, 1]}}, "airframe.inertia_kgm2[1]", "an integer of about 1000"),
        ({"airframe": {"name": datetime.date(2024, 5, 1)}}, "airframe.name", "got datetime.date(2024, 5, 1)"),
        ({"airframe": {"name": b"\x00" * 5000}}, "airframe.name", "must be a string, got b'\\x00"),
        ({"airframe": {"name": {1, 2}}}, "airframe.name", "must be a string, got {1, 2}"),
        ({"airframe": {"name": "x" * 5000}}, "airframe.name", "is 5000 characters long; at most 4096"),
        ({"payload": {"attached": datetime.datetime(2024, 5, 1)}}, "payload.attached", "must be true or false"),
        ({"planner": {"energy_norm_j": frozenset()}}, "planner.energy_norm_j", "a number or auto; got frozenset()"),
        ({"planner": {"horizon_stages": "y" * 4000}}, "planner.horizon_stages", "must be an integer, got 'yyyy"),
        ({"planner": {"time_norm_s": 30.0}}, "planner.energy_norm_j", "set both energy_norm_j and time_norm_s"),
        ({"x" * 4000: 1}, "x" * 57 + "...", "unknown key"),
        (
            {"airframe": {"name": LAUGHS}},
            "airframe.name",
            "must be a string, got [[[...], [...], [...], [...], ...], [[...]",
        ),
        ({10**5000: 1}, "an integer of about 5001 digits", "unknown key"),
    ],
)
def test_odd_python_values_are_config_errors(data: object, path: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        config_from_dict(data)
    assert err.value.path == path
    assert fragment in err.value.problem
    assert len(err.value.problem) < 300 and "\n" not in str(err.value)


# --------------------------------------------------------------------------- link.safe_offboard_loss_actions


@pytest.mark.parametrize(("action", "name"), [(0, "Position"), (1, "Altitude"), (2, "Manual"), (5, "Hold")])
def test_offboard_loss_actions_that_keep_flying_are_refused(action: int, name: str) -> None:
    with pytest.raises(ConfigError) as err:
        config_from_dict({"link": {"safe_offboard_loss_actions": [4, action]}})
    assert err.value.path == "link.safe_offboard_loss_actions[1]"
    assert err.value.problem == (
        f"{action} ({name}) keeps the vehicle flying after the companion computer is lost, which defeats the "
        "daemon's interlock; allowed: 3 (Return), 4 (Land), 6 (Terminate), 7 (Disarm)"
    )


def test_offboard_loss_actions_that_end_the_flight_are_accepted() -> None:
    assert Config().link.safe_offboard_loss_actions == (3, 4)
    for actions in ([3], [4], [6], [7], [3, 4, 6, 7]):
        assert config_from_dict({"link": {"safe_offboard_loss_actions": actions}}).link.safe_offboard_loss_actions == (
            tuple(actions)
        )
    for bad, fragment in [
        ([], "must list at least 1 of 3 (Return)"),
        ([8], "must be one of 3 (Return)"),
        ([True], "integer"),
    ]:
        with pytest.raises(ConfigError, match=re.escape(fragment)):
            config_from_dict({"link": {"safe_offboard_loss_actions": bad}})


# --------------------------------------------------------------------------- the shared validation


@pytest.mark.parametrize(
    ("data", "path", "fragment"),
    [
        ({"airframe": {"max_tilt_deg": 1e-6}}, "airframe.max_tilt_deg", "holding even 0.1 m/s (planner.dv_mps) needs"),
        ({"environment": {"wind_speed_mps": 40.0}}, "environment.wind_speed_mps", "+40.0 m/s head wind"),
        ({"airframe": {"mass_kg": 1e-7}}, "airframe.mass_kg", "too light for its drag areas"),
        (
            {"airframe": {"thrust_coefficient": 1e-300, "power_coefficient": 1.0, "power_exponent": 5.0}},
            "airframe.power_coefficient",
            "cannot hover: Eq. 20 gives inf W",
        ),
        (
            {"environment": {"wind_height_m": 1e-320, "wind_speed_mps": 1.0, "hellman": 1.0}},
            "environment.wind_height_m",
            "the wind law (Eq. 26) extrapolates",
        ),
        (
            {"planner": {"energy_norm_j": 1e-300, "time_norm_s": 1e-300}},
            "planner.energy_norm_j",
            "is so small that the cost of one horizon overflows",
        ),
    ],
)
def test_what_the_planner_cannot_build_is_a_config_error(data: dict[str, object], path: str, fragment: str) -> None:
    cfg = config_from_dict(data)  # every key is in range; only building the planner shows the problem
    with pytest.raises(ConfigError) as err:
        validate_config(cfg)
    assert err.value.path == path
    assert fragment in err.value.problem


def test_default_and_shipped_configs_validate() -> None:
    assert validate_config(Config()) == Config()
    assert validate_config(load_config(SHIPPED)) == Config()


def test_an_airframe_that_cannot_start_is_refused_like_plan_does() -> None:
    weak = config_from_dict({"airframe": {"max_accel_mps2": 0.05}, "planner": {"dv_mps": 1.0}})
    with pytest.raises(PlanInfeasible, match=r"^airframe\.max_accel_mps2: no journey can start"):
        validate_config(weak)


def loopback(tmp_path: Path, link: str = "") -> str:
    """Link and service sections that keep a serve which got past the check on loopback and in tmp_path."""
    port = free_udp_port()
    return (
        f"link:\n  url: udpin://127.0.0.1:{port}\n  connect_timeout_s: 1.0\n{link}"
        f"service:\n  socket_path: {tmp_path / 'rtdpd.sock'}\n  log_dir: {tmp_path / 'flights'}\n"
    )


@pytest.mark.parametrize(
    ("content", "link", "message"),
    [
        ("planner:\n  energy_norm_j: 9000\n", "", "planner.time_norm_s: set both"),  # was refused by plan only
        ("airframe:\n  max_tilt_deg: 0.000001\n", "", "airframe.max_tilt_deg: holding even"),  # ditto (tables)
        ("", "  safe_offboard_loss_actions: [0]\n", "link.safe_offboard_loss_actions[0]: 0 (Position) keeps"),
        (BOMB, "", "line 1: YAML anchors and aliases"),
    ],
)
def test_serve_plan_and_simulate_refuse_the_same_files(
    content: str, link: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "rtdpd.yaml"
    bad.write_text(content + loopback(tmp_path, link))
    lines = set()
    for command in (["plan", "--distance", "20"], ["simulate", "--distance", "20"], ["serve"]):
        status, line = pilot_line([*command, "--config", str(bad)], capsys)
        assert status == 2
        lines.add(line)
    assert len(lines) == 1
    assert lines.pop().startswith(f"rtdpd: config error: {bad}: {message}")


def test_serve_refuses_an_airframe_that_cannot_start_like_plan(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    weak = tmp_path / "weak.yaml"
    weak.write_text("airframe:\n  max_accel_mps2: 0.05\nplanner:\n  dv_mps: 1.0\n" + loopback(tmp_path))
    for command in (["plan", "--distance", "10"], ["serve"]):
        status, line = pilot_line([*command, "--config", str(weak)], capsys)
        assert status == 1
        assert line.startswith(f"rtdpd: cannot plan: {weak}: airframe.max_accel_mps2: no journey can start")
