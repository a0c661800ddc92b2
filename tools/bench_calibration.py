#!/usr/bin/env python3
"""Calibration benchmark: a drone we did not tune for, calibrated from two of its flights.

The "true" vehicle is the default F550 with its frame drag areas × 1.4 and its power
coefficient × 0.85; the test vehicle flies with it (reporting its modelled current) while the
daemon plans with the default configuration. Two missions (150 m at λ 0.3 and 0.9) are
calibrated with ``rtdpd calibrate``'s fit; a held-out 250 m mission at λ 0.6 then shows how
well ``rtdpd simulate`` predicts the transport energy before (default config) and after
(calibrated overlay). Like for like: simulate's energy runs from the hover at A to the
arrival, so the measured energy is the log's V·I over the same span (phases ``transport``
and ``final horizon``). The held-out mission is flown twice, by a daemon with the default
config and by one with the overlay, so each prediction is judged against the flight its own
config plans; ``energy_error_pct_after_same_flight`` judges the overlay on the default flight.

Flights run in real time: four of them, about 3.5 minutes in all.

    python tools/bench_calibration.py [--json] [--keep DIR]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import io
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from rtdpd.cli import main as rtdpd_main
from rtdpd.config import Config, config_from_dict, load_config, replace_in
from rtdpd.errors import RtdpdError
from rtdpd.io.flightlog import read_flight_log
from rtdpd.sim import simulate_transport

DRAG_FACTOR = 1.4
POWER_FACTOR = 0.85
TRAINING = ((150.0, 0.3), (150.0, 0.9))
HELD_OUT = (250.0, 0.6)
TAKEOFF_M = 5.0
#: What "done" means: the calibrated prediction within 5 %, every fitted value within 10 %.
MAX_ENERGY_ERROR_PCT = 5.0
MAX_PARAMETER_ERROR_PCT = 10.0


def true_config(base: Config) -> Config:
    """The vehicle we did not tune for: frame drag × 1.4, power coefficient × 0.85."""
    data = dataclasses.asdict(base)
    fd = data["airframe"]["frame_drag"]
    fd["frontal_area_m2"] *= DRAG_FACTOR
    fd["top_area_m2"] *= DRAG_FACTOR
    data["airframe"]["power_coefficient"] *= POWER_FACTOR
    return config_from_dict(data)


async def _fly(daemon_cfg: Config, vehicle_cfg: Config, lam: float, distance_m: float, log_dir: Path) -> Path:
    """One mission (take-off, transport, land): the daemon plans with ``daemon_cfg``, the test
    vehicle flies (and reports the current of) ``vehicle_cfg``. Returns the flight log."""
    from rtdpd.service.control import ControlServer, handle_request
    from rtdpd.service.daemon import Daemon, State
    from rtdpd.service.demo import _free_port
    from rtdpd.service.state import READY
    from rtdpd.sim.vehicle import TestVehicle

    port = _free_port()
    with tempfile.TemporaryDirectory(prefix="rtdpd-bench-cal-") as tmp:
        overrides = {"url": f"udpin://127.0.0.1:{port}", "health_timeout_s": 30.0}
        service = {"socket_path": str(Path(tmp) / "rtdpd.sock"), "log_dir": str(log_dir)}
        daemon_cfg = replace_in(replace_in(daemon_cfg, "link", **overrides), "service", **service)
        vehicle = TestVehicle(vehicle_cfg, f"127.0.0.1:{port}", warmup_s=1.0, report_current=True)
        vehicle.params["COM_OBL_RC_ACT"].value = 4  # Land: the daemon refuses PX4's default (hover)
        vehicle.params["MPC_TKO_SPEED"].value = 3.0  # a shorter climb; outside the calibrated phases
        vehicle.start()
        daemon = Daemon(daemon_cfg, log=lambda *a, **k: None)
        server = ControlServer(daemon, daemon_cfg.service.socket_path, log=lambda *a, **k: None)
        try:
            await daemon.start()
            await server.start()
            request = {"cmd": "mission.start", "lambda": lam, "goal": [distance_m, 0.0], "takeoff": True,
                       "alt": TAKEOFF_M, "land": True}  # fmt: skip
            reply = await handle_request(daemon, json.dumps(request).encode())
            if not reply["ok"]:
                raise RtdpdError(f"the daemon refused the mission: {reply['error']}")
            deadline = time.monotonic() + 120.0 + 3.0 * distance_m
            while daemon.state not in READY and time.monotonic() < deadline:
                await asyncio.sleep(0.2)
            if daemon.state is not State.IDLE:
                raise RtdpdError(f"the mission ended {daemon.state.value}: {daemon.reason}")
            deadline = time.monotonic() + 60.0
            while (vehicle.armed or daemon.logging_landing) and time.monotonic() < deadline:
                await asyncio.sleep(0.2)
            if daemon.last_log_path is None:
                raise RtdpdError("the mission wrote no flight log")
            return Path(daemon.last_log_path)
        finally:
            await server.close()
            await daemon.close()
            vehicle.stop()


def fly(daemon_cfg: Config, vehicle_cfg: Config, lam: float, distance_m: float, log_dir: Path) -> Path:
    return asyncio.run(_fly(daemon_cfg, vehicle_cfg, lam, distance_m, log_dir))


def transport_energy(path: Path) -> tuple[float, float]:
    """Measured energy (J, trapezoid on V·I) and time (s) from the transport's start to the
    arrival at B: the span ``simulate`` integrates (it starts hovering at A, ends on arrival)."""
    log = read_flight_log(path)
    phase, t = log["phase"], log["t_s"]
    span = [i for i, p in enumerate(phase) if p in ("transport", "final horizon")]
    end = next(i for i, p in enumerate(phase) if p == "hover at B")
    rows = [i for i in (*span, end) if log["power_w"][i] is not None]
    power = np.array([log["power_w"][i] for i in rows])
    times = np.array([t[i] for i in rows])
    return float(np.trapezoid(power, times)), float(t[end] - t[span[0]])


def calibrate(logs: list[Path], overlay: Path, *extra: str) -> dict[str, Any]:
    """``rtdpd calibrate LOGS -o OVERLAY --json``, the command a user runs, in this process."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        status = rtdpd_main(["calibrate", *map(str, logs), "-o", str(overlay), "--json", *extra])
    if status != 0:
        raise RtdpdError(f"rtdpd calibrate exited {status}")
    return dict(json.loads(out.getvalue()))


def _pct(value: float, reference: float) -> float:
    return round(100.0 * (value - reference) / reference, 2)


def run(work: Path) -> dict[str, Any]:
    base = Config()
    true = true_config(base)
    training = [fly(base, true, lam, dist, work) for dist, lam in TRAINING]
    dist, lam = HELD_OUT
    held_default = fly(base, true, lam, dist, work)
    overlay = work / "calibrated.yaml"
    fit = calibrate(training, overlay)
    # For comparison only: one scale on both areas (what --drag auto falls back to when the
    # flights cannot tell the two apart).
    scale = calibrate(training, work / "calibrated-scale.yaml", "--drag", "scale")
    calibrated = load_config(None, airframe=overlay)
    held_calibrated = fly(calibrated, true, lam, dist, work)

    e_default, t_default = transport_energy(held_default)
    e_calibrated, t_calibrated = transport_energy(held_calibrated)
    sim_default = simulate_transport(base, lam, dist)
    sim_calibrated = simulate_transport(calibrated, lam, dist)
    truth = {
        "airframe.frame_drag.frontal_area_m2": true.airframe.frame_drag.frontal_area_m2,
        "airframe.frame_drag.top_area_m2": true.airframe.frame_drag.top_area_m2,
        "airframe.power_coefficient": true.airframe.power_coefficient,
    }
    fitted = {
        key: {"true": value, "fitted": fit["parameters"][key]["after"], "sigma": fit["parameters"][key]["sigma"],
              "default": fit["parameters"][key]["before"], "error_pct": _pct(fit["parameters"][key]["after"], value)}
        for key, value in truth.items()
    }  # fmt: skip
    before = _pct(sim_default.energy_j, e_default)
    after = _pct(sim_calibrated.energy_j, e_calibrated)
    return {
        "energy_error_pct_before": before,
        "energy_error_pct_after": after,
        "energy_error_pct_after_same_flight": _pct(sim_calibrated.energy_j, e_default),
        "fitted": fitted,
        "fitted_with_one_drag_scale": {
            key: {"fitted": scale["parameters"][key]["after"], "error_pct": _pct(scale["parameters"][key]["after"], v)}
            for key, v in truth.items()
        },
        "drag_mode": fit["drag_mode"],
        "power_lag_s": fit["power_lag_s"],
        "area_correlation": fit["area_correlation"],
        "notes": fit["notes"],
        "rms_w": fit["rms_w"],
        "samples": fit["samples"],
        "held_out": {"distance_m": dist, "lambda": lam},
        "measured_energy_j": {"default": round(e_default, 1), "calibrated": round(e_calibrated, 1)},
        "simulate_energy_j": {
            "default": round(sim_default.energy_j, 1),
            "calibrated": round(sim_calibrated.energy_j, 1),
        },
        "measured_time_s": {"default": round(t_default, 2), "calibrated": round(t_calibrated, 2)},
        "simulate_time_s": {"default": round(sim_default.time_s, 2), "calibrated": round(sim_calibrated.time_s, 2)},
        "logs": {
            "training": [str(p) for p in training],
            "held_out_default": str(held_default),
            "held_out_calibrated": str(held_calibrated),
            "overlay": str(overlay),
        },
        "passed": abs(after) <= MAX_ENERGY_ERROR_PCT
        and all(abs(f["error_pct"]) <= MAX_PARAMETER_ERROR_PCT for f in fitted.values()),
    }


def _print(r: dict[str, Any]) -> None:
    ho = r["held_out"]
    print(f"held-out transport {ho['distance_m']:g} m at λ {ho['lambda']:g} (true vehicle), energy:")
    print(f"{'daemon and simulate config':<28} {'measured (kJ)':>14} {'simulate (kJ)':>14} {'error':>8}")
    for name, key, err in (("default", "default", r["energy_error_pct_before"]),
                           ("calibrated", "calibrated", r["energy_error_pct_after"])):  # fmt: skip
        print(f"{name:<28} {r['measured_energy_j'][key] / 1e3:14.2f} {r['simulate_energy_j'][key] / 1e3:14.2f} "
              f"{err:+7.2f} %")  # fmt: skip
    print(f"(calibrated simulate against the default-flown flight: {r['energy_error_pct_after_same_flight']:+.2f} %)")
    print(f"fit ({r['drag_mode']} drag, {r['samples']} samples): RMS power residual "
          f"{r['rms_w']['before']:.1f} W -> {r['rms_w']['after']:.1f} W")  # fmt: skip
    print(f"{'parameter':<38} {'default':>11} {'true':>11} {'fitted':>11} {'±1σ':>9} {'error':>8}")
    for key, f in r["fitted"].items():
        print(f"{key:<38} {f['default']:11.4g} {f['true']:11.4g} {f['fitted']:11.4g} {f['sigma']:9.2g} "
              f"{f['error_pct']:+7.2f} %")  # fmt: skip
    scale = ", ".join(
        f"{k.rsplit('.', 1)[-1]} {f['error_pct']:+.2f} %" for k, f in r["fitted_with_one_drag_scale"].items()
    )
    print(f"with one scale on both areas instead: {scale}")
    for note in r["notes"]:
        print(f"note: {note}")
    print("PASS" if r["passed"] else "FAIL")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--keep", type=Path, help="keep the flight logs and the overlay in this directory")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="rtdpd-bench-cal-") as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        result = run(work)
    if args.json:
        print(json.dumps(result))
    else:
        _print(result)
    return 0 if result["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
