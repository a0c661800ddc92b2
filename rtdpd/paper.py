"""The paper's own set-up as a configuration: what the reproductions of its tables fly.

The embedded default models a vehicle without a payload unless one is given a mass
(``payload.attached: auto``). Mohiuddin et al. fly their cube "of negligible weight" with its
drag (Section 3.7, the Tables 3-6 runs), so the paper's configuration says ``attached: true``.
"""

from __future__ import annotations

from rtdpd.config import Config, replace_in


def paper_config(cfg: Config | None = None) -> Config:
    """``cfg`` (default: the embedded default) with the paper's weightless cube attached."""
    return replace_in(Config() if cfg is None else cfg, "payload", attached=True)
