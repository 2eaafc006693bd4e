"""Landmark and ray sensors in the original units, with noise and low-pass filters (spec §1.2, §1.3).

NIMM ("quadratic"): v = landmark centre - body centre (3-D, body frame); the sensor reports
(forward |v|, right |v|) in m^2. Bearing theta = atan2(right, forward), positive to the RIGHT;
distance d = 0.001 sqrt(fwd^2 + right^2) |v| = 0.001 h sqrt(h^2 + dz^2).

AMOS ("linear"): the sensor reports (forward, left) in metres; each component is low-passed
(gain 0.9, never reset); theta = atan2(left, forward), positive to the LEFT; d = 0.1 |(f, l)|.

Every raw channel gets colored uniform noise n <- c n + sqrt(1 - c) s U(-1, 1) (c = 0.9,
s = 0.05). Low-pass convention: y <- g y + (1 - g) x with gain g.

Filtered signals: theta~ (bearing low-pass, per landmark), d~ (distance low-pass), and the
side sums of the ray values (range - hit) / range, low-passed with the ray gain.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct


@struct.dataclass
class SensorState:
    noise: jnp.ndarray  # (n_landmarks * 2 + n_rays,) AR(1) noise per raw channel
    comp: jnp.ndarray  # (n_landmarks, 2) AMOS component low-pass
    bearing: jnp.ndarray  # (n_landmarks,) theta~
    dist_f: jnp.ndarray  # (n_landmarks,) d~
    rays: jnp.ndarray  # (n_groups,) low-passed ray side sums


@struct.dataclass
class Observation:
    theta: jnp.ndarray  # (n_landmarks,) low-passed bearings theta~ (rad)
    theta_raw: jnp.ndarray  # (n_landmarks,) unfiltered bearings (rad)
    d: jnp.ndarray  # (n_landmarks,) distance (sensor units; AMOS: from filtered components)
    d_f: jnp.ndarray  # (n_landmarks,) d~
    rays: jnp.ndarray  # (n_groups,) low-passed ray sums


def init(n_landmarks: int, n_rays: int, n_groups: int, dtype=jnp.float32) -> SensorState:
    return SensorState(
        noise=jnp.zeros((2 * n_landmarks + n_rays,), dtype),
        comp=jnp.zeros((n_landmarks, 2), dtype),
        bearing=jnp.zeros((n_landmarks,), dtype),
        dist_f=jnp.zeros((n_landmarks,), dtype),
        rays=jnp.zeros((n_groups,), dtype),
    )


def landmark_channels(pose, xy, dz, kind: str):
    """Raw (n, 2) landmark channels before noise: NIMM (fwd|v|, right|v|) m^2; AMOS (fwd, left) m."""
    x, y, psi = pose
    dx, dy = xy[:, 0] - x, xy[:, 1] - y
    c, s = jnp.cos(psi), jnp.sin(psi)
    fwd = c * dx + s * dy
    left = -s * dx + c * dy
    if kind == "nimm":
        norm = jnp.sqrt(fwd * fwd + left * left + dz * dz)
        return jnp.stack([fwd * norm, -left * norm], -1)
    return jnp.stack([fwd, left], -1)


def update(state: SensorState, raw, ray_values, u_noise, groups, p, kind: str):
    """One control step of sensing. raw: (n, 2) channels; ray_values: (n_rays,) in [0, 1];
    u_noise: U(-1, 1) of the noise shape; groups: tuple of ray-index tuples.
    p: EnvParams (lmnav.envs.nav) with noise, noise_coef, bearing_filter, ray_filter, component_filter, distance_filter.
    Returns (new state, Observation).
    """
    n = raw.shape[0]
    noise = p.noise_coef * state.noise + jnp.sqrt(1.0 - p.noise_coef) * p.noise * u_noise
    ch = raw + noise[: 2 * n].reshape(n, 2)
    comp = state.comp
    if kind == "nimm":
        theta = jnp.arctan2(ch[:, 1], ch[:, 0])
        d = 0.001 * jnp.sqrt(ch[:, 0] ** 2 + ch[:, 1] ** 2)
    else:
        comp = p.component_filter * comp + (1.0 - p.component_filter) * ch
        theta = jnp.arctan2(comp[:, 1], comp[:, 0])
        d = 0.1 * jnp.sqrt(comp[:, 0] ** 2 + comp[:, 1] ** 2)
    bearing = p.bearing_filter * state.bearing + (1.0 - p.bearing_filter) * theta
    dist_f = p.distance_filter * state.dist_f + (1.0 - p.distance_filter) * d
    rv = ray_values + noise[2 * n:]
    sums = jnp.stack([sum(rv[i] for i in g) for g in groups])
    rays = p.ray_filter * state.rays + (1.0 - p.ray_filter) * sums
    new = SensorState(noise=noise, comp=comp, bearing=bearing, dist_f=dist_f, rays=rays)
    return new, Observation(theta=bearing, theta_raw=theta, d=d, d_f=dist_f, rays=rays)


def reset_trial(state: SensorState, bearing_reset_mask, reset_distance: bool = True) -> SensorState:
    """Per-trial resets: ray low-passes, the bearings whose mask is True (spec §1.10) and, with
    ``reset_distance``, d~. Noise and the AMOS component low-passes carry over."""
    return state.replace(
        bearing=jnp.where(bearing_reset_mask, 0.0, state.bearing),
        dist_f=jnp.zeros_like(state.dist_f) if reset_distance else state.dist_f,
        rays=jnp.zeros_like(state.rays),
    )
