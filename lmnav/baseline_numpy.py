"""A plain NumPy (float32) control step for ONE seed: the hand-written baseline and a parity oracle.

This is what a user would write without JAX: Python control flow, one function call per control
step, dense RBF features over every unit, separate weight and pending-increment arrays. It follows
``lmnav.loop._Kernel`` operation by operation (``trial_start`` when the previous step flagged a
reset, then ``control``: sense, input, failure, reward, ICO, network / exploration / bind, learning
sample, motor, store, move or teleport), with the kinematic body of ``lmnav.envs.kinematic``.
All three weight-update modes are mirrored: online (per sample), batch ``frozen_sum`` (the trial's
increments summed against frozen weights, applied at the next trial start) and batch
``sequential`` (each sample replayed at once into shadow weights, copied in at the trial start).

Randomness is an input, so that the oracle can consume exactly the draws of the JAX kernel:

* ``rand_control``: the (n_noise + 24,) uniform vector ``_Kernel.control`` draws each step
  (``key, k = split(key)``; ``uniform(k, (n_noise + 24,))``): the sensor noise, the exploration
  Gaussian g and the phase re-seed Gaussian;
* ``gaussian_seed``: the trial-start Gaussian ``gaussian12(k_seed)`` (``key, k_seed = split(key)``),
  needed only when the step begins with a trial start; with ``exploration.reset_step_evaluations``
  = 2 a pair (that Gaussian, the extra evaluation's ``gaussian12(k_extra)``, ``key, k_extra =
  split(key)`` next).

:func:`jax_draws` extracts both from a JAX key as the kernel does; :meth:`NumpyAgent.step_jax_rng`
advances the agent's own copy of the key with it, and :meth:`NumpyAgent.step_numpy_rng` draws from
a NumPy generator instead (the stand-alone baseline). Only the kinematic body and the ``sgd``
optimizer (the default: w += lr * increments) are implemented.

Usage::

    agent = NumpyAgent.from_jax_state(static, params, state)   # one lane of a LoopState
    m = agent.step_jax_rng()          # or agent.step(rand_control, gaussian_or_None)
    m["v"], m["a"], m["u"], agent.w, agent.pend
"""

from __future__ import annotations

import math

import numpy as np

F32 = np.float32

__all__ = ["NumpyAgent", "jax_draws", "n_noise", "rbf_features"]


def n_noise(static) -> int:
    """Length of the sensor-noise part of the control step's uniform vector."""
    return 2 * len(static.lm_xy) + len(static.rays.ranges)


# --------------------------------------------------------------------------------------------
# Random draws of the JAX kernel
# --------------------------------------------------------------------------------------------

_DRAW_CACHE: dict = {}


def _draw_fns(nn: int):
    if nn not in _DRAW_CACHE:
        import jax
        import jax.numpy as jnp

        from lmnav.learner.exploration import gaussian12

        @jax.jit
        def control_draw(key):
            key, k = jax.random.split(key)
            return key, jax.random.uniform(k, (nn + 24,), jnp.float32)

        @jax.jit
        def seed_draw(key):
            key, k_seed = jax.random.split(key)
            return key, gaussian12(k_seed)

        _DRAW_CACHE[nn] = (control_draw, seed_draw)
    return _DRAW_CACHE[nn]


def _two_evaluations(static) -> bool:
    return static.reset_step_evaluations == 2


def jax_draws(static, key, trial_start: bool):
    """(new_key, rand_control, gaussian_seed or None) exactly as one JAX step draws them.

    trial_start: the step begins with a trial start (``reset_pending`` and not done); then
    ``_Kernel.trial_start`` splits first (``key, k_seed = split(key)``, ``gaussian12(k_seed)``),
    and ``_Kernel.control`` splits the remaining key (``key, k = split(key)``,
    ``uniform(k, (n_noise + 24,))``).
    """
    control_draw, seed_draw = _draw_fns(n_noise(static))
    gauss = None
    if trial_start:
        key, g = seed_draw(key)
        gauss = F32(np.asarray(g))
        if _two_evaluations(static):  # the extra evaluation's Gaussian (the same split and draw)
            key, g2 = seed_draw(key)
            gauss = (gauss, F32(np.asarray(g2)))
    key, rnd = control_draw(key)
    return key, np.asarray(rnd, F32), gauss


# --------------------------------------------------------------------------------------------
# Geometry (lmnav.envs.geometry in NumPy)
# --------------------------------------------------------------------------------------------


def _obstacle_arrays(obs):
    c = np.array(obs.centre, np.float64).astype(F32)
    h = np.array(obs.half, np.float64).astype(F32)
    yaw = np.array(obs.yaw, np.float64)
    return c, h, np.cos(yaw).astype(F32), np.sin(yaw).astype(F32)


def _to_local(c, cs, sn, px, py):
    dx, dy = px - c[..., 0], py - c[..., 1]
    return cs * dx + sn * dy, -sn * dx + cs * dy


def cast_rays(boxes, origins, dirs, ranges, inside="zero"):
    """Hit length of each ray (R,), clipped to its range; boxes = _obstacle_arrays(...); ``inside``:
    a ray starting inside a box hits at 0 ("zero") or where it leaves the box ("exit", ODE's rule)."""
    c, h, cs, sn = boxes
    ox, oy = _to_local(c[None], cs[None], sn[None], origins[:, None, 0], origins[:, None, 1])
    dx = cs[None] * dirs[:, None, 0] + sn[None] * dirs[:, None, 1]
    dy = -sn[None] * dirs[:, None, 0] + cs[None] * dirs[:, None, 1]
    big = F32(1e9)

    def slab(o, d, hh):
        safe = np.where(np.abs(d) > F32(1e-12), d, F32(1e-12))
        t1, t2 = (-hh - o) / safe, (hh - o) / safe
        lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
        inside = np.abs(o) <= hh
        par = np.abs(d) <= F32(1e-12)
        lo = np.where(par, np.where(inside, -big, big), lo)
        hi = np.where(par, np.where(inside, big, -big), hi)
        return lo, hi

    lx, hx = slab(ox, dx, h[None, :, 0])
    ly, hy = slab(oy, dy, h[None, :, 1])
    tmin, tmax = np.maximum(lx, ly), np.minimum(hx, hy)
    hit = tmax >= np.maximum(tmin, F32(0))
    if inside == "exit":
        t = np.where(hit, np.where(tmin < F32(0), tmax, tmin), big)
    else:
        t = np.where(hit, np.maximum(tmin, F32(0)), big)
    return np.minimum(np.min(t, axis=1), ranges)


def _offsets(boxes, px, py):
    """Offset of (px, py) from each box's closest point, in the box frame (zero inside)."""
    c, h, cs, sn = boxes
    lx, ly = _to_local(c, cs, sn, px, py)
    return lx - np.clip(lx, -h[:, 0], h[:, 0]), ly - np.clip(ly, -h[:, 1], h[:, 1])


def collides(boxes, px, py, radius: float) -> bool:
    dx, dy = _offsets(boxes, px, py)
    return bool(np.any(np.square(dx) + np.square(dy) < F32(radius * radius)))


def slide(boxes, x0, y0, x1, y1, radius: float):
    """Push (x1, y1) out of every overlapped box along its contact normal; stay at (x0, y0) if the
    result still overlaps (lmnav.envs.geometry.slide)."""
    _, _, cs, sn = boxes
    dx, dy = _offsets(boxes, x1, y1)
    dist = np.sqrt(dx * dx + dy * dy)
    safe = np.where(dist > F32(1e-9), dist, F32(1.0))
    pen = np.where(dist < F32(radius), F32(radius) * F32(1.0 + 1e-4) - dist, F32(0.0))
    ux, uy = dx / safe, dy / safe
    px = F32(x1 + np.sum(pen * (cs * ux - sn * uy)))
    py = F32(y1 + np.sum(pen * (sn * ux + cs * uy)))
    return (px, py) if not collides(boxes, px, py, radius) else (F32(x0), F32(y0))


def inward_normal(boxes, px, py, radius: float):
    """Unit direction into the overlapped boxes and whether any is overlapped
    (lmnav.envs.geometry.inward_normal)."""
    _, _, cs, sn = boxes
    dx, dy = _offsets(boxes, px, py)
    dist = np.sqrt(dx * dx + dy * dy)
    over = dist < F32(radius)
    safe = np.where(dist > F32(1e-9), dist, F32(1.0))
    ux, uy = np.where(over, -dx / safe, F32(0.0)), np.where(over, -dy / safe, F32(0.0))
    wx, wy = F32(np.sum(cs * ux - sn * uy)), F32(np.sum(sn * ux + cs * uy))
    norm = F32(np.sqrt(wx * wx + wy * wy))
    if not norm > F32(1e-9):
        return F32(0.0), F32(0.0), False
    return F32(wx / norm), F32(wy / norm), True


# --------------------------------------------------------------------------------------------
# RBF network (lmnav.rbf.features, dense)
# --------------------------------------------------------------------------------------------


def rbf_features(centres, sigmas, threshold, x, centre0=None):
    """Dense thresholded normalised features phi(x) over the full grid (float32).

    centres: list of float32 per-dimension centre arrays; sigmas: python floats.
    """
    gs = [np.exp(F32(-0.5) * np.square((x[d] - c) / F32(s))) for d, (c, s) in enumerate(zip(centres, sigmas))]
    a = gs[0]
    for g in gs[1:]:
        a = (a[:, None] * g[None, :]).reshape(-1)
    if centre0 is not None:
        sig = np.asarray(sigmas, F32)
        a = a.copy()
        a[0] = np.exp(F32(-0.5) * np.sum(np.square((x - centre0) / sig)))
    s = np.sum(a)
    phi = a / s if s > 0 else a
    if threshold > 0:
        phi = np.where(phi < F32(threshold), F32(0), phi)
    return phi.astype(F32, copy=False)


def _clip(x, lo, hi):
    return np.minimum(np.maximum(x, lo), hi)


# --------------------------------------------------------------------------------------------
# The agent
# --------------------------------------------------------------------------------------------


class NumpyAgent:
    """One seed of Algorithm 2 in NumPy: call :meth:`step` once per control step."""

    def __init__(self, static, params):
        st = static
        if st.critic_opt[0] != "sgd" or st.actor_opt[0] != "sgd":
            raise NotImplementedError("the NumPy baseline implements the sgd optimizer only")
        self.static = st
        from lmnav.params import TRACED, get

        # the traced numbers by their config keys ("exploration.zeta", "reward.radius", ...)
        self.p = {k: F32(np.asarray(get(params, k))) for k in TRACED}
        self.critic_lr, self.actor_lr = self.p["learning.critic_lr"], self.p["learning.actor_lr"]
        g = st.grid
        self.centres = [np.asarray(c, F32) for c in g.centres]
        self.sigmas = list(g.sigmas)
        self.threshold = g.threshold
        self.N, self.D = g.size, g.dims
        self.nph, self.nl = len(st.seq), len(st.lm_xy)
        self.seq = np.asarray(st.seq, np.int64)
        self.lm_xy = np.array(st.lm_xy, np.float64).astype(F32)
        self.lm_dz = np.array(st.lm_dz, np.float64).astype(F32)
        self.ranges = np.asarray(st.rays.ranges, F32)
        self.ray_off = np.asarray(st.rays.offsets, F32)
        self.ray_ang = np.asarray(st.rays.angles, F32)
        self.groups = st.rays.groups
        self.reset_mask = np.asarray(st.bearing_reset, bool)
        self.boxes = _obstacle_arrays(st.obstacles)
        self.n_noise = n_noise(st)
        self.key = None
        self.history: list[dict] = []
        self._init_state()

    # -- state ------------------------------------------------------------------------------
    def _init_state(self):
        st, N, D, nph, nl = self.static, self.N, self.D, self.nph, self.nl
        self.x, self.y, self.psi = self._start_pose()
        self.drive = F32(0)  # drive level of the speed lag (0 = at rest)
        self.omega = F32(0)  # yaw rate of the turn lag (0 = at rest)
        self.noise = np.zeros(self.n_noise, F32)
        self.comp = np.zeros((nl, 2), F32)
        self.bearing = np.zeros(nl, F32)
        self.dist_f = np.zeros(nl, F32)
        self.rays = np.zeros(len(self.groups), F32)
        self.w = np.zeros((2, N), F32)
        self.pend = np.zeros((2, N), F32)
        self.centre0 = st.grid.centre_of(0).astype(F32)
        self.cand = np.zeros(D, F32)
        self.cand_set = False
        self.x_prev = np.zeros(D, F32)
        self.phi_prev = np.zeros(N, F32)
        self.v_prev = self.e_prev = self.u_prev = self.r_prev = F32(0)
        self.phi_expl = F32(0)
        self.vmax = np.full(nph, self.p["exploration.vmax_init"], F32)
        self.vmin = np.full(nph, self.p["exploration.vmin_init"], F32)
        self.ico_w1, self.ico_locked, self.ico_index, self.ico_old, self.ico_out = F32(0), False, 0, F32(0), F32(0)
        self.theta_prev = np.zeros(nl, F32)
        self.sd = self.counter = self.phase_steps = self.stepnumber = 0
        self.epoch = st.first_epoch
        self.explore_on = np.ones(nph, bool)
        self.final = self.reset_pending = False
        self.motor_u, self.motor_go = F32(0), F32(0)
        self.converged, self.trials, self.diverged = False, -1, False
        self.total_steps = self.trial_gated = self.trial_samples = 0

    def _start_pose(self, reset: bool = False):
        x, y, h = self.static.reset_pose if reset else self.static.start
        return F32(x), F32(y), F32(math.radians(h))

    @classmethod
    def fresh(cls, static, params, rng: np.random.Generator) -> "NumpyAgent":
        """A new run with NumPy randomness (Phi_0 = s0 * gaussian12)."""
        ag = cls(static, params)
        ag.phi_expl = F32(ag.p["exploration.s0"] * _gaussian12(rng))
        return ag

    @classmethod
    def from_jax_state(cls, static, params, s) -> "NumpyAgent":
        """Copy one lane of a ``lmnav.loop.LoopState`` (unbatched leaves) with the kinematic body."""
        ag = cls(static, params)
        a, t, sn, b = s.agent, s.task, s.sensors, s.body
        f = lambda v: F32(np.asarray(v))  # noqa: E731
        arr = lambda v: np.array(v, F32)  # noqa: E731
        ag.key = s.key
        ag.x, ag.y, ag.psi = f(b.x), f(b.y), f(b.psi)
        ag.noise, ag.comp, ag.bearing, ag.dist_f, ag.rays = arr(sn.noise), arr(sn.comp), arr(sn.bearing), arr(
            sn.dist_f), arr(sn.rays)
        ag.w, ag.pend = arr(a.w), arr(a.pend)
        ag.critic_lr = f(a.opt_c.hyperparams["learning_rate"])
        ag.actor_lr = f(a.opt_a.hyperparams["learning_rate"])
        ag.centre0, ag.cand, ag.cand_set = arr(a.centre0), arr(a.cand), bool(a.cand_set)
        ag.x_prev = arr(a.x_prev)
        idx = np.asarray(a.idx_prev)
        if idx.shape[0]:  # window features -> dense
            dense = np.zeros(ag.N, F32)
            np.add.at(dense, idx, arr(a.phi_prev))
            ag.phi_prev = dense
        else:
            ag.phi_prev = arr(a.phi_prev)
        ag.v_prev, ag.e_prev, ag.r_prev, ag.phi_expl = f(a.v_prev), f(a.e_prev), f(a.r_prev), f(a.expl.phi)
        ag.u_prev = f(getattr(a, "u_prev", 0.0))
        ag.vmax, ag.vmin = arr(a.expl.vmax), arr(a.expl.vmin)
        ag.ico_w1, ag.ico_locked, ag.ico_index = f(a.ico.w1), bool(a.ico.locked), int(a.ico.index)
        ag.ico_old, ag.ico_out = f(a.ico.old_input), f(a.ico.out)
        ag.theta_prev = arr(a.theta_prev)
        for name in ("sd", "counter", "phase_steps", "stepnumber", "epoch", "trials", "total_steps",
                     "trial_gated", "trial_samples"):
            setattr(ag, name, int(getattr(t, name)))
        for name in ("final", "reset_pending", "converged", "diverged"):
            setattr(ag, name, bool(getattr(t, name)))
        ag.explore_on = np.array(t.explore_on, bool)
        ag.motor_u, ag.motor_go = f(t.motor_u), f(t.motor_go)
        return ag

    def done(self) -> bool:
        return self.converged or self.diverged or self.epoch >= self.static.epoch_cap

    def needs_trial_start(self) -> bool:
        """The next step begins with a trial start (and so consumes a ``gaussian_seed``)."""
        return self.reset_pending and not self.done()

    # -- one control step -------------------------------------------------------------------
    def step(self, rand_control, gaussian_seed=None) -> dict:
        """trial_start (if the previous step ended a trial) then control; returns the metrics."""
        if self.needs_trial_start():
            if gaussian_seed is None:
                raise ValueError("this step starts a trial: pass gaussian_seed")
            self.trial_start(gaussian_seed)
        return self.control(np.asarray(rand_control, F32))

    def step_jax_rng(self) -> dict:
        """One step with the draws the JAX kernel takes from this agent's key (from_jax_state)."""
        self.key, rnd, gauss = jax_draws(self.static, self.key, self.needs_trial_start())
        return self.step(rnd, gauss)

    def step_numpy_rng(self, rng: np.random.Generator) -> dict:
        """One step with NumPy randomness (the stand-alone baseline)."""
        gauss = _gaussian12(rng) if self.needs_trial_start() else None
        if gauss is not None and _two_evaluations(self.static):
            gauss = (gauss, _gaussian12(rng))
        return self.step(rng.random(self.n_noise + 24, dtype=F32), gauss)

    def trial_start(self, gaussian_seed):
        st, p, nph = self.static, self.p, self.nph
        rp = self.reset_pending and not self.done()
        if not rp:
            return
        was_test = (self.epoch % st.test_every) == 0
        new_epoch = self.epoch + 1
        on_after = np.zeros(nph, bool) if self.final else (np.arange(nph) >= self.sd)
        tested = was_test
        if tested:
            self.explore_on = on_after.copy()
        conv_now = tested and not on_after.any()
        apply = not st.online
        if st.skip_first_trial:
            apply = apply and self.epoch != st.first_epoch
        if getattr(st, "sequential_replay", False):  # the shadow weights hold the in-order replay
            if apply:
                self.w = self.pend.copy()
        elif apply:  # sgd: w <- w + lr * sum of the trial's increments
            self.w = np.stack([self.w[0] + self.critic_lr * self.pend[0], self.w[1] + self.actor_lr * self.pend[1]])
        if st.centre_quirk and self.epoch == st.first_epoch and self.cand_set:
            self.centre0 = self.cand.copy()
        gated = F32(self.trial_gated) / F32(max(self.trial_samples, 1))
        self.history.append(dict(epoch=self.epoch, steps=self.stepnumber, reached=self.sd, test=was_test,
                                 w1=self.ico_w1, wa_absmax=F32(np.max(np.abs(self.w[1]))), gated=gated))
        self.pend = self.w.copy() if getattr(st, "sequential_replay", False) else np.zeros_like(self.pend)
        self.x_prev = np.zeros_like(self.x_prev)
        self.phi_prev = np.zeros_like(self.phi_prev)
        if st.reset_value_prev:
            self.v_prev = F32(0)
        self.e_prev = self.u_prev = self.r_prev = F32(0)
        g_extra = None
        if isinstance(gaussian_seed, tuple):
            gaussian_seed, g_extra = gaussian_seed
        self.phi_expl = F32(p["exploration.s0"] * F32(gaussian_seed))
        if _two_evaluations(st):  # the NIMM reset branch's extra evaluation (phase 0, same V_{t-1})
            _, self.phi_expl, self.vmax[0], self.vmin[0], _ = self._explore(
                self.phi_expl, F32(g_extra), p["exploration.value_scale"] * self.v_prev, 0)
        self.sd = self.counter = self.phase_steps = self.stepnumber = 0
        self.final = self.reset_pending = False
        self.epoch = new_epoch
        if conv_now and not self.converged:
            self.trials = new_epoch
        self.converged = self.converged or conv_now
        self.diverged = self.diverged or not bool(np.all(np.isfinite(self.w)))
        self.trial_gated = self.trial_samples = 0
        self.bearing = np.where(self.reset_mask, F32(0), self.bearing)
        if self.static.distance_filter_reset:
            self.dist_f = np.zeros_like(self.dist_f)
        self.rays = np.zeros_like(self.rays)

    def _sense(self, u_noise):
        """Sensors (lmnav.envs.sensors.update): returns theta~, d, d~, rays."""
        st, p = self.static, self.p
        x, y, psi = self.x, self.y, self.psi
        # landmark channels
        dx, dy = self.lm_xy[:, 0] - x, self.lm_xy[:, 1] - y
        c, s = np.cos(psi), np.sin(psi)
        fwd = c * dx + s * dy
        left = -s * dx + c * dy
        if st.kind == "nimm":
            norm = np.sqrt(fwd * fwd + left * left + self.lm_dz * self.lm_dz)
            raw = np.stack([fwd * norm, -left * norm], -1)
        else:
            raw = np.stack([fwd, left], -1)
        # rays
        cp, sp = np.cos(psi), np.sin(psi)
        ox = x + cp * self.ray_off[:, 0] - sp * self.ray_off[:, 1]
        oy = y + sp * self.ray_off[:, 0] + cp * self.ray_off[:, 1]
        th = psi + self.ray_ang
        lengths = cast_rays(self.boxes, np.stack([ox, oy], -1), np.stack([np.cos(th), np.sin(th)], -1), self.ranges,
                            st.ray_inside)
        ray_vals = np.maximum(F32(0), (self.ranges - lengths) / self.ranges)
        # noise, bearings, distances, low-passes
        n = self.nl
        self.noise = p["robot.noise_coef"] * self.noise + np.sqrt(F32(1) - p["robot.noise_coef"]) * p["robot.noise"] * u_noise
        ch = raw + self.noise[:2 * n].reshape(n, 2)
        if st.kind == "nimm":
            theta = np.arctan2(ch[:, 1], ch[:, 0])
            d = F32(0.001) * np.sqrt(ch[:, 0] ** 2 + ch[:, 1] ** 2)
        else:
            cf = p["sensors.component_filter"]
            self.comp = cf * self.comp + (F32(1) - cf) * ch
            theta = np.arctan2(self.comp[:, 1], self.comp[:, 0])
            d = F32(0.1) * np.sqrt(self.comp[:, 0] ** 2 + self.comp[:, 1] ** 2)
        bf, df, rf = p["sensors.bearing_filter"], p["sensors.distance_filter"], p["sensors.ray_filter"]
        self.bearing = bf * self.bearing + (F32(1) - bf) * theta
        self.dist_f = df * self.dist_f + (F32(1) - df) * d
        rv = ray_vals + self.noise[2 * n:]
        sums = np.array([sum(rv[i] for i in g) for g in self.groups], F32)
        self.rays = rf * self.rays + (F32(1) - rf) * sums
        return self.bearing.copy(), d, self.dist_f.copy(), self.rays.copy()

    def _ico(self, d, theta, theta_prev, sd, test, evaluate):
        """lmnav.learner.ico.step: returns (out, learned)."""
        st, p = self.static, self.p
        enabled = p["ico.enabled"] > 0.5
        in_p = d < p["ico.predictive_range"]
        any_in = bool(np.any(in_p)) and bool(enabled)
        dm = np.where(in_p, d, F32(np.inf))
        idx = int(np.argmin(dm))
        dn, th = dm[idx], theta[idx]
        ath = np.abs(th)
        near = any_in and dn < p["ico.lock_range"]
        if st.ico_lock_release == "out_of_range":
            locked = (self.ico_locked or near) and any_in
        elif st.ico_lock_release == "index_change":
            changed = any_in and idx != self.ico_index
            locked = (self.ico_locked and not changed) or near
        else:  # index_or_out: a changed nearest index, or none within P, releases
            changed = (not any_in) or idx != self.ico_index
            locked = ((self.ico_locked and not changed) or near) and any_in
        active = any_in and not locked
        reflex = F32(1) if dn < p["ico.reflex_range"] else F32(0)
        out = F32(st.bearing_sign) * np.sign(th) * (self.ico_w1 * ath + p["ico.w0"] * ath * reflex)
        out = _clip(out, -p["ico.clip"], p["ico.clip"]) if active else F32(0)
        old = np.abs(theta_prev[idx]) if st.ico_old_input == "same_landmark" else self.ico_old
        learn = active and dn < p["ico.reflex_range"] and ath > p["ico.theta_min"] and idx >= sd and bool(self.explore_on[idx])
        if not st.ico_learn_in_test:
            learn = learn and not test
        if st.ico_learn_gate == "current_phase":
            learn = learn and bool(self.explore_on[min(sd, len(self.explore_on) - 1)])
        if st.ico_rule == "abs":
            dw = p["ico.mu"] * np.abs(ath - old) * ath
        else:
            dw = p["ico.mu"] * ath * (ath - old)
        if evaluate:
            if learn:
                self.ico_w1 = F32(self.ico_w1 + dw)
            self.ico_locked = bool(locked)
            if any_in:
                self.ico_index, self.ico_old = idx, F32(ath)
            self.ico_out = F32(out)
        return self.ico_out, bool(learn and evaluate)

    def _explore(self, phi_prev, g, v, ph):
        """lmnav.learner.exploration.step on phase ph: returns (eps, Phi_t, Vmax', Vmin', m)."""
        st, p = self.static, self.p
        vmax_p, vmin_p = self.vmax[ph], self.vmin[ph]
        nmax, nmin = np.maximum(vmax_p, v), np.minimum(vmin_p, v)
        hi_, lo_ = (nmax, nmin) if st.expl_update_before else (vmax_p, vmin_p)
        v1, v0 = p["exploration.v1_scale"] * hi_, p["exploration.v0_scale"] * lo_
        den = v1 - v0
        if not np.abs(den) > 1e-12:
            den = F32(1e-12)
        m = _clip((v1 - v) / den, F32(0), F32(1))
        k = _clip(p["exploration.gain"] * m, p["exploration.gain_min"], F32(1)) if p["exploration.gain_min"] >= 0 else p["exploration.gain"]
        phi = g if st.expl_white else (F32(1) - k) * g + k * phi_prev
        amp = m * m if st.expl_form == "eq10" else m
        eps = _clip(p["exploration.zeta"] * amp * phi, -p["exploration.clip"], p["exploration.clip"])
        return eps, phi, nmax, nmin, m

    def control(self, rnd) -> dict:
        st, p, nph, nn = self.static, self.p, self.nph, self.n_noise
        act = not self.done()
        g = np.sum(rnd[nn:nn + 12]) - F32(6.0)
        g_seed = np.sum(rnd[nn + 12:]) - F32(6.0)
        pose = np.array([self.x, self.y, self.psi], F32)
        # 1. sense
        theta, d, d_f, rays = self._sense(F32(2.0) * rnd[:nn] - F32(1.0))
        # 2. input
        sd = self.sd
        vals = []
        for (signal, li), scale in zip(st.inputs, st.input_scale):
            v = (F32(sd) if signal == "subgoal" else
                 theta[li] if signal == "bearing" else d[li] if signal == "distance" else d_f[li])
            vals.append(v if scale == 1.0 else F32(scale) * v)
        x = np.array(vals, F32)
        phase_steps = self.phase_steps + 1
        stepnumber = self.stepnumber
        # 3. failure
        d_seq = d[self.seq]
        exempt = bool(np.any(d_seq < p["reward.failure_exempt_radius"]))
        ray_fail = bool(np.any(rays > p["reward.failure_threshold"])) and not exempt
        failure = self.final or phase_steps > st.phase_timeout or ray_fail or stepnumber + 1 > st.trial_step_cap
        # 5. reward
        final = self.final
        cur = min(sd, nph - 1)
        punish = bool(np.any(rays > p["reward.punish_threshold"]))
        advance = not punish and self.counter > st.reward_steps and not final
        inside = not punish and not advance and not final and d_seq[cur] < p["reward.radius"]
        r = -p["reward.punishment"] if punish else F32(1.0) if inside else F32(0.0)
        counter = 0 if advance else self.counter + int(inside)
        sd = sd + int(advance)
        final = final or (advance and sd >= nph)
        if advance:
            phase_steps = 0
        phi_expl = F32(p["exploration.s0"] * g_seed) if advance else self.phi_expl
        ph = min(sd, nph - 1)
        # 6. ICO
        test = (self.epoch % st.test_every) == 0
        evaluate = act
        if st.ico_blackout > 0:
            evaluate = evaluate and stepnumber > st.ico_blackout and not failure
        ico_out, ico_learned = self._ico(d_seq, theta[self.seq], self.theta_prev[self.seq], sd, test, evaluate)
        # 7. network, exploration, bind
        c0 = self.centre0 if st.centre_quirk else None
        phi = rbf_features(self.centres, self.sigmas, self.threshold, x, c0)
        out = self.w @ phi
        v_t = out[0]
        a_t = _clip(out[1], -p["learning.actor_clip"], p["learning.actor_clip"])
        eps, phi_expl, nmax, nmin, m = self._explore(phi_expl, g, p["exploration.value_scale"] * self.v_prev, ph)
        ico_active = ico_out != 0
        even = (self.epoch % 2) == 0
        explore_only = even if st.parity == "code" else not even
        if test or not self.explore_on[ph]:
            u = a_t
        elif explore_only or ico_active:
            u = ico_out if ico_active else _clip(eps, -p["bind.explore_only_clip"], p["bind.explore_only_clip"])
        else:
            u = a_t + _clip(eps, -p["bind.explore_add_clip"], p["bind.explore_add_clip"])
        u_raw = F32(u)
        u = F32(_clip(u, -p["bind.final_clip"], p["bind.final_clip"]))
        # the actor sample: u - a, or clip(u_raw - a, +-sample_clip) (learning.sample_clip, Exp. 4)
        e_t = (_clip(u_raw - a_t, -p["learning.sample_clip"], p["learning.sample_clip"]) if st.sample_unclipped
               else u - a_t)
        # 8. learning sample
        learn = not failure and stepnumber >= st.learn_from_step and act
        r_td = self.r_prev if st.td_previous_reward else r
        delta = r_td + p["learning.gamma"] * v_t - self.v_prev
        delta_p = r_td + v_t - self.v_prev
        inc_c = (delta if learn else F32(0)) * self.phi_prev
        gated = learn and delta_p > 0
        inc_a = (self.e_prev if gated else F32(0)) * self.phi_prev
        if st.online:
            if learn:
                self.w = np.stack([self.w[0] + self.critic_lr * inc_c, self.w[1] + self.actor_lr * inc_a])
                self.diverged = self.diverged or not bool(np.all(np.isfinite(self.w)))
        elif getattr(st, "sequential_replay", False):
            # replay the sample at once against the shadow weights pend (the in-order replay)
            sh = self.pend @ self.phi_prev
            delta_s = r_td + p["learning.gamma"] * v_t - sh[0]
            e_s = self.u_prev - _clip(sh[1], -p["learning.actor_clip"], p["learning.actor_clip"])
            self.pend[0] += p["learning.critic_lr"] * ((delta_s if learn else F32(0)) * self.phi_prev)
            self.pend[1] += p["learning.actor_lr"] * (e_s if gated else F32(0)) * self.phi_prev
        else:
            self.pend[0] += inc_c
            self.pend[1] += inc_a
        # 9. motor command
        motor_on = not failure and stepnumber >= st.motor_hold_steps
        motor_u = u if motor_on else self.motor_u
        motor_go = F32(0) if final else F32(1) if motor_on else self.motor_go
        # 10. store for the next step
        if learn and not self.cand_set:
            self.cand = self.x_prev.copy()
        self.cand_set = self.cand_set or learn
        self.x_prev, self.phi_prev, self.v_prev, self.e_prev, self.r_prev = x, phi, F32(v_t), F32(e_t), r
        self.u_prev = u
        self.phi_expl = F32(phi_expl)
        self.vmax[ph], self.vmin[ph] = nmax, nmin
        self.theta_prev = theta
        # 11. move, or teleport on failure
        if failure:
            self.x, self.y, self.psi = self._start_pose(reset=True)
            self.drive, self.omega = F32(0), F32(0)
        else:
            self._move(motor_u, motor_go)
        self.sd, self.counter, self.phase_steps, self.stepnumber = sd, counter, phase_steps, stepnumber + 1
        self.final, self.reset_pending, self.motor_u, self.motor_go = final, failure, F32(motor_u), F32(motor_go)
        self.total_steps += int(act)
        self.trial_gated += int(gated)
        self.trial_samples += int(learn)
        return dict(u=u, a=F32(a_t), v=F32(v_t), eps=F32(eps), ico=F32(ico_out), r=r, delta=F32(delta), m=F32(m),
                    x=x, pose=pose, failure=failure, learn=learn, ico_learned=ico_learned,
                    delta_p=F32(delta_p), inc_c=inc_c, inc_a=inc_a)

    def _move(self, u, go):
        p, st = self.p, self.static
        g = go
        if st.speed_lag:  # g' = (go - g) / tau over the step: its mean drives, its end is kept
            a = F32(np.exp(F32(-st.dt) / p["robot.speed_lag"]))
            g = F32(go + (self.drive - go) * (p["robot.speed_lag"] / F32(st.dt)) * (F32(1) - a))
            self.drive = F32(go + (self.drive - go) * a)
        v = p["robot.speed"] * (F32(1) - p["robot.speed_drop"] * np.abs(u)) * g
        om = -p["robot.turn_rate"] * u * g
        if st.turn_lag:  # omega' = (cmd - omega) / tau_w over the step: its mean turns, its end is kept
            a = F32(np.exp(F32(-st.dt) / p["robot.turn_lag"]))
            om, self.omega = (F32(om + (self.omega - om) * (p["robot.turn_lag"] / F32(st.dt)) * (F32(1) - a)),
                              F32(om + (self.omega - om) * a))
        nx = self.x + v * np.cos(self.psi) * F32(st.dt)
        ny = self.y + v * np.sin(self.psi) * F32(st.dt)
        psi = F32(self.psi + om * F32(st.dt))
        d = F32(st.contact_depth)  # the collision disc sits d behind the centre along the heading

        def disc(x, y, h):
            return (x, y) if not st.contact_depth else (F32(x - d * np.cos(h)), F32(y - d * np.sin(h)))

        if st.contact_turn:
            wx, wy, touching = inward_normal(self.boxes, *disc(nx, ny, psi), st.body_radius)
            if touching:
                sin_phi = F32(np.cos(self.psi) * wy - np.sin(self.psi) * wx)
                psi = F32(psi + p["robot.contact_turn_rate"] * sin_phi * go * F32(st.dt))
        (x0, y0), (x1, y1) = disc(self.x, self.y, self.psi), disc(nx, ny, psi)
        if st.collision == "slide":
            sx, sy = slide(self.boxes, x0, y0, x1, y1, st.body_radius)
        elif not collides(self.boxes, x1, y1, st.body_radius):
            sx, sy = F32(x1), F32(y1)
        else:
            sx, sy = x0, y0
        if st.contact_depth:
            sx, sy = F32(sx + d * np.cos(psi)), F32(sy + d * np.sin(psi))
        self.x, self.y = sx, sy
        self.psi = psi


def _gaussian12(rng: np.random.Generator):
    return F32(np.sum(rng.random(12, dtype=F32)) - F32(6.0))
