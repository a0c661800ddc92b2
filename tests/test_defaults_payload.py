"""No payload drag without a payload: ``payload.attached`` follows the mass unless said."""

from __future__ import annotations

from pathlib import Path

import pytest

from rtdpd.config import Config, config_from_dict, load_config, replace_in
from rtdpd.errors import ConfigError
from rtdpd.paper import paper_config
from rtdpd.planner import Planner, environment_from_config
from rtdpd.sim import MultirotorParams

SHIPPED = Path(__file__).resolve().parents[1] / "config" / "rtdpd.yaml"


def _power_at(cfg: Config, speed: float) -> float:
    model = Planner.from_config(cfg).model
    return float(model.power(0.0, speed, environment_from_config(cfg).air_density_kgm3)[0])


def test_the_default_models_no_payload_drag() -> None:
    cfg = Config()
    assert cfg.payload.attached is None and not cfg.payload.carried
    assert cfg.payload.cd_area_m2 == 0.0 and cfg.payload.carried_mass_kg == 0.0
    assert load_config(SHIPPED).payload == cfg.payload  # the shipped file says auto too
    assert MultirotorParams.from_config(cfg).payload_cd_area == 0.0  # nor does the simulator fly it


def test_the_cube_of_the_paper_doubled_the_modelled_power_at_speed() -> None:
    """The issue's figure: 0.126 m² of drag on a vehicle without a payload."""
    bare, paper = _power_at(Config(), 9.5), _power_at(paper_config(), 9.5)
    assert paper_config().payload.cd_area_m2 == pytest.approx(0.126)
    assert paper > 1.5 * bare


@pytest.mark.parametrize(
    ("payload", "carried", "mass_kg", "cd_area"),
    [
        ({"mass_kg": 0.586}, True, 0.586, 0.126),  # a mass: it is carried, drag and all
        ({"mass_kg": 0.586, "attached": False}, False, 0.0, 0.0),  # said: not carried
        ({"attached": True}, True, 0.0, 0.126),  # the paper's weightless cube (Section 3.7)
        ({"attached": "auto"}, False, 0.0, 0.0),
        ({"attached": None}, False, 0.0, 0.0),
    ],
)
def test_attached_follows_the_mass_unless_said(payload: dict, carried: bool, mass_kg: float, cd_area: float) -> None:
    p = config_from_dict({"payload": payload}).payload
    assert p.carried is carried
    assert p.carried_mass_kg == pytest.approx(mass_kg) and p.cd_area_m2 == pytest.approx(cd_area)


def test_attached_must_be_true_false_or_auto() -> None:
    with pytest.raises(ConfigError, match=r"payload\.attached: must be true or false or auto; got 'yes please'"):
        config_from_dict({"payload": {"attached": "yes please"}})


def test_paper_config_keeps_the_tables_set_up() -> None:
    """Tables 3-6 are flown with the cube attached: the reproductions use paper_config()."""
    paper = paper_config()
    assert paper.payload.attached is True and paper.payload.mass_kg == 0.0
    assert paper == replace_in(Config(), "payload", attached=True)
    assert paper.total_mass_kg == Config().total_mass_kg == 3.4  # the same mass, with drag
