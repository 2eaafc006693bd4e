"""MJCF fragments for an arena built from the same YAML as the kinematic model.

The ground is a plane; walls and boxes are box geoms (MJX collides boxes with spheres, capsules
and boxes, not with cylinders); landmarks are non-colliding sites (they float above the rays).
Robots (``mjx_nimm``, ``mjx_amos``) insert their own bodies into the world body.
"""

from __future__ import annotations

import math

from lmnav.envs.geometry import Obstacles

OBSTACLE_GROUP = 1  # geom group of walls/boxes (rays are cast against this group only)


def perimeter_walls(obstacles: Obstacles) -> dict[int, tuple[tuple[float, float], tuple[float, float], float]]:
    """The four axis-aligned walls that enclose all other obstacles (as obstacles_from_arena builds
    them), as {index: (inner-face centre (x, y), inward unit normal (nx, ny), face half length)};
    {} unless all four are found (e.g. a lone test wall, or an open arena)."""
    if obstacles.count < 4:
        return {}
    c = [tuple(map(float, v)) for v in obstacles.centre]
    h = [tuple(map(float, v)) for v in obstacles.half]
    lo_x = min(cx - hx for (cx, _), (hx, _) in zip(c, h))
    hi_x = max(cx + hx for (cx, _), (hx, _) in zip(c, h))
    lo_y = min(cy - hy for (_, cy), (_, hy) in zip(c, h))
    hi_y = max(cy + hy for (_, cy), (_, hy) in zip(c, h))
    eps = 1e-9
    out = {}
    for i, ((cx, cy), (hx, hy), yaw) in enumerate(zip(c, h, obstacles.yaw)):
        if abs(yaw) > eps:
            continue
        spans_y = abs(cy - hy - lo_y) < eps and abs(cy + hy - hi_y) < eps
        spans_x = abs(cx - hx - lo_x) < eps and abs(cx + hx - hi_x) < eps
        if spans_y and abs(cx - hx - lo_x) < eps and not spans_x:
            out.setdefault("W", (i, ((cx + hx, cy), (1.0, 0.0), hy)))
        elif spans_y and abs(cx + hx - hi_x) < eps and not spans_x:
            out.setdefault("E", (i, ((cx - hx, cy), (-1.0, 0.0), hy)))
        elif spans_x and abs(cy - hy - lo_y) < eps and not spans_y:
            out.setdefault("S", (i, ((cx, cy + hy), (0.0, 1.0), hx)))
        elif spans_x and abs(cy + hy - hi_y) < eps and not spans_y:
            out.setdefault("N", (i, ((cx, cy - hy), (0.0, -1.0), hx)))
    if len(out) < 4:
        return {}
    return {i: v for i, v in out.values()}


def arena_worldbody_xml(obstacles: Obstacles, landmarks=(), friction: str = "1 0.005 0.0001",
                        plane_walls: bool = False) -> str:
    """Worldbody children: ground plane, one box geom per obstacle, one site per landmark.

    landmarks: iterable of (name, x, y, z_centre, radius). plane_walls: the four perimeter walls
    (:func:`perimeter_walls`) become planes at their inner faces, facing inward, rendered (and hit
    by rays) over the face's extent: the same surface seen from inside the arena, collided with
    MJX's plane functions instead of its general convex (box) ones.
    """
    planes = perimeter_walls(obstacles) if plane_walls else {}
    parts = [f'<geom name="ground" type="plane" size="0 0 1" friction="{friction}" '
             f'contype="1" conaffinity="1" rgba="0.8 0.8 0.8 1"/>']
    for i, ((cx, cy), (hx, hy), yaw, h) in enumerate(zip(obstacles.centre, obstacles.half, obstacles.yaw, obstacles.height)):
        if i in planes:
            (fx, fy), (nx, ny), half_len = planes[i]
            # plane frame: x along the wall (up x n), y up, z = n (inward)
            parts.append(
                f'<geom name="obstacle{i}" type="plane" group="{OBSTACLE_GROUP}" pos="{fx} {fy} {h / 2}" '
                f'size="{half_len} {h / 2} 1" xyaxes="{-ny} {nx} 0 0 0 1" contype="1" conaffinity="1" '
                f'friction="{friction}" rgba="0.5 0.4 0.3 1"/>')
            continue
        q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        parts.append(
            f'<geom name="obstacle{i}" type="box" group="{OBSTACLE_GROUP}" pos="{cx} {cy} {h / 2}" '
            f'size="{hx} {hy} {h / 2}" quat="{q[0]} {q[1]} {q[2]} {q[3]}" contype="1" conaffinity="1" '
            f'friction="{friction}" rgba="0.5 0.4 0.3 1"/>')
    for name, x, y, z, r in landmarks:
        parts.append(f'<site name="lm_{name}" pos="{x} {y} {z}" size="{r}" rgba="1 0 0 0.5"/>')
    return "\n".join(parts)
