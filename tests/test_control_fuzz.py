"""Generated hostile requests over the real control socket to a real, unstarted Daemon.

A fixed seed, so a failure is reproducible: random JSON at random fields, wrong types, huge
numbers, NaN/Infinity, deep nesting, duplicate keys, truncated JSON, random bytes, oversized
and empty lines, and commands that look valid with bad values. After every one: exactly one
reply line that is a JSON object with ``ok`` true or false, then a ``status`` that is answered.
At the end nothing was logged as an internal error and the daemon is as it was.
"""

from __future__ import annotations

import asyncio
import json
import logging
import random
from pathlib import Path
from typing import Any

import pytest

from rtdpd.config import Config, replace_in
from rtdpd.service.control import MAX_REQUEST_BYTES, ControlServer
from rtdpd.service.daemon import Daemon

SEED = 20240611
REQUESTS = 1000
GUARD_S = 20.0  # only so that a regression fails instead of hanging
CMDS = ["mission.start", "mission.goal", "mission.lambda", "mission.abort", "status", "gripper"]
FIELDS = ["cmd", "lambda", "goal", "goal_gps", "alt", "takeoff", "release_at_goal", "land", "action"]
OWN_FIELDS = {
    "mission.start": ["lambda", "goal", "goal_gps", "alt", "takeoff", "release_at_goal", "land"],
    "mission.goal": ["goal", "goal_gps"],
    "mission.lambda": ["lambda"],
    "mission.abort": [],
    "status": [],
    "gripper": ["action"],
}


class Raw:
    """A token written into the JSON text as it is (NaN, 1e999, a 400-digit number)."""

    def __init__(self, text: str) -> None:
        self.text = text


def emit(v: Any) -> str:
    if isinstance(v, Raw):
        return v.text
    if isinstance(v, list):
        return "[" + ", ".join(emit(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)}: {emit(x)}" for k, x in v.items()) + "}"
    if isinstance(v, tuple):  # duplicate keys: a list of pairs
        return "{" + ", ".join(f"{json.dumps(k)}: {emit(x)}" for k, x in v) + "}"
    return json.dumps(v)


class Gen:
    def __init__(self, seed: int) -> None:
        self.r = random.Random(seed)

    def number(self) -> Any:
        r = self.r
        return r.choice(
            [
                lambda: r.randint(-5, 5),
                lambda: r.uniform(-2.0, 2.0),
                lambda: r.uniform(-1e6, 1e6),
                lambda: Raw(str(r.randint(1, 9)) + "".join(r.choice("0123456789") for _ in range(r.randint(20, 600)))),
                lambda: Raw(f"{r.randint(1, 9)}e{r.choice(['', '+', '-'])}{r.randint(300, 99999)}"),
                lambda: Raw("0." + "7" * r.randint(15, 500)),
                lambda: Raw(r.choice(["NaN", "Infinity", "-Infinity"])),
                lambda: Raw(r.choice(["-0", "1E2", "1.5e-7", "01", "1.", ".5", "+1", "0x10", "1_000"])),
            ]
        )()

    def string(self) -> Any:
        r = self.r
        return r.choice(
            [
                lambda: r.choice(CMDS + FIELDS + ["grab", "release", "status", "wiggle", ""]),
                lambda: "".join(chr(r.randint(0, 0x2FFF)) for _ in range(r.randint(0, 30))),
                lambda: Raw('"\\ud800\\u0000\\n\\"' + "x" * r.randint(0, 50) + '"'),
                lambda: "s" * r.randint(100, 3000),
            ]
        )()

    def value(self, depth: int = 0) -> Any:
        r = self.r
        k = r.random()
        if depth > 4 or k < 0.55:
            return r.choice([None, True, False, self.number(), self.string(), self.number(), self.string()])
        if k < 0.8:
            return [self.value(depth + 1) for _ in range(r.randint(0, 4))]
        return {self.r.choice([*FIELDS, "x", "é", ""]): self.value(depth + 1) for _ in range(r.randint(0, 4))}

    def nested(self) -> str:
        r = self.r
        depth = r.choice([r.randint(10, 20), r.randint(100, 2000), 3000])
        opener, closer = r.choice([("[", "]"), ('{"a": ', "}")])
        body = opener * depth + emit(self.value(3)) + closer * depth * r.randint(0, 1)
        return '{"cmd": "status", "x": ' + body + "}" if r.random() < 0.5 else body

    def command(self) -> str:
        """A request for a real command: right fields with wrong values, or wrong fields."""
        r = self.r
        cmd = r.choice(CMDS)
        req: dict[str, Any] = {"cmd": cmd}
        good = {
            "lambda": lambda: r.choice([r.uniform(0, 1), r.uniform(-3, 3), "0.5", True]),
            "goal": lambda: r.choice([[r.uniform(-500, 500), r.uniform(-500, 500)], [1], [1, 2, 3], "250,0"]),
            "goal_gps": lambda: r.choice([[r.uniform(-100, 100), r.uniform(-200, 200)], [47.3], {"lat": 1}]),
            "alt": lambda: r.choice([r.uniform(-10, 600), 10]),
            "takeoff": lambda: r.choice([True, False, 1, "yes"]),
            "release_at_goal": lambda: r.choice([True, False, None]),
            "land": lambda: r.choice([True, 0]),
            "action": lambda: r.choice(["grab", "release", "status", "wiggle", ["grab"]]),
        }
        own = OWN_FIELDS[cmd] if r.random() < 0.85 else FIELDS[1:]  # mostly the command's own fields
        for field in r.sample(own, r.randint(0, min(4, len(own)))):
            req[field] = good[field]() if r.random() < 0.7 else self.value()
        if cmd == "mission.abort" and len(req) == 1:
            req["now"] = True  # a valid abort would change the daemon's state; a bad one must not
        return emit(req)

    def request(self) -> bytes:
        """One request line; never a valid abort (it would change the daemon's state)."""
        while True:
            raw = self._request()
            try:
                if json.loads(raw) == {"cmd": "mission.abort"}:
                    continue
            except (ValueError, RecursionError):
                pass
            return raw

    def _request(self) -> bytes:
        r = self.r
        kind = r.choices(
            ["value", "object", "command", "nested", "bytes", "long", "truncated", "dupes", "empty"],
            weights=[10, 15, 30, 10, 10, 5, 10, 5, 5],
        )[0]
        if kind == "value":
            text = emit(self.value())
        elif kind == "object":
            text = emit({r.choice([*FIELDS, "zz"]): self.value() for _ in range(r.randint(0, 6))})
        elif kind == "command":
            text = self.command()
        elif kind == "nested":
            text = self.nested()
        elif kind == "bytes":
            raw = bytes(r.randint(0, 255) for _ in range(r.randint(1, 200)))
            return raw.replace(b"\n", b" ") + b"\n"
        elif kind == "long":
            text = '{"cmd": "status", "pad": "' + "p" * r.randint(MAX_REQUEST_BYTES, 3 * MAX_REQUEST_BYTES) + '"}'
        elif kind == "truncated":
            full = self.command()
            text = full[: r.randint(0, len(full))]
        elif kind == "dupes":
            text = emit(tuple((r.choice(["cmd", "lambda"]), r.choice([*CMDS, 0.5])) for _ in range(r.randint(2, 4))))
        else:
            text = r.choice(["", " ", "\t", "\r"])
        raw = text.encode("utf-8", "surrogatepass").replace(b"\n", b" ")
        return raw + b"\n"


def test_generator_is_deterministic_and_never_a_valid_abort() -> None:
    a, b = Gen(SEED), Gen(SEED)
    reqs = [a.request() for _ in range(REQUESTS)]
    assert reqs == [b.request() for _ in range(REQUESTS)]
    for raw in reqs:
        try:
            parsed = json.loads(raw)
        except (ValueError, RecursionError):
            continue
        assert parsed != {"cmd": "mission.abort"}


async def test_fuzzed_requests_each_get_one_reply(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING)
    cfg = replace_in(Config(), "service", socket_path=str(tmp_path / "fuzz.sock"))
    logged: list[tuple[str, dict[str, Any]]] = []
    daemon = Daemon(cfg, log=lambda event, **f: logged.append((event, f)))
    server = ControlServer(daemon, cfg.service.socket_path, log=lambda event, **f: logged.append((event, f)))
    await server.start()
    before = daemon.state
    gen = Gen(SEED)
    errors: set[str] = set()
    oks = 0
    try:
        reader = writer = None
        for i in range(REQUESTS):
            if i % 64 == 0:  # a fresh connection now and then, and many requests on each
                if writer is not None:
                    writer.close()
                reader, writer = await asyncio.open_unix_connection(str(cfg.service.socket_path), limit=1 << 20)
            assert reader is not None and writer is not None
            raw = gen.request()
            writer.write(raw)
            await writer.drain()
            line = await asyncio.wait_for(reader.readline(), GUARD_S)
            assert line.endswith(b"\n"), (i, raw[:80], line)
            reply = json.loads(line)
            assert isinstance(reply, dict) and reply["ok"] in (True, False), (i, raw[:80], reply)
            if reply["ok"]:
                oks += 1
            else:
                assert isinstance(reply["error"], str) and 0 < len(reply["error"]) < 400, reply
                errors.add(reply["error"])
            # Exactly one reply: the next line is the answer to this status, not a leftover.
            writer.write(b'{"cmd": "status"}\n')
            status = json.loads(await asyncio.wait_for(reader.readline(), GUARD_S))
            assert status["ok"] is True and "status" in status, (i, raw[:80], status)
        assert writer is not None
        writer.close()
    finally:
        await server.close()
    assert not [e for e in logged if e[0] == "control.internal_error"], logged
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert daemon.state is before and daemon.mission is None
    # The generator reached every kind of refusal (so the test is not fuzzing one path).
    text = "\n".join(errors)
    for fragment in (
        "not JSON",
        "not UTF-8",
        "nested deeper",
        "digits",
        "out of range",
        "too long",
        "'cmd' must be a string",
        "'cmd' is required",
        "unknown cmd",
        "unknown field(s)",
        "given twice",
        "longer than 4096 bytes",
        "request is empty",
        "must be a JSON object",
        "must be a finite number",
        "must be within",
        "must be true or false",
        "'action' must be",
    ):
        assert fragment in text, fragment
    assert oks > 0 and len(errors) > 100
