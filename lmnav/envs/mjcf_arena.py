"""MJCF fragments for an arena built from the same YAML as the kinematic model.

The ground is a plane; walls and boxes are box geoms (MJX collides boxes with spheres, capsules
and boxes, not with cylinders); landmarks are non-colliding sites (they float above the rays).
Robots (``mjx_nimm``, ``mjx_amos``) insert their own bodies into the world body.
"""

from __future__ import annotations

import math

from lmnav.envs.geometry import Obstacles

OBSTACLE_GROUP = 1  # geom group of walls/boxes (rays are cast against this group only)


def arena_worldbody_xml(obstacles: Obstacles, landmarks=(), friction: str = "1 0.005 0.0001") -> str:
    """Worldbody children: ground plane, one box geom per obstacle, one site per landmark.

    landmarks: iterable of (name, x, y, z_centre, radius).
    """
    parts = [f'<geom name="ground" type="plane" size="0 0 1" friction="{friction}" '
             f'contype="1" conaffinity="1" rgba="0.8 0.8 0.8 1"/>']
    for i, ((cx, cy), (hx, hy), yaw, h) in enumerate(zip(obstacles.centre, obstacles.half, obstacles.yaw, obstacles.height)):
        q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        parts.append(
            f'<geom name="obstacle{i}" type="box" group="{OBSTACLE_GROUP}" pos="{cx} {cy} {h / 2}" '
            f'size="{hx} {hy} {h / 2}" quat="{q[0]} {q[1]} {q[2]} {q[3]}" contype="1" conaffinity="1" '
            f'friction="{friction}" rgba="0.5 0.4 0.3 1"/>')
    for name, x, y, z, r in landmarks:
        parts.append(f'<site name="lm_{name}" pos="{x} {y} {z}" size="{r}" rgba="1 0 0 0.5"/>')
    return "\n".join(parts)
