"""The simulator's flight log as CSV (one row per log sample, a λ column per run)."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

from rtdpd.errors import RtdpdError
from rtdpd.sim.run import LOG_COLUMNS, SimResult


def write_sim_csv(results: Sequence[SimResult], path: str | Path) -> None:
    try:
        with open(path, "w", newline="", encoding="utf-8") as fh:
            out = csv.writer(fh)
            out.writerow(["lambda", *LOG_COLUMNS])
            for r in results:
                for row in r.log:
                    out.writerow([f"{r.lam:g}", *(f"{v:.6g}" for v in row)])
    except OSError as exc:
        raise RtdpdError(f"cannot write {path}: {exc.strerror or exc}") from exc
