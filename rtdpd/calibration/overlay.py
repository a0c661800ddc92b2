"""The calibrated airframe as a file ``plan``, ``simulate`` and ``serve`` take with ``--airframe``.

An airframe file is already the configuration's way of laying a second file over the user's
own (``--config`` keeps everything the overlay does not set), so the calibration writes one.
Over the embedded airframe it holds only the fitted keys. A flight calibrated on top of an
airframe file (``--airframe sih_quadx``) gets that file's keys too, with the fitted ones
replaced: ``--airframe`` takes one file, and the overlay must stand for the airframe it refines.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from rtdpd import files
from rtdpd.calibration.fit import FitResult
from rtdpd.config import Config, airframe_overlay, config_from_dict
from rtdpd.errors import CalibrationError

#: Significant digits written: well below the fit's uncertainty, and short enough to read.
DIGITS = 7


def overlay_data(fit: FitResult, airframe: str | Path | None = None) -> dict[str, Any]:
    """The overlay's mapping: ``airframe``'s file (if any) with the fitted keys set."""
    data: dict[str, Any] = copy.deepcopy(airframe_overlay(airframe)) if airframe is not None else {}
    for p in fit.parameters:
        node = data
        *parents, leaf = p.key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = float(f"{p.after:.{DIGITS}g}")
    return data


def calibrated_config(cfg: Config, fit: FitResult) -> Config:
    """``cfg`` with the fitted values, validated like a file: a fitted value outside a key's
    allowed range is refused (naming the key) before any overlay is written."""
    data = dataclasses.asdict(cfg)
    for p in fit.parameters:
        node = data
        *parents, leaf = p.key.split(".")
        for part in parents:
            node = node[part]
        node[leaf] = p.after
    return config_from_dict(data, source="the calibrated airframe")


def overlay_text(
    fit: FitResult,
    sources: Sequence[str],
    *,
    base: str | None = None,
    airframe: str | Path | None = None,
    warnings: Sequence[str] = (),
) -> str:
    """YAML with a comment header saying where the numbers came from and how to use them."""
    stamp = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    lines = [
        f"# rtdpd calibrate, {stamp}: airframe fitted to measured power ({fit.samples} samples)",
        f"# flights: {', '.join(sources)}",
        f"# base: {base or 'the embedded default'}" + (f" with airframe {airframe}" if airframe is not None else ""),
        f"# RMS power residual {fit.rms_before_w:.1f} W before, {fit.rms_after_w:.1f} W after "
        f"(mean power {fit.mean_power_w:.0f} W); drag fitted as {fit.drag_mode}; power lag {fit.power_lag_s:.2f} s",
    ]
    lines += [f"# {p.key}: {p.before:.5g} -> {p.after:.5g} ± {p.sigma:.2g} (1 σ)" for p in fit.parameters]
    lines += [f"# note: {n}" for n in fit.notes]
    lines += [f"# WARNING (written with --force, a check refused this fit): {w}" for w in warnings]
    lines.append("# use: rtdpd plan|simulate|serve [--config YOUR.yaml] --airframe THIS_FILE")
    body = yaml.safe_dump(overlay_data(fit, airframe), sort_keys=False, allow_unicode=True)
    return "\n".join(lines) + "\n" + body


#: An airframe overlay is YAML: its file names end so (``--airframe`` reads it as YAML).
OVERLAY_FORMATS = (".yaml", ".yml")


def write_overlay(path: str | Path, text: str) -> None:
    """The overlay written whole (a temporary file beside it, renamed) after the path is
    checked (:func:`rtdpd.files.check_output`)."""
    real = files.check_output(path, OVERLAY_FORMATS, "overlay")
    try:
        files.write_atomically(real, lambda fh: fh.write(text.encode("utf-8")))
    except OSError as exc:
        raise CalibrationError(f"cannot write {path}: {exc.strerror or exc}") from exc
