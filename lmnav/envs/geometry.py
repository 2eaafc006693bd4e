"""Arena geometry in 2-D: walls and rotated boxes as oriented rectangles, ray casting, collisions.

All obstacles (the four walls included) are oriented boxes with centre (x, y), half extents
(hx, hy) and yaw (CCW). Landmark spheres float above the rays and never block (spec §2.1, §3.1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from lmnav.config import ArenaCfg


@dataclass(frozen=True)
class Obstacles:
    """Static oriented boxes (hashable tuples; converted to arrays at trace time)."""

    centre: tuple[tuple[float, float], ...]
    half: tuple[tuple[float, float], ...]
    yaw: tuple[float, ...]
    height: tuple[float, ...]

    @property
    def count(self) -> int:
        return len(self.yaw)

    def arrays(self, dtype=jnp.float32):
        c = jnp.asarray(np.array(self.centre, np.float64), dtype)
        h = jnp.asarray(np.array(self.half, np.float64), dtype)
        yaw = np.array(self.yaw, np.float64)
        return c, h, jnp.asarray(np.cos(yaw), dtype), jnp.asarray(np.sin(yaw), dtype)


def obstacles_from_arena(arena: ArenaCfg) -> Obstacles:
    (x0, x1), (y0, y1) = arena.x_range, arena.y_range
    t, hw = arena.wall_thickness, arena.wall_height
    xm, ym = (x0 + x1) / 2, (y0 + y1) / 2
    hx, hy = (x1 - x0) / 2 + t, (y1 - y0) / 2 + t
    centre = [(x0 - t / 2, ym), (x1 + t / 2, ym), (xm, y0 - t / 2), (xm, y1 + t / 2)]
    half = [(t / 2, hy), (t / 2, hy), (hx, t / 2), (hx, t / 2)]
    yaw = [0.0, 0.0, 0.0, 0.0]
    height = [hw] * 4
    for b in arena.boxes:
        centre.append(tuple(b.centre))
        half.append((b.size[0] / 2, b.size[1] / 2))
        yaw.append(math.radians(b.yaw_deg))
        height.append(b.height)
    return Obstacles(tuple(map(tuple, centre)), tuple(map(tuple, half)), tuple(yaw), tuple(height))


def _to_local(c, cs, sn, px, py):
    dx, dy = px - c[..., 0], py - c[..., 1]
    return cs * dx + sn * dy, -sn * dx + cs * dy


def cast_rays(obs: Obstacles, origins, dirs, ranges, inside: str = "zero"):
    """Hit length of each ray (clipped to its range); origins, dirs: (R, 2), ranges: (R,).

    ``inside``: what a ray that starts inside a box sees. "zero": it hits at length 0. "exit": it
    hits where it leaves the box, as ODE's ray-box test does (dCollideRayBox: the entry if it is
    ahead of the origin, else the exit), so a ray starting inside a box thicker than its range
    sees nothing (sensors.ray_inside, docs/fidelity.md).
    """
    c, h, cs, sn = obs.arrays(origins.dtype)
    ox, oy = _to_local(c[None], cs[None], sn[None], origins[:, None, 0], origins[:, None, 1])
    dx = cs[None] * dirs[:, None, 0] + sn[None] * dirs[:, None, 1]
    dy = -sn[None] * dirs[:, None, 0] + cs[None] * dirs[:, None, 1]
    big = jnp.asarray(1e9, origins.dtype)

    def slab(o, d, hh):
        safe = jnp.where(jnp.abs(d) > 1e-12, d, 1e-12)
        t1, t2 = (-hh - o) / safe, (hh - o) / safe
        lo, hi = jnp.minimum(t1, t2), jnp.maximum(t1, t2)
        inside = jnp.abs(o) <= hh
        par = jnp.abs(d) <= 1e-12
        lo = jnp.where(par, jnp.where(inside, -big, big), lo)
        hi = jnp.where(par, jnp.where(inside, big, -big), hi)
        return lo, hi

    lx, hx_ = slab(ox, dx, h[None, :, 0])
    ly, hy_ = slab(oy, dy, h[None, :, 1])
    tmin, tmax = jnp.maximum(lx, ly), jnp.minimum(hx_, hy_)
    hit = tmax >= jnp.maximum(tmin, 0.0)
    if inside == "exit":
        t = jnp.where(hit, jnp.where(tmin < 0.0, tmax, tmin), big)
    else:
        t = jnp.where(hit, jnp.maximum(tmin, 0.0), big)
    return jnp.minimum(jnp.min(t, axis=1), ranges)


def _offsets(obs: Obstacles, px, py):
    """Per obstacle: the offset (dx, dy) of (px, py) from its closest point, in the obstacle's
    frame (zero inside it), with the obstacle's (cos, sin) yaw for turning it back to the world."""
    c, h, cs, sn = obs.arrays(jnp.asarray(px).dtype)
    lx, ly = _to_local(c, cs, sn, px, py)
    return lx - jnp.clip(lx, -h[:, 0], h[:, 0]), ly - jnp.clip(ly, -h[:, 1], h[:, 1]), cs, sn


def _to_world(cs, sn, ux, uy):
    """Per-obstacle vectors (ux, uy) in the obstacle frames, turned back to the world frame."""
    return cs * ux - sn * uy, sn * ux + cs * uy


def collides(obs: Obstacles, px, py, radius):
    """True if a disc of ``radius`` at (px, py) overlaps any obstacle."""
    dx, dy, _, _ = _offsets(obs, px, py)
    return jnp.any(jnp.square(dx) + jnp.square(dy) < radius * radius)


def slide(obs: Obstacles, x0, y0, x1, y1, radius):
    """Where a disc of ``radius`` moving from (x0, y0) to (x1, y1) ends up if obstacles are rigid
    and frictionless: the new position is pushed out of every obstacle it overlaps along that
    obstacle's contact normal (so the tangential part of the step is kept). If the pushed
    position still overlaps something (a corner between two obstacles, or a centre inside a
    box), the disc stays at (x0, y0). A free step is returned unchanged.
    """
    dx, dy, cs, sn = _offsets(obs, x1, y1)
    dist = jnp.sqrt(dx * dx + dy * dy)
    safe = jnp.where(dist > 1e-9, dist, 1.0)
    pen = jnp.where(dist < radius, radius * (1.0 + 1e-4) - dist, 0.0)
    nx, ny = _to_world(cs, sn, dx / safe, dy / safe)  # outward normals
    px = x1 + jnp.sum(pen * nx)
    py = y1 + jnp.sum(pen * ny)
    ok = ~collides(obs, px, py, radius)
    return jnp.where(ok, px, x0), jnp.where(ok, py, y0)


def inward_normal(obs: Obstacles, px, py, radius):
    """(wx, wy, touching): the unit direction into the obstacles that a disc of ``radius`` at
    (px, py) overlaps (the sum of their inward contact normals, normalised), and whether it
    overlaps any. (0, 0, False) for a free disc, and for one whose centre is inside an obstacle
    (no contact normal there; a body never gets that far)."""
    dx, dy, cs, sn = _offsets(obs, px, py)
    dist = jnp.sqrt(dx * dx + dy * dy)
    over = dist < radius
    safe = jnp.where(dist > 1e-9, dist, 1.0)
    ux, uy = _to_world(cs, sn, jnp.where(over, -dx / safe, 0.0), jnp.where(over, -dy / safe, 0.0))  # inward
    wx, wy = jnp.sum(ux), jnp.sum(uy)
    norm = jnp.sqrt(wx * wx + wy * wy)
    touching = norm > 1e-9
    norm = jnp.where(touching, norm, 1.0)
    return wx / norm, wy / norm, touching


def ray_world(pose, offsets, angles):
    """World-frame origins and unit directions of body-frame rays.

    pose: (x, y, psi); offsets: (R, 2) body frame (forward, left) in m; angles: (R,) CCW from
    forward (rad).
    """
    x, y, psi = pose
    cp, sp = jnp.cos(psi), jnp.sin(psi)
    off = jnp.asarray(offsets, jnp.asarray(x).dtype)
    ang = jnp.asarray(angles, jnp.asarray(x).dtype)
    ox = x + cp * off[:, 0] - sp * off[:, 1]
    oy = y + sp * off[:, 0] + cp * off[:, 1]
    th = psi + ang
    return jnp.stack([ox, oy], -1), jnp.stack([jnp.cos(th), jnp.sin(th)], -1)
