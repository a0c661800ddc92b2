"""Rules across fields and sections, checked once every field is valid on its own.

Each names the key to change: the link URLs (MAVSDK's syntax, a forward only to this machine
or a cable), the rotor layout against the rotor count, the planner's speeds against the
airframe's, the air above the ground, and the planner's normaliser pair.
"""

from __future__ import annotations

from rtdpd.config.link_url import parse_link_url
from rtdpd.config.schema import Config, LinkConfig
from rtdpd.errors import ConfigError


def _check_link(link: LinkConfig) -> None:
    """The autopilot link and the forwarded one: MAVSDK URLs; a forward only to this machine or a cable."""
    main = parse_link_url("link.url", link.url)
    if not link.forward_url:
        return
    fwd = parse_link_url("link.forward_url", link.forward_url)
    if not fwd.serial and not fwd.loopback:
        raise ConfigError(
            "link.forward_url",
            f"{fwd.host} is not loopback: the autopilot link is shared only with programs on this computer "
            "(127.0.0.1, e.g. mavlink-router or QGroundControl over SSH) or over a serial port",
        )
    if fwd == main or (fwd.serial and main.serial and fwd.path == main.path):
        raise ConfigError("link.forward_url", "must differ from link.url")


def cross_checks(cfg: Config) -> None:
    """Every rule between fields of a :class:`Config` whose fields are each valid."""
    _check_link(cfg.link)
    a = cfg.airframe
    if a.geometry == "paper_hex" and a.rotor_count != 6:
        raise ConfigError(
            "airframe.geometry",
            f"paper_hex is the paper's six-rotor frame; for {a.rotor_count} rotors use x or plus",
        )
    if cfg.planner.v_max_mps > cfg.airframe.max_velocity_mps:
        raise ConfigError(
            "planner.v_max_mps",
            f"{cfg.planner.v_max_mps} m/s exceeds airframe.max_velocity_mps {cfg.airframe.max_velocity_mps} m/s",
        )
    env = cfg.environment
    if env.altitude_m <= env.ground_elevation_m:
        raise ConfigError(
            "environment.altitude_m",
            f"{env.altitude_m} m is not above environment.ground_elevation_m ({env.ground_elevation_m} m)",
        )
    if cfg.planner.dv_mps > cfg.planner.v_max_mps:
        raise ConfigError("planner.dv_mps", f"must not exceed planner.v_max_mps ({cfg.planner.v_max_mps})")
    states = cfg.planner.v_max_mps / cfg.planner.dv_mps
    if states > 2000:
        raise ConfigError("planner.dv_mps", f"gives {states:.0f} velocity states; at most 2000 are allowed")
    pl = cfg.planner
    if (pl.energy_norm_j is None) != (pl.time_norm_s is None):
        # Eq. 7 needs the pair: their ratio is λ's exchange rate, one alone means nothing.
        given, missing = ("energy_norm_j", "time_norm_s")
        if pl.energy_norm_j is None:
            given, missing = missing, given
        raise ConfigError(
            f"planner.{missing}",
            f"set both energy_norm_j and time_norm_s, or neither (planner.{given} is set, {missing} is auto)",
        )
