# ruff: noqa: E501  (tables of hostile contents, one per line)
"""Hostile files for every reader of a user's file: ``rtdpd calibrate``, ``rtdpd plot`` and
``plot --ulog``, and hostile outputs for ``plot -o`` / ``calibrate -o|--plot``.

:func:`make_cases` writes the files under a directory (fixed seed) and returns one
:class:`Case` per CLI invocation: special files (FIFO, devices, a directory, a socket,
dangling and looping links, a 200 MB sparse file), encodings (binary, UTF-16/32, stray
bytes, NUL), long lines and fields, broken headers and rows, odd numbers, truncations and
byte flips of a good log and of a good ULog, hostile summaries beside a log, and outputs
that cannot be written. ``tests/test_files_fuzz.py`` runs them in-process,
``tools/fuzz_files.py`` as subprocesses measuring time and memory.
"""

from __future__ import annotations

import json
import math
import os
import random
import socket
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

SEED = 20261219


@dataclass(frozen=True)
class Case:
    """One CLI run: ``argv`` for ``rtdpd``; ``exit`` the codes allowed (2: refused as a usage
    error; 0/1 where the content may be a usable, or merely an unusable, flight); ``absent``
    a path that must not exist afterwards (an output refused before any work)."""

    name: str
    argv: tuple[str, ...]
    exit: tuple[int, ...] = (0, 1, 2)
    absent: str | None = None
    names: str | None = None  # a text the one-line refusal must contain (the file's name)
    reports: str | None = None  # a text the output of a success must contain (the real path written)


@dataclass
class Outcome:
    code: int | None
    out: str
    err: str
    crash: str | None  # a traceback: an exception that escaped main


def problems(case: Case, o: Outcome) -> list[str]:
    """What is wrong with one case's outcome (empty: it holds)."""
    if o.crash is not None:
        return [f"traceback: {o.crash.strip().splitlines()[-1]}"]
    bad = []
    if o.code not in case.exit:
        bad.append(f"exit {o.code}, expected one of {case.exit}: {o.err.strip()[:200]}")
    if "Traceback" in o.err:
        bad.append("a traceback on stderr")
    if o.code:
        lines = [ln for ln in o.err.splitlines() if ln.strip()]
        if len(lines) != 1:
            bad.append(f"{len(lines)} lines on stderr, expected one: {o.err[:300]!r}")
        if case.names and case.names not in o.err:
            bad.append(f"the refusal does not name {case.names!r}: {o.err.strip()[:200]}")
    elif case.reports and case.reports not in o.out:
        bad.append(f"the output does not report {case.reports!r}: {o.out.strip()[-200:]}")
    if case.absent and Path(case.absent).exists():
        bad.append(f"{case.absent} was written")
    return bad


def hostile_paths(cases: list[Case]) -> set[str]:
    """The files (and output paths) the cases are about: every input, and the outputs that are
    refused (a good output's own name is not a hostile file)."""
    out: set[str] = set()
    for c in cases:
        args = list(c.argv)
        for i, a in enumerate(args[1:], start=1):
            if args[i - 1] in ("-o", "--plot"):
                if c.exit == (2,):
                    out.add(a)
            elif not a.startswith("-") and not a.endswith("/good.csv"):
                out.add(a)
    return out


# --------------------------------------------------------------------------- good bases


def good_rows(rng: random.Random, seconds: float = 30.0) -> list[dict[str, Any]]:
    """A transport north at 10 Hz with a measured current (calibrate can use it)."""
    from rtdpd.io.flightlog import utc_iso  # imported where used: tools/fuzz_files.py stays small

    rows: list[dict[str, Any]] = [{"t_s": 0.0, "phase": "takeoff", "event": "takeoff: accepted: λ 0.7, goal 60 N 0 E"}]
    t, n, energy = 0.0, 0.0, 0.0
    for k in range(int(seconds * 10)):
        t += 0.1
        v = 6.0 * math.sin(math.pi * k / (seconds * 10)) + 0.5 * math.sin(k / 7.0) + 1.0
        n += 0.1 * v
        power = 400.0 + 4.0 * v * v + 20.0 * rng.random()
        energy += 0.1 * power
        rows.append(
            {
                "t_s": t, "phase": "transport" if k < seconds * 9 else "final horizon", "north_m": n, "east_m": 0.0,
                "down_m": -10.0, "v_north_mps": v, "v_east_mps": 0.0, "v_down_mps": 0.0, "sp_north_mps": v,
                "voltage_v": 16.0, "current_a": power / 16.0, "power_w": power, "energy_j": energy,
                "predicted_power_w": 410.0 + 4.0 * v * v, "predicted_energy_j": energy, "lambda": 0.7,
                "event": "replan" if k % 10 == 0 else None, "utc": utc_iso(1.8e9 + t), "autopilot_time_s": 100.0 + t,
                "leg": "outbound",
            }
        )  # fmt: skip
    return rows


def write_good_log(directory: Path, name: str, rows: list[dict[str, Any]]) -> Path:
    from rtdpd.io.flightlog import FlightLog

    log = FlightLog(directory, name)
    for r in rows:
        log.write(r)
    log.close()
    return log.path


def _msg(kind: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def good_ulog(n: int = 60) -> bytes:
    """A minimal ULog (version 1): header, flag bits, formats, subscriptions, data."""
    out = b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0)
    out += _msg("B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
    out += _msg("F", b"battery_status:uint64_t timestamp;float voltage_v;float current_a;")
    out += _msg("F", b"vehicle_local_position:uint64_t timestamp;float vx;float vy;")
    out += _msg("F", b"vehicle_gps_position:uint64_t timestamp;uint64_t time_utc_usec;")
    out += _msg("A", struct.pack("<BH", 0, 0) + b"battery_status")
    out += _msg("A", struct.pack("<BH", 0, 1) + b"vehicle_local_position")
    out += _msg("A", struct.pack("<BH", 0, 2) + b"vehicle_gps_position")
    for k in range(n):
        us = int((100.0 + 0.5 * k) * 1e6)
        out += _msg("D", struct.pack("<HQff", 0, us, 15.0, 40.0))
        out += _msg("D", struct.pack("<HQff", 1, us, 3.0, 4.0))
        out += _msg("D", struct.pack("<HQQ", 2, us, us + 1_800_000_000_000_000))
    return out


# --------------------------------------------------------------------------- hostile text


def _flip(rng: random.Random, data: bytes, n: int) -> bytes:
    b = bytearray(data)
    for _ in range(n):
        b[rng.randrange(len(b))] = rng.randrange(256)
    return bytes(b)


_ODD_CELLS = [
    "nan", "inf", "-inf", "1e308", "-1e308", "1e-320", "1" * 400, "0x10", " 1 ", "1_000", "١٢٣", "½", "--1",
    "1e99999", "true", "None", '"', '""', "'", "\\", "λ", "\u202e", "\x7f", "-0", "9" * 20, "=1+1", "1,5",
]  # fmt: skip


def _texts(rng: random.Random, good: str, heavy: float = 1.0) -> dict[str, bytes]:
    """Hostile contents for a flight-log reader, by name."""
    from rtdpd.io.flightlog import COLUMNS

    lines = good.splitlines(keepends=True)
    header, body = lines[0], lines[1:]
    u = good.encode("utf-8")
    out: dict[str, bytes] = {
        "empty": b"",
        "newline-only": b"\n",
        "blank-lines": b"\n" * 1000,
        "header-only": header.encode(),
        "header-no-newline": header.rstrip("\n").encode(),
        "utf16-le-bom": good[:3000].encode("utf-16"),
        "utf16-be-bom": b"\xfe\xff" + good[:3000].encode("utf-16-be"),
        "utf16-le-no-bom": good[:3000].encode("utf-16-le"),
        "utf32": good[:3000].encode("utf-32"),
        "utf8-bom": b"\xef\xbb\xbf" + u,
        "latin1-event": good.replace("λ", "\xe4").encode("latin-1", "replace"),
        "ten-mb-line": b"a" * (10 * 1024 * 1024),
        "ten-mb-third-line": header.encode() + body[0].encode() + b"1," * (5 * 1024 * 1024) + b"\n",
        "line-just-over-limit": header.encode() + b"1" * (16 * 1024 + 1) + b"\n",
        "quoted-field-200k": header.encode() + b'1,"' + b"x\n" * 100_000 + b'"\n',
        "quote-never-closed": header.encode() + b''.join(x.encode() for x in body[:5]) + b'1,"transport' + u[-5000:],
        "cr-only": good.replace("\n", "\r").encode(),
        "crlf": good.replace("\n", "\r\n").encode(),
        "header-truncated": (",".join(COLUMNS[:3]) + "\n" + "".join(",".join(x.split(",")[:3]) + "\n" for x in body)).encode(),
        "header-extra-columns": (header.rstrip("\n") + ",zz,yy\n" + "".join(x.rstrip("\n") + ",1,2\n" for x in body)).encode(),
        "header-duplicate": (header.rstrip("\n") + ",leg\n" + "".join(x.rstrip("\n") + ",x\n" for x in body)).encode(),
        "header-reordered": (",".join(reversed(COLUMNS)) + "\n" + "".join(body)).encode(),
        "header-upper": (header.upper() + "".join(body)).encode(),
        "header-twice": (header + "".join(body[:50]) + header + "".join(body[50:])).encode(),
        "short-row-middle": (header + "".join(body[:40]) + "1,transport\n" + "".join(body[40:])).encode(),
        "short-row-last": (header + "".join(body) + "1,transport").encode(),
        "long-row-middle": (header + "".join(body[:40]) + body[40].rstrip("\n") + ",9,9,9\n" + "".join(body[41:])).encode(),
        "only-commas": (header + ("," * (len(COLUMNS) - 1) + "\n") * 500).encode(),
        "t-decreasing": (header + "".join(reversed(body))).encode(),
        "t-constant": (header + "".join("5" + x[x.index(","):] for x in body)).encode(),
        "t-nan": (header + "".join("nan" + x[x.index(","):] for x in body)).encode(),
        "t-huge": (header + "".join("1e300" + x[x.index(","):] for x in body)).encode(),
        "one-row": (header + body[0]).encode(),
        "two-rows": (header + "".join(body[100:102])).encode(),
        "nul-in-header": u.replace(b"phase", b"ph\x00ase", 1),
        "binary-after-header": header.encode() + rng.randbytes(20_000),
        "elf-like": b"\x7fELF\x02\x01\x01" + rng.randbytes(5000),
        "png-like": b"\x89PNG\r\n\x1a\n" + rng.randbytes(5000),
        "json-not-csv": json.dumps({"t_s": [1, 2, 3]}).encode(),
        "huge-exponents": (header + "".join(_replace_cells(rng, x, ["1e308", "-1e308"], 1.0) for x in body)).encode(),
        "positions-extreme": (header + "".join(_set_cells(x, {2: "1e300", 3: "-1e300"}) for x in body)).encode(),
        "all-nan": (header + "".join(_replace_cells(rng, x, ["nan"], 1.0) for x in body)).encode(),
        "all-inf": (header + "".join(_replace_cells(rng, x, ["inf", "-inf"], 1.0) for x in body)).encode(),
    }  # fmt: skip
    for k in range(20 + round(20 * (1 - heavy))):
        out[f"binary-{k}"] = rng.randbytes(rng.choice((1, 17, 4096, 65_536, 300_000)))
    for k in range(30 + round(30 * (1 - heavy))):
        at = rng.randrange(len(u))
        out[f"stray-byte-{k}"] = u[:at] + bytes([rng.choice((0x80, 0xC3, 0xFF, 0xFE, 0xED))]) + u[at:]
        out[f"nul-{k}"] = u[:at] + b"\x00" + u[at:]
    for k in range(_n(12, heavy)):
        out[f"truncated-{k}"] = u[: rng.randrange(1, len(u))]
    for k in range(_n(15, heavy)):
        out[f"byte-flips-{k}"] = _flip(rng, u, rng.choice((1, 3, 30, 300)))
    for k in range(_n(8, heavy)):
        kept = [x for x in body if rng.random() > 0.3]
        rng.shuffle(kept) if k % 2 else None
        out[f"lines-shuffled-{k}"] = (header + "".join(kept)).encode()
    for k in range(_n(40, heavy)):
        share = rng.choice((0.01, 0.1, 0.5))
        out[f"odd-cells-{k}"] = (header + "".join(_replace_cells(rng, x, _ODD_CELLS, share) for x in body)).encode()
    return out


def _n(count: int, heavy: float) -> int:
    """How many of a family whose files mostly parse (and so are fitted or plotted)."""
    return max(2, round(count * heavy))


def _replace_cells(rng: random.Random, line: str, cells: list[str], share: float) -> str:
    parts = line.rstrip("\n").split(",")
    return ",".join(rng.choice(cells) if rng.random() < share else p for p in parts) + "\n"


def _set_cells(line: str, cells: dict[int, str]) -> str:
    parts = line.rstrip("\n").split(",")
    return ",".join(cells.get(i, p) for i, p in enumerate(parts)) + "\n"


def _ulogs(rng: random.Random, heavy: float = 1.0) -> dict[str, bytes]:
    """Hostile contents for the ULog reader."""
    good = good_ulog()
    header = good[:16]
    out: dict[str, bytes] = {
        "ulog-header-only": header,
        "ulog-short-header": good[:9],
        "ulog-bad-magic": b"ULog\x00\x00\x00\x01" + good[8:],
        "ulog-version-255": good[:7] + b"\xff" + good[8:],
        "ulog-huge-array": header + _msg("B", bytes(40)) + _msg("F", b"battery_status:uint64_t timestamp;float[999999999] current_a;")
        + _msg("A", struct.pack("<BH", 0, 0) + b"battery_status") + _msg("D", struct.pack("<HQ", 0, 1) + bytes(16)),
        "ulog-recursive-format": header + _msg("B", bytes(40)) + _msg("F", b"a:b x;") + _msg("F", b"b:a y;")
        + _msg("A", struct.pack("<BH", 0, 0) + b"a") + _msg("D", struct.pack("<HQ", 0, 1)),
        "ulog-unknown-type": header + _msg("B", bytes(40)) + _msg("F", b"battery_status:uint64_t timestamp;quux current_a;"),
        "ulog-no-formats": header + _msg("B", bytes(40)) + _msg("A", struct.pack("<BH", 0, 0) + b"battery_status"),
        "ulog-bogus-appended": header + _msg("B", bytes(16) + struct.pack("<3Q", 2**63, 2**62, 99)) + good[16 + 43:],
        "ulog-max-messages": header + _msg("B", bytes(40)) + b"".join(_msg("I", bytes(65_000)) for _ in range(40)),
        "ulog-undefined-subscription": header + _msg("B", bytes(40)) + _msg("A", struct.pack("<BH", 0, 7) + b"nope")
        + _msg("D", struct.pack("<HQ", 7, 1)),
        "ulog-data-unknown-id": good + _msg("D", struct.pack("<HQ", 999, 1)),
        "ulog-no-current": good.replace(struct.pack("<ff", 15.0, 40.0), struct.pack("<ff", 15.0, -1.0)),
        "ulog-nan-values": good.replace(struct.pack("<ff", 3.0, 4.0), struct.pack("<ff", math.nan, math.inf)),
        "ulog-other-topics": header + _msg("B", bytes(40)) + _msg("F", b"x:uint64_t timestamp;")
        + _msg("A", struct.pack("<BH", 0, 0) + b"x") + _msg("D", struct.pack("<HQ", 0, 1)),
        "ulog-garbage-body": header + rng.randbytes(200_000),
        "ulog-zero-body": header + bytes(200_000),
        "ulog-ff-body": header + b"\xff" * 200_000,
        "ulog-bad-string": header + _msg("B", bytes(40)) + _msg("F", b"battery_status\xff\xfe:uint64_t timestamp;")
        + _msg("I", b"\x05char[9]\xff\xfe"),
        "ulog-timestamp-type": header + _msg("B", bytes(40)) + _msg("F", b"battery_status:float timestamp;float current_a;float voltage_v;")
        + _msg("A", struct.pack("<BH", 0, 0) + b"battery_status") + _msg("D", struct.pack("<Hfff", 0, 1.0, 2.0, 3.0)),
    }  # fmt: skip
    for k in range(_n(15, heavy)):
        out[f"ulog-truncated-{k}"] = good[: rng.randrange(1, len(good))]
    for k in range(_n(40, heavy)):
        out[f"ulog-flips-{k}"] = _flip(rng, good, rng.choice((1, 2, 5, 20, 200)))
    return out


# --------------------------------------------------------------------------- special files


def _specials(root: Path) -> dict[str, str]:
    """Paths that are not (readable) regular files."""
    from rtdpd.io.flightlog import COLUMNS, MAX_LOG_BYTES

    out: dict[str, str] = {}
    fifo = root / "fifo.csv"
    os.mkfifo(fifo)
    out["fifo"] = str(fifo)
    for dev in ("/dev/zero", "/dev/null", "/dev/urandom", "/dev/full"):
        if os.path.exists(dev):
            out[f"device-{Path(dev).name}"] = dev
    (root / "adir.csv").mkdir()
    out["directory"] = str(root / "adir.csv")
    sock_path = root / "s.csv"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.bind(str(sock_path))
    sock.close()  # the socket file stays
    out["socket"] = str(sock_path)
    (root / "dangling.csv").symlink_to(root / "nowhere.csv")
    out["dangling-link"] = str(root / "dangling.csv")
    (root / "loop-a.csv").symlink_to(root / "loop-b.csv")
    (root / "loop-b.csv").symlink_to(root / "loop-a.csv")
    out["link-loop"] = str(root / "loop-a.csv")
    out["missing"] = str(root / "missing.csv")
    out["fifo-link"] = str(root / "fifo-link.csv")
    (root / "fifo-link.csv").symlink_to(fifo)
    for name, size in (("sparse-200mb", 200 * 1024 * 1024), ("just-over-cap", MAX_LOG_BYTES + 1)):
        p = root / f"{name}.csv"
        with open(p, "wb") as fh:
            fh.write((",".join(COLUMNS) + "\n").encode())
            fh.truncate(size)  # sparse: no disk used
        out[name] = str(p)
    long_name = root / ("n" * 250 + ".csv")
    long_name.write_text("x")
    out["long-name"] = str(long_name)
    return out


def _summaries(root: Path, good: bytes) -> dict[str, str]:
    """A good log with a hostile summary beside it (calibrate reads it on a released payload)."""
    text = good.decode().replace(",transport,", ",releasing payload,", 40)
    makers: dict[str, Callable[[Path], None]] = {
        "summary-fifo": lambda p: os.mkfifo(p),
        "summary-directory": lambda p: p.mkdir(),
        "summary-binary": lambda p: p.write_bytes(bytes(range(256)) * 10),
        "summary-deep": lambda p: p.write_text("[" * 200_000),
        "summary-huge": lambda p: p.write_text('{"released": true, "x": "' + "a" * 3_000_000 + '"}'),
        "summary-list": lambda p: p.write_text("[1, 2, 3]"),
        "summary-wrong-types": lambda p: p.write_text('{"released": {"a": [1]}, "outcome": 7}'),
        "summary-utf16": lambda p: p.write_bytes('{"released": true}'.encode("utf-16")),
        "summary-dev-link": lambda p: p.symlink_to("/dev/zero"),
    }
    out: dict[str, str] = {}
    for name, make in makers.items():
        csv_path = root / f"{name}.csv"
        csv_path.write_text(text)
        make(csv_path.with_suffix(".json"))
        out[name] = str(csv_path)
    return out


# --------------------------------------------------------------------------- the cases


def make_cases(root: Path, seed: int = SEED, heavy: float = 1.0) -> list[Case]:
    """Write every hostile file under ``root`` and return the CLI runs on them (several hundred).
    ``heavy`` < 1 makes fewer of the mutated logs that still parse (each one fitted or plotted,
    the slow part) and more of the ones refused at once: the suite's quick set, still over 300
    files."""
    rng = random.Random(seed)
    root.mkdir(parents=True, exist_ok=True)
    inputs = root / "in"
    inputs.mkdir()
    outs = root / "out"
    outs.mkdir()
    good = write_good_log(root, "good", good_rows(rng))
    good_text = good.read_text(encoding="utf-8")
    good_ulg = root / "good.ulg"
    good_ulg.write_bytes(good_ulog())
    cases: list[Case] = []

    def reader_cases(name: str, path: str, *, special: bool) -> None:
        refused = (2,) if special else (0, 1, 2)
        shown = Path(path).name[:40]
        cases.append(Case(f"calibrate {name}", ("calibrate", path, "-o", str(outs / f"{name}.yaml")), refused,
                          names=shown))  # fmt: skip
        cases.append(Case(f"plot {name}", ("plot", path, "-o", str(outs / f"{name}.png")), refused, names=shown))
        cases.append(Case(f"ulog {name}", ("plot", "--ulog", path, str(good), "-o", str(outs / f"u-{name}.png")),
                          (2,) if special else (0, 2), names=shown))  # fmt: skip

    for name, path in _specials(inputs).items():
        reader_cases(name, path, special=True)
    for name, data in _texts(rng, good_text, heavy).items():
        p = inputs / f"{name}.csv"
        p.write_bytes(data)
        reader_cases(name, str(p), special=False)
    for name, path in _summaries(inputs, good.read_bytes()).items():
        cases.append(Case(f"calibrate {name}", ("calibrate", path, "-o", str(outs / f"{name}.yaml"))))
    for name, data in _ulogs(rng, heavy).items():
        p = inputs / f"{name}.ulg"
        p.write_bytes(data)
        cases.append(Case(f"ulog {name}", ("plot", "--ulog", str(p), str(good), "-o", str(outs / f"{name}.png")),
                          (0, 2), names=p.name))  # fmt: skip
    cases += _output_cases(root, outs, good, inputs)
    return cases


def _output_cases(root: Path, outs: Path, good: Path, inputs: Path) -> list[Case]:
    ro = root / "read-only"
    ro.mkdir()
    os.chmod(ro, 0o555)
    fifo_png = root / "fifo.png"
    os.mkfifo(fifo_png)
    os.mkfifo(root / "fifo.yaml")
    (root / "adir.png").mkdir()
    (root / "adir.yaml").mkdir()
    targets = {
        "txt": str(outs / "x.txt"),
        "no-suffix": str(outs / "x"),
        "dev-full": "/dev/full",
        "dev-null": "/dev/null",
        "directory": str(outs),
        "directory-slash": str(outs) + "/",
        "directory-png": str(root / "adir.png"),
        "fifo-png": str(fifo_png),
        "missing-dir": str(root / "no" / "such" / "x.png"),
        "dot": ".",
        "csv-over-input": str(good),
        "empty": "",
    }
    if not os.path.exists("/dev/full.png"):
        targets["dev-full-png"] = "/dev/full.png"
    if os.geteuid() != 0:
        targets["read-only-dir"] = str(ro / "x.png")
    cases: list[Case] = []
    for name, target in targets.items():
        absent = target if name in ("txt", "no-suffix", "missing-dir", "dev-full-png") else None
        cases.append(Case(f"plot -o {name}", ("plot", str(good), "-o", target), (2,), absent))
        yaml_target = target.replace(".png", ".yaml") if target.endswith(".png") else target
        cases.append(Case(f"calibrate -o {name}", ("calibrate", str(good), "-o", yaml_target), (2,),
                          yaml_target if absent else None))  # fmt: skip
        if not target:
            continue  # --plot "" is no plot
        cases.append(Case(f"calibrate --plot {name}",
                          ("calibrate", str(good), "-o", str(outs / f"p-{name}.yaml"), "--plot", target), (2,),
                          absent))  # fmt: skip
    link = outs / "link.png"
    link.symlink_to(outs / "real-target.png")
    cases.append(Case("plot -o symlink", ("plot", str(good), "-o", str(link)), (0,), reports="real-target.png"))
    cases.append(Case("plot good", ("plot", str(good), "-o", str(outs / "good.png")), (0,), reports="good.png"))
    cases.append(Case("plot good pdf", ("plot", str(good), "-o", str(outs / "good.pdf")), (0,), reports="good.pdf"))
    # --force: the good log's power is made up (not a model's), so calibrate's checks refuse the fit;
    # this case is about the overlay's path being written and reported.
    cases.append(Case("calibrate good", ("calibrate", str(good), "-o", str(outs / "good.yaml"), "--force"), (0,),
                      reports="good.yaml"))  # fmt: skip
    return cases
