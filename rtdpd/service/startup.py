"""The journal's first line of ``rtdpd serve``: what runs, on what configuration, over which
link — the four facts anyone reading a log of a flight asks first."""

from __future__ import annotations

import platform
from pathlib import Path
from typing import Any

import rtdpd
from rtdpd.config import Config


def startup_fields(cfg: Config, config_path: str | Path | None, airframe: str | Path | None) -> dict[str, Any]:
    """``service.start``'s fields: version, config file (absolute) or the embedded defaults, the
    airframe (its name and where it came from), the link, the control socket and the log directory."""
    config = str(Path(config_path).resolve()) if config_path is not None else "embedded defaults"
    frame = cfg.airframe.name if airframe is None else f"{cfg.airframe.name} (--airframe {airframe})"
    return {
        "version": rtdpd.__version__,
        "config": config,
        "airframe": frame,
        "mass_kg": round(cfg.airframe.mass_kg, 3),
        "payload": f"{cfg.payload.mass_kg:g} kg" if cfg.payload.attached else "none",
        "link": cfg.link.url,
        "socket": cfg.service.socket_path,
        "log_dir": str(cfg.service.log_dir),
        "python": platform.python_version(),
    }
