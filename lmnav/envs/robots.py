"""Per-robot sensor layouts (spec §2.2, §4.2) in the body frame (forward, left), metres/radians."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class RayLayout:
    offsets: tuple[tuple[float, float], ...]  # origin (forward, left) per ray
    angles: tuple[float, ...]  # direction, CCW from forward
    ranges: tuple[float, ...]  # maximum length (m)
    groups: tuple[tuple[int, ...], ...]  # rays summed into each low-passed side signal
    names: tuple[str, ...]


_d = math.radians

# NIMM: front rays 3 m from the nose (+0.5 m, +-0.05 m lateral) aimed +-18 deg outward; side rays
# 2 m from the body sides (+-0.25 m) aimed 45 and 30 deg forward-outward. L = FL + L45 + L30,
# R = FR + R45 + R30 (channels 5,6,7 and 4,10,11 of the original). Rear rays are unused.
NIMM_RAYS = RayLayout(
    offsets=((0.5, -0.05), (0.5, 0.05), (0.0, 0.25), (0.0, 0.25), (0.0, -0.25), (0.0, -0.25)),
    angles=(_d(-18), _d(18), _d(45), _d(30), _d(-45), _d(-30)),
    ranges=(3.0, 3.0, 2.0, 2.0, 2.0, 2.0),
    groups=((1, 2, 3), (0, 4, 5)),
    names=("front_right", "front_left", "left45", "left30", "right45", "right30"),
)

# AMOS: two ultrasonic rays of 0.40 m at the trunk front (+0.215 m, +-0.0175 m), splayed +-14 deg.
AMOS_RAYS = RayLayout(
    offsets=((0.215, -0.0175), (0.215, 0.0175)),
    angles=(_d(-14), _d(14)),
    ranges=(0.4, 0.4),
    groups=((0,), (1,)),
    names=("us_right", "us_left"),
)


def ray_layout(kind: str) -> RayLayout:
    return {"nimm": NIMM_RAYS, "amos": AMOS_RAYS}[kind]
