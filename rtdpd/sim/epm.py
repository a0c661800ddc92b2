"""The EPM's Arduino on a pseudo-terminal: the serial gripper's far end, for tests and the test vehicle.

It speaks the line protocol :class:`rtdpd.io.gripper.SerialGripper` expects (the commands and
reply prefixes of a :class:`GripperConfig`): ``STATUS`` → ``OK GRABBED`` / ``OK RELEASED``,
``GRAB`` → ``OK GRABBED``, ``RELEASE`` → ``OK RELEASED``, anything else ``ERR unknown command``.
The port appears at a stable symlink (as udev's /dev/ttyACM0), so the daemon opens it by name.
``on_release`` hears a release, so the test vehicle can drop the payload's mass and drag when the
magnet lets go, and ``on_grab`` a grab (on the ground it carries the payload again);
``refuse(reason)`` makes the next commands answer ``ERR reason`` (a stuck magnet).
"""

from __future__ import annotations

import collections
import contextlib
import os
import threading
import tty
from collections.abc import Callable
from pathlib import Path

from rtdpd.config import GripperConfig
from rtdpd.errors import InvalidArgument


class SimulatedEpm:
    """An EPM holding (``held``) or not, answering on a pty at ``path``; :meth:`close` unplugs it."""

    def __init__(
        self,
        path: str | Path,
        cfg: GripperConfig | None = None,
        *,
        held: bool = True,
        on_release: Callable[[], None] | None = None,
        on_grab: Callable[[], object] | None = None,
    ) -> None:
        self.path = Path(path)
        self.cfg = cfg if cfg is not None else GripperConfig()
        try:
            if self.path.exists() and not self.path.is_symlink():
                raise InvalidArgument(f"{self.path} exists and is not a symlink: choose a free name for the EPM's port")
        except OSError as exc:  # a name too long, a directory that cannot be searched
            raise InvalidArgument(f"cannot open a pseudo-terminal at {self.path}: {exc.strerror or exc}") from exc
        self.held = held
        self.on_release = on_release
        self.on_grab = on_grab  # e.g. the test vehicle's attach_payload: a grab on the ground carries it again
        self.lines: list[str] = []  # every command line received, in order
        self._refusals: collections.deque[str] = collections.deque()
        self._master, self._slave = os.openpty()
        try:
            tty.setraw(self._slave)
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
            self.path.symlink_to(os.ttyname(self._slave))
        except OSError as exc:  # e.g. its directory does not exist
            os.close(self._master)
            os.close(self._slave)
            raise InvalidArgument(f"cannot open a pseudo-terminal at {self.path}: {exc.strerror or exc}") from exc
        self._thread = threading.Thread(target=self._serve, name="rtdpd-sim-epm", daemon=True)
        self._thread.start()

    def refuse(self, reason: str = "coil open", times: int = 1) -> None:
        """The next ``times`` commands answer ``ERR reason`` and change nothing."""
        self._refusals.extend([reason] * times)

    def answer(self, line: str) -> str | None:
        """The reply line (with its newline) to one command line; None sends nothing."""
        cfg = self.cfg
        word = line.strip()
        if word not in {c.strip() for c in (cfg.grab_command, cfg.release_command, cfg.status_command)}:
            return f"{cfg.error_prefix} unknown command\n"
        if self._refusals:
            return f"{cfg.error_prefix} {self._refusals.popleft()}\n"
        if word == cfg.grab_command.strip():
            self.held = True
            if self.on_grab is not None:
                self.on_grab()
        elif word == cfg.release_command.strip():
            was, self.held = self.held, False
            if was and self.on_release is not None:
                self.on_release()
        return f"{cfg.ok_prefix} {'GRABBED' if self.held else 'RELEASED'}\n"

    def _serve(self) -> None:
        buf = b""
        while True:
            try:
                chunk = os.read(self._master, 256)
            except OSError:
                return
            if not chunk:
                return
            buf += chunk
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                line = raw.decode(errors="replace").strip()
                self.lines.append(line)
                reply = self.answer(line)
                if reply is None:  # a device that says nothing (only scripted far ends do)
                    continue
                try:
                    os.write(self._master, reply.encode())
                except OSError:  # unplugged meanwhile
                    return

    def close(self) -> None:
        """Unplug: the pty closes and its name goes away."""
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()

    def __enter__(self) -> SimulatedEpm:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
