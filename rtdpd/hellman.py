"""The Hellman exponents of the paper's Table 2 (Eq. 26's power law), as plain data.

They live outside :mod:`rtdpd.physics` so that the configuration schema (and with it the CLI's
light commands, e.g. ``rtdpd status``) can name the terrains without importing numpy;
:mod:`rtdpd.physics.wind` re-exports them.
"""

from __future__ import annotations

#: Hellman exponents of the paper's Table 2, by the names a config or flag may use.
HELLMAN_EXPONENTS: dict[str, float] = {
    "unstable-open-water": 0.08,
    "neutral-open-water": 0.10,
    "unstable-coast": 0.11,
    "neutral-coast": 0.18,
    "stable-open-water": 0.27,
    "unstable-inhabited": 0.27,
    "neutral-inhabited": 0.30,
    "stable-coast": 0.40,
    "stable-inhabited": 0.60,
}
