"""Generated config files: whatever a file holds, the loader and the shared validation end in a
Config or a ConfigError, never another exception, and within bounded work.

Several hundred files are made from the shipped (embedded default) YAML with a fixed seed:
odd values at random keys, odd keys, odd bytes, alias bombs, deep nesting, huge numbers and
strings, YAML tags, duplicate keys, broken encodings, truncations. Each goes through
``load_config`` and ``validate_config`` in-process while the YAML values built and the memory
allocated are counted (no clocks); a few go through the real CLI in a subprocess, as do the
special files (FIFO, device, directory).
"""

from __future__ import annotations

import os
import random
import re
import subprocess
import sys
import tracemalloc
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from support import free_udp_port

import rtdpd.config.bounded_yaml as bounded_yaml
from rtdpd.cli import main
from rtdpd.config import MAX_FILE_BYTES, MAX_NODES, Config, load_config
from rtdpd.errors import ConfigError, PlanInfeasible
from rtdpd.planner import validate_config

SEED = 20190501
SHIPPED = Path(__file__).resolve().parents[1] / "config" / "rtdpd.yaml"
BASE = SHIPPED.read_text(encoding="utf-8")
#: Far above anything a good file needs (a few MB with the planner's tables), far below the
#: 2.5 GB an alias bomb used to take.
MAX_PEAK_BYTES = 32 * 1024 * 1024

# Lines of the base that hold a key and a scalar value: (indent, key, value, comment).
_VALUE_LINE = re.compile(r"^(?P<indent> *)(?P<key>[a-z_0-9]+): +(?P<value>[^#\n]*?)(?P<comment> +#.*)?$")


def _deep_flow(depth: int) -> str:
    return "[" * depth + "1" + "]" * depth


def _deep_block(depth: int) -> str:
    return "".join(" " * i + f"k{i}:\n" for i in range(depth)) + " " * depth + "v: 1\n"


def _odd_values(rng: random.Random) -> list[str]:
    """YAML text for a value: wrong types, extremes, tags, anchors, huge things."""
    return [
        "~",
        "null",
        "true",
        "no",
        "''",
        '"text"',
        "auto",
        "-1",
        "0",
        "1e308",
        "-1e308",
        "1e999",
        ".nan",
        ".inf",
        "-.inf",
        "9" * 4000,
        "-" + "9" * 4000,
        "0." + "1" * 4000,
        "0x" + "f" * 60,
        "0b_",
        "0x_",
        "0o17",
        "190:20:30",
        "2024-05-01",
        "2024-13-45 25:61:61",
        "!!timestamp 2024-01-01",
        "!!binary aGVsbG8=",
        "!!set {a, b}",
        "!!omap [a: 1]",
        "!!pairs [a: 1]",
        "!!python/object:os.system {}",
        "!!python/object/apply:os.system [ls]",
        "!!python/name:os.system",
        "!custom value",
        "!!int ten",
        "!!float x",
        "!!bool maybe",
        "!!str 5",
        "!!null x",
        "&anchor 1",
        "*undefined",
        "[1, 2, 3]",
        "[]",
        "{}",
        "{a: 1}",
        "[3, 0]",
        "[3, 4, 6, 7]",
        "[5]",
        _deep_flow(40),
        _deep_flow(rng.randint(2, 31)),
        '"' + "x" * 5000 + '"',
        "x" * 100,
        '"\\0"',
        '"\\x07"',
        "'\u00e9\u4e2d'",
        "=",
        "<<",
        "[" + ", ".join(["3"] * 200) + "]",
        f"{rng.uniform(-1e6, 1e6):.6g}",
        f"{rng.choice([0.05, 0.5, 1, 2, 5, 10, 100])}",
        str(rng.randint(-10, 300)),
    ]


def _mutate_value(rng: random.Random, lines: list[str]) -> tuple[str, str]:
    """A random key of the base gets a random odd value."""
    spots = [i for i, line in enumerate(lines) if _VALUE_LINE.match(line)]
    i = rng.choice(spots)
    m = _VALUE_LINE.match(lines[i])
    assert m is not None
    value = rng.choice(_odd_values(rng))
    out = lines.copy()
    out[i] = f"{m['indent']}{m['key']}: {value}{m['comment'] or ''}"
    return f"value-{m['key']}", "\n".join(out) + "\n"


def _mutate_key(rng: random.Random, lines: list[str]) -> tuple[str, str]:
    """A key misspelt, a line duplicated, deleted, re-indented, or a section replaced."""
    i = rng.randrange(len(lines))
    out = lines.copy()
    kind = rng.choice(["rename", "duplicate", "delete", "indent", "tab", "section", "extra"])
    if kind == "rename":
        out[i] = re.sub(r"[a-z_]+:", lambda m: m.group(0)[::-1].lstrip(":") + ":", out[i], count=1)
    elif kind == "duplicate":
        out.insert(i, out[i])
    elif kind == "delete":
        del out[i]
    elif kind == "indent":
        out[i] = " " * rng.randint(1, 7) + out[i]
    elif kind == "tab":
        out[i] = "\t" + out[i]
    elif kind == "section":
        out[i] = re.sub(r"^([a-z_]+):.*$", lambda m: f"{m.group(1)}: {rng.choice(['7', '[1]', 'x', '~'])}", out[i])
    else:
        out.insert(i, " " * rng.choice([0, 2, 4]) + f"unknown_{rng.randrange(99)}: {rng.choice(['1', 'x', '[]'])}")
    return f"key-{kind}", "\n".join(out) + "\n"


def _mutate_bytes(rng: random.Random, data: bytes) -> tuple[str, bytes]:
    """Truncations, random bytes inserted or flipped, encodings."""
    kind = rng.choice(["truncate", "insert", "flip", "bom", "utf16", "latin1", "crlf", "nul"])
    cut = rng.randrange(len(data))
    if kind == "truncate":
        return "bytes-truncate", data[:cut]
    if kind == "insert":
        return "bytes-insert", data[:cut] + rng.randbytes(rng.randint(1, 16)) + data[cut:]
    if kind == "flip":
        buf = bytearray(data)
        for _ in range(rng.randint(1, 8)):
            buf[rng.randrange(len(buf))] = rng.randrange(256)
        return "bytes-flip", bytes(buf)
    if kind == "bom":
        return "bytes-bom", b"\xef\xbb\xbf" + data
    if kind == "utf16":
        return "bytes-utf16", data.decode().encode(rng.choice(["utf-16", "utf-16-le", "utf-32"]))
    if kind == "latin1":
        return "bytes-latin1", data.decode().replace("DJI F550", "DJI F550 \u00e9").encode("latin-1", "replace")
    if kind == "crlf":
        return "bytes-crlf", data.replace(b"\n", b"\r\n")
    return "bytes-nul", data[:cut] + b"\x00" + data[cut:]


def _bombs() -> list[tuple[str, str]]:
    """Alias bombs of several shapes, and anchors alone."""
    laughs = "".join(
        f"{n}: &{n} [{', '.join([f'*{p}'] * 9 if p else ['lol'] * 9)}]\n"
        for p, n in zip([None, *"abcdefgh"], "abcdefghi", strict=True)
    )
    maps = "".join(
        f"{n}: &{n} {{{', '.join(f'k{j}: *{p}' if p else f'k{j}: 1' for j in range(9))}}}\n"
        for p, n in zip([None, *"abcdefg"], "abcdefgh", strict=True)
    )
    nested = ", ".join(
        f"&{n} [{', '.join([f'*{p}'] * 9 if p else ['lol'] * 9)}]"
        for p, n in zip([None, *"abcdefgh"], "abcdefghi", strict=True)
    )
    return [
        ("bomb-in-value", f"airframe:\n  name: [{nested}, *i]\n"),  # the tester's: its repr never ends
        ("bomb-in-list-field", f"airframe:\n  inertia_kgm2: [{nested}]\n"),
        ("bomb-lists", laughs),
        ("bomb-maps", maps),
        ("bomb-one-line", "a: &a [x, x, x, x]\nb: &b [*a, *a, *a, *a]\nc: [*b, *b, *b, *b, *b, *b]\n"),
        ("bomb-key", "a: &a [x, x]\n? *a\n: 1\n"),
        ("bomb-merge", "a: &a {x: 1}\nb:\n  <<: [*a, *a]\n"),
        ("bomb-self", "a: &a [*a]\n"),
        ("bomb-in-default", BASE.replace("name: DJI F550", "name: &n DJI F550") + "extra: *n\n"),
        ("anchor-only", BASE.replace("airframe:\n", "airframe: &af\n", 1)),
        ("alias-undefined", "planner: *nothing\n"),
        ("anchor-duplicate", "a: &x 1\nb: &x 2\n"),
    ]


def _specials() -> list[tuple[str, bytes]]:
    body = BASE.encode()
    return [
        ("empty", b""),
        ("comment-only", b"# nothing but a comment\n"),
        ("whitespace-only", b"   \n\n\t\n"),
        ("document-markers", b"---\n...\n"),
        ("two-documents", body + b"---\nplanner: {}\n"),
        ("top-level-list", b"- 1\n- 2\n"),
        ("top-level-scalar", b"hello\n"),
        ("top-level-number", b"9" * 4000 + b"\n"),
        ("deep-block", _deep_block(40).encode()),
        ("nested-ok", b"airframe:\n  frame_drag:\n    coefficient: 1.0\n"),
        ("deep-flow", ("planner: " + _deep_flow(200_000) + "\n").encode()),
        ("deep-map-flow", ("a: " + "{a: " * 100 + "1" + "}" * 100 + "\n").encode()),
        ("many-values", ("a: [" + ",".join(["0"] * (MAX_NODES + 10)) + "]\n").encode()),
        ("over-cap", b"#" * (MAX_FILE_BYTES + 1)),
        ("at-cap", body + b"#" * (MAX_FILE_BYTES - len(body) - 1) + b"\n"),
        ("long-line", b"airframe:\n  name: " + b"y" * 200_000 + b"\n"),
        ("long-key", b"k" * 5000 + b": 1\n"),
        ("random-bytes", random.Random(SEED).randbytes(4096)),
        ("random-ascii", bytes(random.Random(SEED + 1).choice(b" :-[]{}#&*!|>'\"\n\tabc019") for _ in range(4096))),
        ("duplicate-section", body + b"planner:\n  dv_mps: 0.5\n"),
        ("duplicate-key", b"planner:\n  dv_mps: 0.2\n  dv_mps: 0.3\n"),
        ("directive", b"%YAML 1.1\n%TAG !e! tag:example.com,2000:\n---\na: !e!thing 1\n"),
        ("bad-directive", b"%YAML 9.9\n---\na: 1\n"),
        ("control-char", b"airframe:\n  name: a\x1bb\n"),
        ("utf8-surrogate", b"airframe:\n  name: \xed\xa0\x80\n"),
        ("overlong-utf8", b"airframe:\n  name: \xc0\xaf\n"),
        ("nan-everywhere", re.sub(r"(?m)^(\s+\w+): [0-9.e-]+", r"\1: .nan", BASE).encode()),
        ("all-null", re.sub(r"(?m)^(\s+\w+): .*$", r"\1: ~", BASE).encode()),
        ("sections-null", re.sub(r"(?m)^(\w+):.*$", r"\1:", BASE).encode()),
        ("unsafe-obl", BASE.replace("[3, 4]", "[0, 1, 2, 5]").encode()),
        ("norm-half", BASE.replace("energy_norm_j: auto", "energy_norm_j: 5000").encode()),
        (
            "weak-airframe",
            BASE.replace("max_accel_mps2: 3.0", "max_accel_mps2: 0.05").replace("dv_mps: 0.1", "dv_mps: 1.0").encode(),
        ),
        ("no-tilt", BASE.replace("max_tilt_deg: 35.0", "max_tilt_deg: 0.000001").encode()),
        ("gale", BASE.replace("wind_speed_mps: 0.0", "wind_speed_mps: 40.0").encode()),
        ("feather", BASE.replace("mass_kg: 3.4", "mass_kg: 0.0000001").encode()),
    ]


def generated_cases() -> list[tuple[str, bytes]]:
    """Every generated file, deterministically from :data:`SEED`: (label, bytes)."""
    rng = random.Random(SEED)
    lines = BASE.splitlines()
    cases: list[tuple[str, bytes]] = [("base", BASE.encode())]
    cases += [(label, text.encode()) for label, text in _bombs()]
    cases += _specials()
    for _ in range(170):
        label, text = _mutate_value(rng, lines)
        cases.append((label, text.encode()))
    for _ in range(60):
        label, text = _mutate_key(rng, lines)
        cases.append((label, text.encode()))
    for _ in range(60):
        cases.append(_mutate_bytes(rng, BASE.encode()))
    for _ in range(20):  # two mutations at once
        first, text = _mutate_value(rng, lines)
        second, data = _mutate_bytes(rng, text.encode())
        cases.append((f"double-{first}-{second}", data))
    return [(f"{i:03d}-{label}", data) for i, (label, data) in enumerate(cases)]


CASES = generated_cases()


class Meter:
    """Counts the YAML values the loader builds and the bytes it reads, per file."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.nodes = 0
        self.read = 0
        compose = bounded_yaml._BoundedComposer.compose_node
        read_bytes = bounded_yaml._read_bytes

        def counting_compose(loader: Any, parent: Any, index: Any) -> Any:
            self.nodes += 1
            return compose(loader, parent, index)

        def counting_read(path: Path) -> bytes:
            data = read_bytes(path)
            self.read += len(data)
            return data

        monkeypatch.setattr(bounded_yaml._BoundedComposer, "compose_node", counting_compose)
        monkeypatch.setattr(bounded_yaml, "_read_bytes", counting_read)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One directory for all generated files (a tmp_path each would cost more than the checks)."""
    return tmp_path_factory.mktemp("fuzz")


@pytest.fixture
def meter(monkeypatch: pytest.MonkeyPatch) -> Meter:
    return Meter(monkeypatch)


#: Files whose memory is always traced (tracing costs 5x, so of the rest one in four is).
_RISKY = ("bomb", "anchor", "deep", "many-values", "over-cap", "at-cap", "long-", "top-level-number", "random")


def _peak_bytes(label: str, run: Callable[[], str]) -> tuple[str, int | None]:
    """``run()``'s result and the most memory it held at once (None when not traced)."""
    if not (any(word in label for word in _RISKY) or int(label[:3]) % 4 == 0):
        return run(), None
    tracemalloc.start()
    try:
        result = run()
        return result, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def outcome(path: Path) -> str:
    """``ok``, ``refused`` (load_config), ``invalid`` (validate_config) or ``cannot-start``.

    Any other exception escapes and fails the test.
    """
    try:
        cfg = load_config(path)
    except ConfigError as exc:
        _check_message(exc, path)
        return "refused"
    assert isinstance(cfg, Config)
    try:
        validate_config(cfg)
    except ConfigError as exc:
        _check_message(exc, None)
        return "invalid"
    except PlanInfeasible as exc:  # the airframe cannot leave rest: plan has always exited 1 for it
        assert str(exc).startswith("airframe.max_accel_mps2: no journey can start"), exc
        return "cannot-start"
    return "ok"


def _check_message(exc: ConfigError, path: Path | None) -> None:
    text = str(exc)
    assert "\n" not in text and "\r" not in text
    assert exc.source == (str(path) if path is not None else None)
    assert len(exc.path) <= 80 and len(exc.problem) <= 400, text  # no 4000-character value quoted


def test_enough_cases_of_every_kind() -> None:
    assert len(CASES) >= 300
    assert len({label for label, _ in CASES}) == len(CASES)
    kinds = {label.split("-", 2)[1] for label, _ in CASES}
    assert {"bomb", "value", "key", "bytes", "deep", "empty", "over", "random"} <= kinds


#: the unit tier runs the written cases (the base, the bombs, the specials) and every 6th random
#: mutation (each kind among them); the fuzz tier the rest of the sweep
WRITTEN = 1 + len(_bombs()) + len(_specials())
SWEEP = [
    pytest.param(label, data, id=label, marks=() if k < WRITTEN or k % 6 == 0 else pytest.mark.fuzz)
    for k, (label, data) in enumerate(CASES)
]


@pytest.mark.parametrize(("label", "data"), SWEEP)
def test_generated_file_loads_or_is_a_config_error(label: str, data: bytes, scratch: Path, meter: Meter) -> None:
    path = scratch / "rtdpd.yaml"
    path.write_bytes(data)
    result, peak = _peak_bytes(label, lambda: outcome(path))
    assert meter.read <= MAX_FILE_BYTES
    assert meter.nodes <= MAX_NODES + 1  # the loader stops at the first value over the limit
    assert peak is None or peak <= MAX_PEAK_BYTES, f"{label}: {peak} bytes"
    if label.split("-", 1)[1] in {"base", "at-cap", "empty", "comment-only", "nested-ok", "bytes-bom", "bytes-crlf"}:
        assert result == "ok"
    if any(word in label for word in ("bomb", "anchor", "deep-flow", "deep-block", "over-cap", "many-values")):
        assert result == "refused"


def test_known_outcomes(tmp_path: Path) -> None:
    """A few generated files whose fate is known, so the generator keeps testing what it should."""
    by_label = {label.split("-", 1)[1]: data for label, data in CASES}
    expected = {
        "unsafe-obl": "refused",  # a value check: load_config refuses it
        "norm-half": "refused",  # the normaliser pair, now a config check
        "no-tilt": "invalid",  # only building the planner's tables shows these
        "gale": "invalid",
        "feather": "invalid",
        "weak-airframe": "cannot-start",
        "utf8-surrogate": "refused",
        "two-documents": "refused",
        "bomb-in-default": "refused",
    }
    path = tmp_path / "rtdpd.yaml"
    for label, want in expected.items():
        path.write_bytes(by_label[label])
        assert outcome(path) == want, label


# --------------------------------------------------------------------------- special files


def _special_paths(tmp_path: Path) -> dict[str, Path]:
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)  # opening it for reading would wait for a writer forever
    dangling = tmp_path / "dangling.yaml"
    dangling.symlink_to(tmp_path / "gone.yaml")
    return {"fifo": fifo, "device": Path("/dev/zero"), "directory": tmp_path, "dangling": dangling}


def test_special_files_in_process(tmp_path: Path, meter: Meter) -> None:
    expected = {
        "fifo": "is a FIFO (named pipe), not a regular file",
        "device": "is a character device, not a regular file",
        "directory": "is a directory, not a regular file",
        "dangling": "cannot read: No such file or directory",
    }
    for name, path in _special_paths(tmp_path).items():
        with pytest.raises(ConfigError) as err:
            load_config(path)
        assert (err.value.path, err.value.problem) == ("(file)", expected[name])
    assert meter.read == 0 and meter.nodes == 0


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads any file")
def test_unreadable_file_in_process(tmp_path: Path) -> None:
    path = tmp_path / "secret.yaml"
    path.write_bytes(BASE.encode())
    path.chmod(0)
    with pytest.raises(ConfigError, match="cannot read: Permission denied"):
        load_config(path)


# --------------------------------------------------------------------------- the real CLI


def _loopback(data: bytes, tmp_path: Path, port: int) -> bytes:
    """The file with the shipped link and service paths moved to loopback and tmp_path."""
    return (
        data.replace(b"udpin://0.0.0.0:14540", f"udpin://127.0.0.1:{port}".encode())
        .replace(b"/run/rtdpd/rtdpd.sock", str(tmp_path / "rtdpd.sock").encode())
        .replace(b"/var/lib/rtdpd/flights", str(tmp_path / "flights").encode())
    )


#: Generated files sent through the real CLI: refused while parsing, while reading values, by
#: the shared validation, and at the byte level.
CLI_LABELS = ("bomb-lists", "top-level-number", "unsafe-obl", "no-tilt", "bytes-utf16", "deep-flow")


def _run_all(commands: list[list[str]]) -> list[subprocess.CompletedProcess[str]]:
    """Run the CLI commands side by side as processes; a hang fails the test through the timeout."""
    env = {**os.environ, "PYTHONWARNINGS": "default"}
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "rtdpd", *cmd], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
        )
        for cmd in commands
    ]
    done = []
    try:
        for cmd, proc in zip(commands, procs, strict=True):
            out, err = proc.communicate(timeout=120)
            done.append(subprocess.CompletedProcess(cmd, proc.returncode, out, err))
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return done


class _Live(BaseException):
    """serve got past every check of its configuration (not an Exception: main lets it through)."""


def _run_in_process(
    commands: list[list[str]], capsys: pytest.CaptureFixture[str]
) -> list[subprocess.CompletedProcess[str]]:
    """Each command through ``rtdpd.cli.main`` in this process, every warning recorded (a warning
    is a second line on a real run's stderr)."""
    done = []
    for cmd in commands:
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("default")
            code = main(cmd)
        out, err = capsys.readouterr()
        err += "".join(f"{w.category.__name__}: {w.message}\n" for w in seen)
        done.append(subprocess.CompletedProcess(cmd, code, out, err))
    return done


def test_real_cli_refuses_bad_files_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every file through the CLI's ``main`` in-process; one refused ``serve`` and the good
    ``plan`` also as real processes (the entry point, its streams and exit status)."""
    import rtdpd.service.serve

    async def live(*_a: object, **_k: object) -> None:
        raise _Live

    monkeypatch.setattr(rtdpd.service.serve, "serve", live)  # a refused file never gets here
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    by_label = {label.split("-", 1)[1]: data for label, data in CASES}
    port = free_udp_port()
    commands: list[list[str]] = []
    for i, label in enumerate(CLI_LABELS):
        data = _loopback(by_label[label], tmp_path, port)
        path = tmp_path / f"bad-{i}.yaml"
        path.write_bytes(data)
        assert outcome(path) in {"refused", "invalid"}, label
        if b"link:" in data and not label.startswith("bytes-"):
            assert f"udpin://127.0.0.1:{port}".encode() in data  # serve could only ever talk on loopback
        commands.append(["plan", "--config", str(path), "--distance", "20"])
        commands.append(["serve", "--config", str(path)])
    (tmp_path / "special").mkdir()
    specials = _special_paths(tmp_path / "special")
    commands.append(["serve", "--config", str(specials["fifo"])])
    commands.append(["plan", "--config", str(specials["fifo"]), "--distance", "20"])
    commands.append(["serve", "--config", str(specials["device"])])
    commands.append(["plan", "--config", str(specials["directory"]), "--distance", "20"])
    good = tmp_path / "good.yaml"
    good.write_bytes(_loopback(BASE.encode(), tmp_path, port))
    commands.append(["plan", "--config", str(good), "--distance", "20"])

    results = _run_in_process(commands, capsys)
    real = _run_all([commands[1], commands[-1]])  # serve of the first bad file; the good plan
    assert [(r.returncode, r.stdout, r.stderr) for r in real] == [
        (r.returncode, r.stdout, r.stderr) for r in (results[1], results[-1])
    ]
    *bad, control = results
    assert control.returncode == 0 and control.stderr == "", control.stderr
    for run in bad:
        assert run.returncode == 2, (run.args, run.stderr)
        assert run.stderr.count("\n") == 1 and "Traceback" not in run.stderr, run.stderr
        assert run.stderr.startswith(f"rtdpd: config error: {run.args[2]}: "), run.stderr
        assert run.stdout == ""
    # serve stopped before its control socket, let alone the autopilot link
    assert not (tmp_path / "rtdpd.sock").exists()
    plan_lines = [r.stderr for r in bad if r.args[0] == "plan"]
    serve_lines = [r.stderr for r in bad if r.args[0] == "serve"]
    assert plan_lines[: len(CLI_LABELS)] == serve_lines[: len(CLI_LABELS)]  # the same verdict, word for word
