"""Rotor layouts and control allocation of the 6-DOF multirotor (Section 2.2 of the paper).

The paper writes T, u₁…u₄ for its six rotors. Here they are sums over a rotor layout
(:func:`rotor_layout`): PX4's standard X and + frames for 4, 6 and 8 rotors, and the paper's own
six-rotor numbering, so that other airframes fly the same equations. The mixer is the
pseudo-inverse of the allocation matrix built from the layout, as PX4's control allocation does it.
Body axes: x forward (north at zero attitude), y left, z up.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rtdpd.errors import InvalidArgument

#: Spin seen from above. A rotor turning clockwise drags the body counter-clockwise, i.e.
#: about +z (up): the +k_t terms of the paper's u₃, and the + terms of its u₄.
CW, CCW = 1, -1

#: Rotor layouts by (geometry, rotor count), in PX4's motor order: the angle of each arm from
#: the nose in degrees, positive towards the right (PX4's body frame is forward-right-down),
#: and the spin seen from above. "x" and "plus" are PX4's generic frames: the quad_x, hex_x,
#: octa_x, quad_plus, hex_plus, octa_plus tables of its multirotor mixer, in the order and
#: directions its control allocation's CA_ROTORn_PX/PY/KM keep (e.g. SIH's 10040 quad X,
#: rotor n at CA_ROTORn, KM > 0 counter-clockwise). "paper_hex" is the
#: paper's own six-rotor frame in its numbering (Section 2.2: rotor 3 at the nose, 6 at the
#: tail, 1, 3, 5 turning clockwise): PX4's hexa + with other motor numbers.
LAYOUTS: dict[tuple[str, int], tuple[tuple[float, int], ...]] = {
    ("x", 4): ((45.0, CCW), (-135.0, CCW), (-45.0, CW), (135.0, CW)),
    ("x", 6): ((90.0, CW), (-90.0, CCW), (-30.0, CW), (150.0, CCW), (30.0, CCW), (-150.0, CW)),
    ("x", 8): (
        (22.5, CW),
        (-157.5, CW),
        (67.5, CCW),
        (157.5, CCW),
        (-22.5, CCW),
        (-112.5, CCW),
        (-67.5, CW),
        (112.5, CW),
    ),
    ("plus", 4): ((90.0, CCW), (-90.0, CCW), (0.0, CW), (180.0, CW)),
    ("plus", 6): ((0.0, CW), (180.0, CCW), (-120.0, CW), (60.0, CCW), (-60.0, CCW), (120.0, CW)),
    ("plus", 8): (
        (0.0, CW),
        (180.0, CW),
        (45.0, CCW),
        (135.0, CCW),
        (-45.0, CCW),
        (-135.0, CCW),
        (-90.0, CW),
        (90.0, CW),
    ),
    ("paper_hex", 6): ((-120.0, CW), (-60.0, CCW), (0.0, CW), (60.0, CCW), (120.0, CW), (180.0, CCW)),
}


@dataclass(frozen=True)
class Rotor:
    """One rotor in the body frame of Eqs. 8-13 (x forward, y left, z up)."""

    x_m: float
    y_m: float
    spin: int  # CW or CCW seen from above


def rotor_layout(geometry: str, rotor_count: int, arm_m: float) -> tuple[Rotor, ...]:
    """The rotors of a layout of :data:`LAYOUTS` on an arm circle of radius ``arm_m``."""
    table = LAYOUTS.get((geometry, rotor_count))
    if table is None:
        known = ", ".join(f"{g} ({n})" for g, n in LAYOUTS)
        raise InvalidArgument(f"no {geometry!r} layout for {rotor_count} rotors; known: {known}")
    out = []
    for angle_deg, spin in table:
        a = math.radians(angle_deg)
        out.append(Rotor(arm_m * math.cos(a), -arm_m * math.sin(a), spin))  # right of the nose is −y
    return tuple(out)


def allocation_matrix(rotors: tuple[Rotor, ...], k_b: float, k_t: float) -> list[list[float]]:
    """Rows (T, roll, pitch, yaw torque) per unit ω² of each rotor (N, N·m about x, y, z).

    A rotor at (x, y) pushing k_b ω² up rolls the body by y·k_b ω² about x and pitches it by
    −x·k_b ω² about y; its drag torque ±k_t ω² turns it about z.
    """
    return [
        [k_b for _ in rotors],
        [k_b * r.y_m for r in rotors],
        [-k_b * r.x_m for r in rotors],
        [k_t * r.spin for r in rotors],
    ]


def rotor_sums(
    rotors: tuple[Rotor, ...], k_b: float, k_t: float
) -> Callable[[list[float]], tuple[float, float, float, float, float]]:
    """ω² → (T, τ_x, τ_y, τ_z, u₄) for one layout, as a single expression over its rotors.

    The sums of Section 2.2 with this layout's coefficients (their exact reprs), compiled once
    per vehicle. They run at the attitude rate inside the simulator's hot loop, and written
    out like the paper's six-rotor formulas they take a quarter of the time of sum() and
    map() over the rotors (the whole step would be 8 % slower).
    """
    n = range(len(rotors))
    thrust = f"{k_b!r} * ({' + '.join(f'w[{i}]' for i in n)})"
    rows = [
        " + ".join(f"{c!r} * w[{i}]" for i, c in zip(n, row, strict=True))
        for row in allocation_matrix(rotors, k_b, k_t)[1:]
    ]
    u4 = " ".join(f"{'+' if r.spin == CW else '-'} sqrt(w[{i}])" for i, r in zip(n, rotors, strict=True))
    source = f"lambda w: ({thrust}, {rows[0]}, {rows[1]}, {rows[2]}, {u4})"
    sums = eval(source, {"__builtins__": {}, "sqrt": math.sqrt})  # finite float literals and w only
    return typing.cast(Callable[[list[float]], tuple[float, float, float, float, float]], sums)


def mixer_inverse(rotors: tuple[Rotor, ...], k_b: float, k_t: float) -> np.ndarray:
    """Minimum-norm inverse of :func:`allocation_matrix`: (T, τ_x, τ_y, τ_z) → ω² per rotor."""
    return np.linalg.pinv(np.array(allocation_matrix(rotors, k_b, k_t)))
