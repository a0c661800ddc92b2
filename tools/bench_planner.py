#!/usr/bin/env python3
"""Planner benchmark: one replan sweep, one table build and a whole 250 m plan.

Prints medians (and p10/p90 to show the machine's noise); ``--json`` prints one object
with ``sweep_ms_median``, ``table_build_ms_median`` and ``plan_250m_ms``.

The sweep is timed the way the mission calls it: ``Planner.replan`` from a measured,
off-grid speed (everything a replan needs: start row, 10 stages × 121 states, trace-back),
with the tables of the environment already built.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections.abc import Callable

import numpy as np

from rtdpd.config import Config
from rtdpd.planner import Planner, build_tables, environment_from_config, fly_receding_horizon
from rtdpd.planner.planner import stoppable_sets


def _times(fn: Callable[[int], object], runs: int) -> list[float]:
    out = []
    for i in range(runs):
        t = time.perf_counter()
        fn(i)
        out.append((time.perf_counter() - t) * 1e3)
    return out


def _summary(ms: list[float]) -> dict[str, float]:
    q = np.percentile(ms, [10, 50, 90])
    return {"median": float(q[1]), "p10": float(q[0]), "p90": float(q[2]), "max": float(max(ms)), "runs": len(ms)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--runs", type=int, default=400, help="timed sweeps (>= 200)")
    args = ap.parse_args()
    runs = max(200, args.runs)

    cfg = Config()
    planner = Planner.from_config(cfg)
    env = environment_from_config(cfg)
    assert planner.grid.size == 121 and planner.horizon_stages == 10
    rng = np.random.default_rng(2026)
    speeds = rng.uniform(0.05, 11.9, runs)  # measured, off the 0.1 m/s grid
    planner.tables(env)
    planner.replan(5.0, 200.0, 0.7, env)  # warm the λ cost cache as a flight would

    sweep = _summary(_times(lambda i: planner.replan(float(speeds[i]), 200.0, 0.7, env), runs))
    final = _summary(_times(lambda i: planner.replan(float(speeds[i]) * 0.4, 9.0, 0.7, env), runs))

    def cold_build(_: int) -> None:
        build_tables.cache_clear()
        build_tables(planner.model, planner.grid, planner.limits, env, planner.norms)

    build = _summary(_times(cold_build, max(200, runs // 2)))

    def cold_plan(_: int) -> None:
        build_tables.cache_clear()
        stoppable_sets.cache_clear()
        fly_receding_horizon(planner, 250.0, 0.7, env)

    plan_cold = _summary(_times(cold_plan, 21))
    plan_warm = _summary(_times(lambda _: fly_receding_horizon(planner, 250.0, 0.7, env), 21))

    result = {
        "sweep_ms_median": round(sweep["median"], 4),
        "sweep_ms_p90": round(sweep["p90"], 4),
        "final_sweep_ms_median": round(final["median"], 4),
        "table_build_ms_median": round(build["median"], 3),
        "table_build_ms_p90": round(build["p90"], 3),
        "plan_250m_ms": round(plan_cold["median"], 2),
        "plan_250m_warm_ms": round(plan_warm["median"], 2),
        "stages": planner.horizon_stages,
        "velocity_states": planner.grid.size,
        "runs": runs,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__},
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print(
        f"replan sweep (10 stages x 121 states, off-grid start): median {sweep['median']:.3f} ms "
        f"(p10 {sweep['p10']:.3f}, p90 {sweep['p90']:.3f}, max {sweep['max']:.3f}) over {runs} runs"
    )
    print(f"final-horizon sweep (9 m to go):                     median {final['median']:.3f} ms")
    print(
        f"table build (121 x 121, cold):                        median {build['median']:.2f} ms "
        f"(p10 {build['p10']:.2f}, p90 {build['p90']:.2f})"
    )
    print(
        f"whole 250 m plan (250 replans):                       {plan_cold['median']:.1f} ms cold, "
        f"{plan_warm['median']:.1f} ms with warm tables"
    )
    print(f"machine: {os.cpu_count()} cpus, Python {platform.python_version()}, numpy {np.__version__}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
