"""Kinematic unicycle stand-ins for NIMM and AMOS (spec §8).

Per control step of dt seconds: v = speed (1 - speed_drop |u|) go, omega = -turn_rate u go
(u > 0 turns clockwise = right), x += v cos(psi) dt, y += v sin(psi) dt, psi += omega dt.
Translation into a wall or box is blocked, rotation still allowed, so a robot never passes
through an obstacle (spec §8: "stop or slide"). ``collision="stop"``: a step that would overlap
an obstacle is refused and the robot stays put; ``"slide"``: the robot keeps the tangential part
of the step (pushed out along the contact normal, :func:`geometry.slide`), as a body driving
obliquely into a frictionless wall would. With ``contact_turn`` a step that pushes into an
obstacle also turns the heading towards it: psi += contact_turn_rate sin(phi) go dt, phi the
angle from the heading to the inward contact normal (the MJX hexapod walking obliquely into a
wall turns to face it instead of sliding along it; docs/fidelity.md).
With ``speed_lag`` the drive is not instant (spec §8: the NIMM reaches full speed ~0.2 s after
standstill, first order, tau = params.speed_lag): a drive level g follows the command go,
g' = (go - g) / tau, and is 0 after every teleport (the robot restarts at rest); v and omega scale
with g's mean over the control step instead of go.
With ``turn_lag`` the yaw rate is not instant either: omega follows the commanded
-turn_rate u g with time constant tau_w = params.turn_lag, omega' = (cmd - omega) / tau_w, and the
heading moves by omega's exact mean over the control step; omega is 0 after every teleport. (The
authors' rebuilt NIMM simulation turns with this lag: tau_w = 0.04 s at Delta t = 0.04 s,
docs/fidelity.md.)
With ``contact_depth`` the collision disc sits that far behind the centre along the heading: the
front of the body sinks into an obstacle it drives into head-on, as the authors' soft ODE contact
lets the NIMM's nose do (docs/fidelity.md); collisions move the disc, the centre follows it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax.numpy as jnp
from flax import struct

from lmnav.envs import geometry
from lmnav.envs.robots import RayLayout


def lagged_drive(g0, go, tau, dt):
    """(mean, end) of the drive level g over one control step of dt s, g' = (go - g) / tau, g(0) = g0.

    mean = go + (g0 - go) (tau / dt) (1 - exp(-dt / tau)), end = go + (g0 - go) exp(-dt / tau).
    """
    a = jnp.exp(-dt / tau)
    return go + (g0 - go) * (tau / dt) * (1.0 - a), go + (g0 - go) * a


@struct.dataclass
class KinState:
    x: jnp.ndarray
    y: jnp.ndarray
    psi: jnp.ndarray
    drive: jnp.ndarray  # drive level g in [0, 1] (fraction of the commanded speed reached); used with speed_lag
    omega: jnp.ndarray  # yaw rate (rad/s) at the end of the last step; used with turn_lag


@dataclass(frozen=True)
class KinematicBody:
    obstacles: geometry.Obstacles
    rays: RayLayout
    start: tuple[float, float, float]  # x, y (m), heading (deg)
    dt: float
    body_radius: float
    collision: str  # "slide" | "stop"
    contact_turn: bool = False  # turn towards an obstacle the step pushes into (params.contact_turn_rate)
    speed_lag: bool = False  # the drive follows the command with time constant params.speed_lag (s)
    reset_pose: tuple | None = None  # pose of every teleport (robot.reset); None: the start pose
    turn_lag: bool = False  # the yaw rate follows the command with time constant params.turn_lag (s)
    contact_depth: float = 0.0  # the collision disc sits this far (m) behind the centre, along the heading
    ray_inside: str = "zero"  # a ray starting inside an obstacle: "zero" (length 0) or "exit" (geometry.cast_rays)

    def init(self, key=None) -> KinState:
        x, y, h = self.start
        f = jnp.float32
        return KinState(jnp.asarray(x, f), jnp.asarray(y, f), jnp.asarray(math.radians(h), f), jnp.asarray(0.0, f),
                        jnp.asarray(0.0, f))

    def reset(self, state: KinState) -> KinState:
        if self.reset_pose is None or tuple(self.reset_pose) == tuple(self.start):
            return self.init()
        x, y, h = self.reset_pose
        f = jnp.float32
        return KinState(jnp.asarray(x, f), jnp.asarray(y, f), jnp.asarray(math.radians(h), f), jnp.asarray(0.0, f),
                        jnp.asarray(0.0, f))

    def step(self, state: KinState, u, go, params) -> KinState:
        drive, g = state.drive, go
        if self.speed_lag:
            g, drive = lagged_drive(state.drive, go, params.speed_lag, self.dt)
        v = params.speed * (1.0 - params.speed_drop * jnp.abs(u)) * g
        om, omega = -params.turn_rate * u * g, state.omega
        if self.turn_lag:
            om, omega = lagged_drive(state.omega, om, params.turn_lag, self.dt)
        nx = state.x + v * jnp.cos(state.psi) * self.dt
        ny = state.y + v * jnp.sin(state.psi) * self.dt
        psi = state.psi + om * self.dt
        if self.contact_turn:
            # a legged body walking into a wall is turned to face it (measured on the MJX hexapod):
            # yaw towards the inward contact normal at rate * sin(angle from heading to it)
            wx, wy, touching = geometry.inward_normal(self.obstacles, *self._disc(nx, ny, psi), self.body_radius)
            sin_phi = jnp.cos(state.psi) * wy - jnp.sin(state.psi) * wx
            psi = psi + jnp.where(touching, params.contact_turn_rate * sin_phi * go * self.dt, 0.0)
        # collisions move the disc: from where it was to where the new pose puts it
        x0, y0 = self._disc(state.x, state.y, state.psi)
        x1, y1 = self._disc(nx, ny, psi)
        if self.collision == "slide":
            sx, sy = geometry.slide(self.obstacles, x0, y0, x1, y1, self.body_radius)
        else:
            blocked = geometry.collides(self.obstacles, x1, y1, self.body_radius)
            sx, sy = jnp.where(blocked, x0, x1), jnp.where(blocked, y0, y1)
        if self.contact_depth:
            # the centre, contact_depth ahead of the disc (a blocked step turns the body about the disc)
            sx, sy = sx + self.contact_depth * jnp.cos(psi), sy + self.contact_depth * jnp.sin(psi)
        return KinState(sx, sy, psi, drive, omega)

    def _disc(self, x, y, psi):
        """Centre of the collision disc for a body centre (x, y) and heading psi."""
        if not self.contact_depth:
            return x, y
        return x - self.contact_depth * jnp.cos(psi), y - self.contact_depth * jnp.sin(psi)

    def pose(self, state: KinState):
        return state.x, state.y, state.psi

    def ray_lengths(self, state: KinState):
        o, d = geometry.ray_world(self.pose(state), self.rays.offsets, self.rays.angles)
        return geometry.cast_rays(self.obstacles, o, d, jnp.asarray(self.rays.ranges, o.dtype), self.ray_inside)
