"""systemd/rtdpd.service: systemd-analyze's verdicts on it, and what the drone needs it to allow.

systemd-analyze reads a copy whose ExecStart points at this environment's ``rtdpd`` (as
``.ci/run`` does): ``verify`` wants the binary to exist.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

UNIT = Path(__file__).resolve().parents[1] / "systemd" / "rtdpd.service"
INSTALLED_EXE = "/opt/rtdpd/venv/bin/rtdpd"
MAX_EXPOSURE = 2.5
# /proc/devices groups of the serial ports an autopilot, the EPM's Arduino or a power sensor
# appear as: USB CDC, USB-serial adapters, the Pi's PL011, 8250 UARTs, Jetson's serial-tegra.
TTY_GROUPS = ("ttyACM", "ttyUSB", "ttyAMA", "ttyS", "ttyTHS")

ANALYZE = shutil.which("systemd-analyze")
needs_analyze = pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze is not installed")


def settings(key: str) -> list[str]:
    """Every value given to ``key`` in the unit, in order (comments and sections left out)."""
    out = []
    for raw in UNIT.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";", "[")):
            continue
        k, sep, value = line.partition("=")
        if sep and k.strip() == key:
            out.append(value.strip())
    return out


def analyze(*args: str) -> subprocess.CompletedProcess[str]:
    assert ANALYZE is not None
    env = {**os.environ, "SYSTEMD_COLORS": "0", "SYSTEMD_PAGER": "", "LC_ALL": "C"}
    return subprocess.run([ANALYZE, *args], capture_output=True, text=True, env=env, timeout=120, check=False)


@pytest.fixture
def unit_copy(tmp_path: Path) -> Path:
    exe = Path(sys.prefix) / "bin" / "rtdpd"
    if not exe.exists():
        pytest.skip(f"no rtdpd executable at {exe}: install the package into this environment")
    text = UNIT.read_text()
    assert INSTALLED_EXE in text, f"ExecStart no longer runs {INSTALLED_EXE}"
    path = tmp_path / "rtdpd.service"
    path.write_text(text.replace(INSTALLED_EXE, str(exe)))
    return path


@needs_analyze
def test_security_exposure_is_at_most_2_5(unit_copy: Path) -> None:
    res = analyze("security", "--offline=yes", "--no-pager", str(unit_copy))
    assert res.returncode == 0, res.stdout + res.stderr
    found = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", res.stdout)
    assert found, f"no overall exposure in the output:\n{res.stdout}{res.stderr}"
    exposure = float(found.group(1))
    assert exposure <= MAX_EXPOSURE, f"exposure {exposure} > {MAX_EXPOSURE}:\n{res.stdout}"


@needs_analyze
def test_verify_accepts_the_unit(unit_copy: Path) -> None:
    res = analyze("verify", str(unit_copy))
    output = res.stdout + res.stderr
    # verify exits 0 on an unknown key (a misspelt option would be silently ignored), so any
    # line about this unit counts as a failure.
    complaints = [line for line in output.splitlines() if unit_copy.name in line]
    assert res.returncode == 0 and not complaints, output


def test_serial_ports_stay_reachable() -> None:
    allowed = {}
    for value in settings("DeviceAllow"):
        node, _, access = value.partition(" ")
        allowed[node] = access.strip()
    for group in TTY_GROUPS:
        access = allowed.get(f"char-{group}", "")
        assert "r" in access and "w" in access, f"DeviceAllow=char-{group} rw is missing"
    assert settings("DevicePolicy") == ["closed"]
    assert "yes" not in settings("PrivateDevices"), "PrivateDevices=yes would hide /dev/tty*"
    assert "dialout" in " ".join(settings("SupplementaryGroups")).split()


def test_udp_link_and_control_socket_stay_open() -> None:
    families = " ".join(settings("RestrictAddressFamilies")).split()
    assert {"AF_UNIX", "AF_INET", "AF_INET6"} <= set(families)
    if "any" in settings("IPAddressDeny"):
        assert "localhost" in " ".join(settings("IPAddressAllow")).split(), "SITL talks over loopback"


def test_open_file_limit_is_set() -> None:
    limits = settings("LimitNOFILE")
    assert len(limits) == 1, "LimitNOFILE= is missing (or given twice)"
    soft, _, hard = limits[0].partition(":")
    assert 1024 <= int(soft) <= int(hard or soft), limits[0]


def test_start_waits_for_px4_not_for_the_network() -> None:
    # A serial autopilot (or SITL on loopback) needs no network; waiting for PX4 is done by
    # extending a short start timeout (EXTEND_TIMEOUT_USEC from rtdpd serve), not a long one.
    ordering = " ".join(settings("After") + settings("Wants") + settings("Requires")).split()
    assert "network-online.target" not in ordering
    timeout = settings("TimeoutStartSec")
    assert len(timeout) == 1 and int(timeout[0]) <= 60, timeout
    from rtdpd.service import serve

    assert int(timeout[0]) >= serve.EXTEND_BY_S and serve.EXTEND_EVERY_S < serve.EXTEND_BY_S / 2


def test_the_daemon_runs_real_time_and_its_sender_above_it() -> None:
    # Every Python thread shares the GIL, so the whole daemon runs SCHED_RR (a preempted GIL
    # holder stalls the set-point sender too); the sender raises itself above the rest, within
    # what the unit allows.
    from rtdpd.config import Config

    svc = Config().service
    assert settings("CPUSchedulingPolicy") == ["rr"]
    prio = settings("CPUSchedulingPriority")
    rtprio = settings("LimitRTPRIO")
    assert len(prio) == 1 and len(rtprio) == 1, (prio, rtprio)
    assert 1 <= int(prio[0]) < svc.setpoint_sched_priority <= int(rtprio[0]) <= 50, (prio, rtprio)
    assert settings("CPUSchedulingResetOnFork") in ([], ["no"]), "the kernel would reset new threads too"
    assert settings("RestrictRealtime") == ["no"], "RestrictRealtime=yes refuses the sender's own SCHED_RR"
    filters = settings("SystemCallFilter")
    denied = filters.index("~@privileged @resources")
    allowed_after = " ".join(f for f in filters[denied + 1 :] if not f.startswith("~")).split()
    assert {"sched_setscheduler", "setpriority"} <= set(allowed_after), filters
    assert svc.setpoint_sched_policy in ("rr", "fifo")
    nice = settings("Nice")
    assert len(nice) == 1 and -20 <= int(nice[0]) < 0, nice
    env = " ".join(settings("Environment")).split()
    assert "OPENBLAS_NUM_THREADS=1" in env, "a spinning BLAS pool would spin at real-time priority"
