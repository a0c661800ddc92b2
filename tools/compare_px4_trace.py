"""Replay a PX4 SITL recording on the test vehicle and print how closely it answers.

    python tools/compare_px4_trace.py TRACE.csv [--airframe NAME|FILE] [--config FILE] [--json]

TRACE.csv is a recording as in shared/data/px4_sitl (its README): the recorded set-points are
fed to the test vehicle (PX4's controllers modelled, our airframe physics) in simulated time.
Printed: north-velocity RMS error over the whole file, the 63 % rise time of every velocity step
of at least 1 m/s against the recording's, the speed left 8 s after the stop from the fastest
step, and how far the vehicle runs past the end point of the position + velocity trajectory.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from rtdpd.config import load_config
from rtdpd.errors import RtdpdError
from rtdpd.sim.trace import compare, read_trace, replay


def _pct(a: float, b: float) -> str:
    return f"{100.0 * (a - b) / b:+.0f} %" if math.isfinite(a) and math.isfinite(b) and b else "n/a"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trace", help="recorded CSV (t_s, mode, sp_kind, sp_vn, sp_pn, north_m, ..., vd)")
    ap.add_argument("--airframe", default=None, help="bundled airframe name or airframe file (default: the config's)")
    ap.add_argument("--config", default=None, help="rtdpd config file (default: the embedded one)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args(argv)
    try:
        cfg = load_config(args.config, airframe=args.airframe) if args.airframe else load_config(args.config)
        rows = read_trace(args.trace)
        fid = compare(rows, replay(cfg, rows))
    except RtdpdError as exc:
        print(f"compare_px4_trace: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"airframe": cfg.airframe.name, "rows": len(rows), **fid.to_json()}))
        return 0
    print(f"{len(rows)} rows, airframe {cfg.airframe.name}")
    print(f"north velocity RMS error  {fid.rms_mps:.3f} m/s   (east {fid.rms_east_mps:.3f} m/s)")
    for st in fid.steps:
        print(
            f"step at {st['t_s']:6.2f} s  {st['from_mps']:+5.1f} -> {st['to_mps']:+5.1f} m/s: "
            f"63 % rise {st['rise_s']:.2f} s, recorded {st['rise_recorded_s']:.2f} s "
            f"({_pct(st['rise_s'], st['rise_recorded_s'])})"
        )
    print(
        f"speed 8 s after the stop      {fid.leftover_mps:.2f} m/s, recorded {fid.leftover_rec_mps:.2f} m/s "
        f"({_pct(fid.leftover_mps, fid.leftover_rec_mps)})"
    )
    print(
        f"past the trajectory's end     {fid.overshoot_m:.2f} m, recorded {fid.overshoot_rec_m:.2f} m "
        f"({_pct(fid.overshoot_m, fid.overshoot_rec_m)})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
