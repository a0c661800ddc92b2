"""The test vehicle's parameter protocol: PARAM_REQUEST_LIST/READ/SET with PX4's defaults and
bytewise INT32 encoding, silent on unknown names or wrong types (as PX4), and the MPC_* / MC_* gains
taken by PX4's control at once when set."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from rtdpd.errors import InvalidArgument
from rtdpd.sim.px4_control import Px4Gains
from rtdpd.sim.vehicle import px4

if TYPE_CHECKING:
    from rtdpd.sim.vehicle.vehicle import TestVehicle

_GAIN_PREFIXES = ("MPC_", "MC_")


class ParamView:
    """PX4 parameters by attribute name, for :meth:`Px4Gains.from_params`."""

    def __init__(self, params: dict[str, px4.Param]) -> None:
        self._params = params

    def __getattr__(self, name: str) -> float | int:
        return self._params[name].value


def gains(params: dict[str, px4.Param]) -> Px4Gains:
    """PX4's control gains as the parameters set them."""
    return Px4Gains.from_params(ParamView(params))


def _param_name(raw: str | bytes) -> str:
    return raw.rstrip("\x00") if isinstance(raw, str) else raw.decode().rstrip("\x00")


class Parameters:
    """PARAM_* handling of one vehicle (its table is :attr:`TestVehicle.params`)."""

    def __init__(self, vehicle: TestVehicle) -> None:
        self.v = vehicle

    def send(self, param: px4.Param) -> None:
        """PARAM_VALUE of ``param`` on the link the request came on."""
        names = list(self.v.params)
        self.v.streams.send_reply(
            self.v.link.mav.param_value_encode(
                param.name.encode(), param.wire_value(), param.type, len(names), names.index(param.name)
            )
        )

    def on_read(self, msg: Any, now: float) -> None:
        params = self.v.params
        name = _param_name(msg.param_id)
        if msg.param_index >= 0:
            names = list(params)
            if msg.param_index < len(names):
                self.send(params[names[msg.param_index]])
            return
        if name in params:
            self.send(params[name])

    def on_list(self, msg: Any, now: float) -> None:
        for param in self.v.params.values():
            self.send(param)

    def on_set(self, msg: Any, now: float) -> None:
        name = _param_name(msg.param_id)
        param = self.v.params.get(name)
        if param is not None and param.set_from_wire(msg.param_value, msg.param_type):
            if name.startswith(_GAIN_PREFIXES):
                self.v._ctrl.set_gains(gains(self.v.params))
            self.send(param)

    def set(self, name: str, value: float | int) -> None:
        """As PX4's ``param set``: in the parameter's own type, gains taken at once; unknown: an error."""
        param = self.v.params.get(name)
        if param is None:
            raise InvalidArgument(f"the test vehicle has no parameter {name!r}")
        param.value = int(value) if param.type == px4.PARAM_INT32 else float(value)
        if name.startswith(_GAIN_PREFIXES):
            self.v._ctrl.set_gains(gains(self.v.params))
