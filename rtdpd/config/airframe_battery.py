"""An airframe file's ``battery:`` section: the pack the airframe flies, for the battery checks.

An airframe file's keys otherwise win over the main configuration's; its battery is the
exception: a pack given in the main file (``battery.capacity_wh`` etc.) is the one plugged in
today and wins key by key. The test vehicle's simulated pack (``vehicle.battery_cells``,
``vehicle.battery_capacity_mah``) follows the airframe's battery unless the main file sets it,
so ``rtdpd sim-vehicle --airframe X`` and ``rtdpd serve --airframe X`` agree on the pack.

Pure data: mappings in, mappings out (the checks are :mod:`rtdpd.config.airframes`').
"""

from __future__ import annotations

#: The keys of ``battery`` an airframe file may set: what the pack is, not how the daemon acts on it.
AIRFRAME_BATTERY_KEYS = ("capacity_wh", "cells", "reserve_pct")
#: Nominal voltage of a lithium-polymer cell (V): capacity_wh = mAh x cells x this / 1000.
NOMINAL_CELL_V = 3.7


def _section(data: object, name: str) -> dict[str, object]:
    section = data.get(name) if isinstance(data, dict) else None
    return section if isinstance(section, dict) else {}


#: The test vehicle's pack range (vehicle.battery_capacity_mah): a derived pack is kept within it.
_VEHICLE_MAH = (100.0, 100_000.0)


def pack_mah(capacity_wh: float, cells: int) -> float:
    """The charge (mAh) of a pack of ``cells`` nominal cells holding ``capacity_wh``, within the
    test vehicle's range (a 1 Wh 14S pack is no error of the user's: they never set the mAh)."""
    mah = round(capacity_wh * 1000.0 / (cells * NOMINAL_CELL_V), 1)
    return min(max(mah, _VEHICLE_MAH[0]), _VEHICLE_MAH[1])


def _positive_int(value: object) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) and value > 0 else None


def with_battery(overlay: dict[str, object], main: object, merged_battery: dict[str, object]) -> dict[str, object]:
    """``overlay`` (a checked airframe file) ready to lay over the main configuration ``main``
    (its parsed file, None for the embedded default): the airframe's battery keys only where
    ``main`` sets none, and the test vehicle's pack from the resulting battery.

    ``merged_battery`` is the main configuration's whole ``battery`` section (defaults filled
    in), so the pack is worked out from the capacity and cells that will be in force.
    """
    battery = _section(overlay, "battery")
    if not battery:
        return overlay
    given = _section(main, "battery")
    kept = {k: v for k, v in battery.items() if k not in given}
    out = {**overlay, "battery": kept}
    pack = {**merged_battery, **kept}
    vehicle = _section(main, "vehicle")
    derived: dict[str, object] = {}
    if "battery_cells" not in vehicle:
        derived["battery_cells"] = pack["cells"]
    if "battery_capacity_mah" not in vehicle:
        cells = _positive_int(vehicle.get("battery_cells", pack["cells"]))
        capacity = pack["capacity_wh"]  # checked: a number (the airframe file's, or the main config's)
        if cells is not None and isinstance(capacity, int | float):
            derived["battery_capacity_mah"] = pack_mah(float(capacity), cells)
    if derived:
        out["vehicle"] = derived
    return out
