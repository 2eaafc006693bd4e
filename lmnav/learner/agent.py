"""The learner of Algorithm 2 as one unit, apart from the environment (optax-shaped).

    agent = Agent(static)
    state = agent.init(key, params)                                   # AgentState
    out, state = agent.step(state, percept, sched, g, g_seed, params)  # every control step
    state, key = agent.end_trial(state, key, ended, epoch, params)     # where a trial has ended

``step`` is spec §1.5 steps 6-8 and 10: the ICO unit, V_t and a_t from the RBF features, the
exploration eps_t, Algorithm 1 (bind) -> u_t, the learning sample (x_{t-1}, delta_t, delta'_t,
e_{t-1}) in the configured update mode (batch: accumulated into the pending increments; online:
applied at once; sequential replay: replayed against the shadow weights), and the memory of the
step for the next one. ``end_trial`` is step 4's learner half: the batch weight update through
the optax transformations (unless online), the centre quirk, and the per-trial resets of the
value memory and of the exploration unit.

The environment's reading (:mod:`lmnav.envs.nav`) and the learner's schedule (epoch, test
trials, the phases that still explore: :class:`lmnav.loop.TaskState`) come in as arguments.
"""

from __future__ import annotations

import os
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lmnav import rbf, traced
from lmnav.learner import actor, critic, exploration, ico as ico_mod, policy, window_kernel

F32 = jnp.float32
I32 = jnp.int32

# False (default): the feature-window update is a scatter-add and the per-phase extrema a scatter.
# True: both scatter-free (a block read-add-write, a select): the same values in isolation, but on
# XLA:CPU the surrounding fusions then round differently (FMA contraction follows the fusion), so
# the CPU statistics would change in the last bits; read when a step is traced (LMNAV_WINDOW_BLOCK=1,
# experiments.latency's "block" variant). Measured in docs/benchmarks_latency.md.
SCATTER_WINDOW = os.environ.get("LMNAV_WINDOW_BLOCK", "") not in ("1", "true", "yes")

# None (default): window_kernel.enabled() decides when an Agent is built (on a GPU the window's
# features, readout and increment add are two Pallas kernels, lmnav.learner.window_kernel; on the
# CPU XLA ops; LMNAV_PALLAS=0/1 overrides). True / False force it (experiments.latency's variants).
# Measured in docs/benchmarks_latency.md.
PALLAS: bool | None = None


def tree_where(c, a, b):
    return jax.tree_util.tree_map(lambda x, y: jnp.where(c, x, y), a, b)


@struct.dataclass
class LearningParams:
    """The critic's and actor's traced parameters (``params.learning``; config section ``learning``)."""

    section: ClassVar[str] = "learning"
    gamma: jnp.ndarray = traced.field()
    critic_lr: jnp.ndarray = traced.field(alias="lambda")
    actor_lr: jnp.ndarray = traced.field(alias="eta")
    actor_clip: jnp.ndarray = traced.field(none=float("inf"))  # |a| <= actor_clip
    sample_clip: jnp.ndarray = traced.field(none=float("inf"))  # e = clip(u_unclipped - a, +-c) (Exp. 4)


@struct.dataclass
class AgentState:
    w: jnp.ndarray  # (2, N): row 0 critic V, row 1 actor a
    opt_c: object  # optax state of the critic transformation
    opt_a: object  # optax state of the actor transformation
    pend: jnp.ndarray  # (2, N) batch mode: increments of the current trial (frozen_sum) or the
    #                    shadow weights receiving the in-order replay (sequential); unused online
    centre0: jnp.ndarray  # (D,) centre of unit 0 (overwritten once: library quirk)
    cand: jnp.ndarray  # (D,) input of the first stored sample
    cand_set: jnp.ndarray  # bool
    x_prev: jnp.ndarray  # (D,)
    phi_prev: jnp.ndarray  # features of x_prev: (N,) dense, or (W,) values at idx_prev
    idx_prev: jnp.ndarray  # (W,) int32 unit indices of phi_prev (window mode), (0,) dense
    v_prev: jnp.ndarray
    e_prev: jnp.ndarray
    u_prev: jnp.ndarray  # u_{t-1}: the action taken (the actor's target in sequential replay)
    r_prev: jnp.ndarray
    expl: exploration.State  # the exploration unit's: Phi and the per-phase running extrema
    ico: ico_mod.ICOState  # the ICO unit's
    theta_prev: jnp.ndarray  # (n_landmarks,) previous step's theta~


class Percept(NamedTuple):
    """What the agent gets from the environment in one control step (:mod:`lmnav.envs.nav`)."""

    x: jnp.ndarray  # the RL input x_t
    theta: jnp.ndarray  # (n_landmarks,) low-passed bearings
    d_seq: jnp.ndarray  # (n_phases,) distances to the subgoals in order
    r: jnp.ndarray  # reward of this step
    advance: jnp.ndarray  # the phase switched on this step
    sd: jnp.ndarray  # subgoal index after the reward update
    failure: jnp.ndarray  # the trial ends on this step


class Schedule(NamedTuple):
    """The learner's schedule at this step (from :class:`lmnav.loop.TaskState`)."""

    act: jnp.ndarray  # the lane is still running
    stepnumber: jnp.ndarray  # steps since the trial started
    epoch: jnp.ndarray  # E
    explore_on: jnp.ndarray  # (n_phases,) bool
    diverged: jnp.ndarray


class StepOut(NamedTuple):
    u: jnp.ndarray  # the action (after the final clip)
    a: jnp.ndarray
    v: jnp.ndarray
    eps: jnp.ndarray
    ico: jnp.ndarray
    delta: jnp.ndarray
    m: jnp.ndarray
    learn: jnp.ndarray  # a learning sample was stored
    gated: jnp.ndarray  # ... and passed the CACLA gate
    ico_learned: jnp.ndarray
    diverged: jnp.ndarray


def optimizers(static):
    name_c, m_c, b1_c, b2_c, eps_c = static.critic_opt
    name_a, m_a, b1_a, b2_a, eps_a = static.actor_opt
    return (actor.make_optimizer(name_c, m_c, b1_c, b2_c, eps_c), actor.make_optimizer(name_a, m_a, b1_a, b2_a, eps_a))


def windowed(static) -> bool:
    return rbf.window_supported(static.grid)


class Agent:
    """The learner of one task (a :class:`lmnav.params.Static`): init / step / end_trial."""

    def __init__(self, static):
        self.static = static
        self.tx_c, self.tx_a = optimizers(static)
        self.seq = jnp.asarray(np.array(static.seq), I32)
        self.windowed = windowed(static)
        self.plain_sgd = all(o[0] == "sgd" for o in (static.critic_opt, static.actor_opt))
        self.phases = jnp.arange(static.n_phases)  # (a select at phase ph: no scatter in the step)
        self.pallas = self.windowed and (window_kernel.enabled() if PALLAS is None else PALLAS)

    def init(self, key, params) -> AgentState:
        st, p = self.static, params
        n, dims, nph, nl = st.grid.size, st.grid.dims, st.n_phases, st.n_landmarks
        w = jnp.zeros((2, n), F32)
        nw = rbf.window_size(st.grid) if self.windowed else n
        return AgentState(
            w=w,
            opt_c=actor.init_opt_state(self.tx_c, w[0], p.learning.critic_lr),
            opt_a=actor.init_opt_state(self.tx_a, w[1], p.learning.actor_lr),
            pend=jnp.zeros((2, n), F32),
            centre0=jnp.asarray(st.grid.centre_of(0)),
            cand=jnp.zeros((dims,), F32),
            cand_set=jnp.zeros((), bool),
            x_prev=jnp.zeros((dims,), F32),
            phi_prev=jnp.zeros((nw,), F32),
            idx_prev=jnp.zeros((nw if self.windowed else 0,), I32),
            v_prev=jnp.zeros((), F32),
            e_prev=jnp.zeros((), F32),
            u_prev=jnp.zeros((), F32),
            r_prev=jnp.zeros((), F32),
            expl=exploration.init(key, nph, p.exploration),
            ico=ico_mod.init(),
            theta_prev=jnp.zeros((nl,), F32),
        )

    # -- the RBF network ------------------------------------------------------------------------
    def features(self, x, centre0):
        """(idx, phi): the window of non-zero features (exact, fast) or (None, dense phi)."""
        c0 = centre0 if self.static.centre_quirk else None
        if self.windowed:
            return rbf.window_features(self.static.grid, x, c0)
        return None, rbf.features(self.static.grid, x, c0)

    def readout(self, w, idx, phi):
        """(V, a) = w @ phi for w of shape (2, N)."""
        if idx is None:
            return w @ phi
        return rbf.lane_sum(w[:, idx] * phi[None, :], axis=-1)

    def accumulate(self, pend, idx, inc):
        """pend (2, N) += inc (2, W or N) at the feature indices.

        The window (:func:`rbf.window_features`) is a contiguous block of the grid (3 centres per
        dimension, starting at the unit ``idx[0]``) plus unit 0, so the update is one block
        read-add-write and one add at unit 0: the same additions as a scatter-add at the W
        indices, without the scatter (XLA:CPU expands a scatter into a loop over its W x lanes
        elements, which was most of a CPU control step).
        """
        if idx is None:
            return pend + inc
        if SCATTER_WINDOW:
            return pend.at[:, idx].add(inc)
        shape = self.static.grid.shape
        blk = tuple(min(3, n) for n in shape)
        strides = [int(np.prod(shape[d + 1:])) for d in range(len(shape))]
        start = [jnp.asarray(0, I32)] + [(idx[0] // s) % n for s, n in zip(strides, shape)]
        g = pend.reshape((pend.shape[0],) + shape)
        cur = jax.lax.dynamic_slice(g, start, (pend.shape[0],) + blk)
        nb = int(np.prod(blk))
        # the barrier keeps the increment's products out of the add's fusion: fused, XLA would
        # contract them into FMAs and round differently from the scatter-add it replaces
        inc = jax.lax.optimization_barrier(inc)
        g = jax.lax.dynamic_update_slice(g, cur + inc[:, :nb].reshape(cur.shape), start)
        return g.reshape(pend.shape).at[:, 0].add(inc[:, nb])

    def put_phase(self, arr, ph, val):
        """arr.at[ph].set(val) as a select (no scatter in the step)."""
        if SCATTER_WINDOW:
            return arr.at[ph].set(val)
        return jnp.where(self.phases == ph, val, arr)

    # -- one control step -----------------------------------------------------------------------
    def step(self, ag: AgentState, pc: Percept, sc: Schedule, g, g_seed, p, gate=None):
        """-> (StepOut, AgentState). ``g``, ``g_seed``: this step's two Gaussians (the
        exploration's draw and its re-seed at a phase switch). With ``gate`` (a bool) the weight
        and increment arrays get -0.0 added where it is False (see :meth:`lmnav.loop._Kernel.control`)."""
        st, seq, nph = self.static, self.seq, self.static.n_phases

        def masked(x):
            return x if gate is None else jnp.where(gate, x, jnp.asarray(-0.0, x.dtype))
        failure, stepnumber, x, r = pc.failure, sc.stepnumber, pc.x, pc.r
        phi_expl = jnp.where(pc.advance, p.exploration.s0 * g_seed, ag.expl.phi)
        ph = jnp.minimum(pc.sd, nph - 1)
        # 6. ICO ------------------------------------------------------------------------------
        test = (sc.epoch % st.test_every) == 0
        evaluate = sc.act
        if st.ico_blackout > 0:
            evaluate = evaluate & (stepnumber > st.ico_blackout) & ~failure
        ico_out, ico_learned, ico_state = ico_mod.step(
            ag.ico, pc.d_seq, pc.theta[seq], ag.theta_prev[seq], pc.sd, sc.explore_on, test, evaluate, p.ico,
            sign=st.bearing_sign, lock_release=st.ico_lock_release, old_input=st.ico_old_input,
            learn_in_test=st.ico_learn_in_test, rule=st.ico_rule, gate=st.ico_learn_gate)
        # 7. network, exploration, bind ---------------------------------------------------------
        if self.pallas:
            idx, phi, out = window_kernel.features_readout(st.grid, x, ag.w, ag.centre0 if st.centre_quirk else None)
        else:
            idx, phi = self.features(x, ag.centre0)
            out = self.readout(ag.w, idx, phi)
        v_t = out[0]
        a_t = jnp.clip(out[1], -p.learning.actor_clip, p.learning.actor_clip)
        eps, phi_expl, vmx, vmn, m = exploration.step(
            phi_expl, g, p.exploration.value_scale * ag.v_prev, ag.expl.vmax[ph], ag.expl.vmin[ph], p.exploration,
            form=st.expl_form, update_before=st.expl_update_before, white=st.expl_white)
        u_raw = policy.bind_unclipped(a_t, eps, ico_out, ico_out != 0.0, test, ~sc.explore_on[ph], sc.epoch, p.bind,
                                      parity=st.parity)
        u = jnp.clip(u_raw, -p.bind.final_clip, p.bind.final_clip)
        # the actor sample e_t: u - a (u after the final clip), or (learning.sample_clip, Exp. 4)
        # clip(u - a, +-c) with u before the final clip
        e_t = jnp.clip(u_raw - a_t, -p.learning.sample_clip, p.learning.sample_clip) if st.sample_unclipped else u - a_t
        # 8. learning sample --------------------------------------------------------------------
        learn = ~failure & (stepnumber >= st.learn_from_step) & sc.act
        if not st.learn_in_test:
            learn = learn & ~test
        if not st.learn_when_explore_off:
            learn = learn & sc.explore_on[ph]
        r_td = ag.r_prev if st.td_previous_reward else r
        delta = critic.td_error(r_td, v_t, ag.v_prev, p.learning.gamma)
        delta_p = actor.cacla_value(r_td, v_t, ag.v_prev)
        inc_c = critic.increment(delta, ag.phi_prev, learn)
        inc_a, gated = actor.increment(delta_p, ag.e_prev, ag.phi_prev, learn)
        w, opt_c, opt_a, pend, diverged = ag.w, ag.opt_c, ag.opt_a, ag.pend, sc.diverged
        idx_prev = ag.idx_prev if self.windowed else None
        # the per-sample factors of phi_prev in inc_c, inc_a (what the Pallas window add takes)
        coef = jnp.stack([jnp.where(learn, delta, 0.0), jnp.where(gated, ag.e_prev, 0.0)]) if self.pallas else None
        if st.online and self.plain_sgd and idx_prev is not None:
            # plain SGD: w + lr * inc at the window's units only (the same arithmetic as the
            # optax sgd transformation applied to the dense increment, without touching all N)
            lr = jnp.stack([p.learning.critic_lr, p.learning.actor_lr])[:, None]
            if self.pallas:
                w = window_kernel.window_add(w, idx_prev, ag.phi_prev, coef, lr[:, 0], gate)
            else:
                w = self.accumulate(w, idx_prev, masked(lr * jnp.stack([inc_c, inc_a])))
            diverged = diverged | ~(jnp.all(jnp.isfinite(v_t)) & jnp.isfinite(a_t))
        elif st.online:
            inc = self.accumulate(jnp.zeros_like(pend), idx_prev, jnp.stack([inc_c, inc_a]))
            wc2, oc2 = actor.apply_increment(self.tx_c, w[0], opt_c, inc[0])
            wa2, oa2 = actor.apply_increment(self.tx_a, w[1], opt_a, inc[1])
            apply = learn if gate is None else learn & gate
            w = jnp.where(apply, jnp.stack([wc2, wa2]), w)
            opt_c, opt_a = tree_where(apply, oc2, opt_c), tree_where(apply, oa2, opt_a)
            diverged = diverged | ~jnp.all(jnp.isfinite(w))
        elif st.sequential_replay:
            # replay this sample now against the shadow weights (== the in-order replay at trial end)
            sh = self.readout(pend, idx_prev, ag.phi_prev)
            delta_s = r_td + p.learning.gamma * v_t - sh[0]  # target r + gamma V_t (frozen) minus the current V
            e_s = ag.u_prev - jnp.clip(sh[1], -p.learning.actor_clip, p.learning.actor_clip)
            inc_s = jnp.stack([p.learning.critic_lr * critic.increment(delta_s, ag.phi_prev, learn),
                               p.learning.actor_lr * jnp.where(gated, e_s, 0.0) * ag.phi_prev])
            pend = self.accumulate(pend, idx_prev, masked(inc_s))
        elif self.pallas:
            pend = window_kernel.window_add(pend, idx_prev, ag.phi_prev, coef, None, gate)
        else:
            pend = self.accumulate(pend, idx_prev, masked(jnp.stack([inc_c, inc_a])))
        # 10. store for the next step -----------------------------------------------------------
        agent = ag.replace(
            w=w, opt_c=opt_c, opt_a=opt_a, pend=pend,
            cand=jnp.where(learn & ~ag.cand_set, ag.x_prev, ag.cand), cand_set=ag.cand_set | learn,
            x_prev=x, phi_prev=phi, idx_prev=ag.idx_prev if idx is None else idx, v_prev=v_t, e_prev=e_t, u_prev=u,
            r_prev=r, ico=ico_state, theta_prev=pc.theta,
            expl=exploration.State(phi=phi_expl, vmax=self.put_phase(ag.expl.vmax, ph, vmx),
                                   vmin=self.put_phase(ag.expl.vmin, ph, vmn)))
        return StepOut(u=u, a=a_t, v=v_t, eps=eps, ico=ico_out, delta=delta, m=m, learn=learn, gated=gated,
                       ico_learned=ico_learned, diverged=diverged), agent

    # -- the end of a trial ---------------------------------------------------------------------
    def end_trial(self, ag: AgentState, key, ended, epoch, p):
        """-> (AgentState, key): where ``ended`` (a trial of epoch E has ended): the batch weight
        update (not online; not after the first trial with ``skip_first_trial``), the centre
        quirk, and the per-trial resets. ``key``: the loop's key, of which the re-seed of the
        exploration takes its draws (the rest is returned). The caller selects the result where
        ``ended`` (the resets are unconditional here)."""
        st = self.static
        apply = ended & jnp.asarray(not st.online)
        if st.skip_first_trial:
            apply = apply & (epoch != st.first_epoch)
        if st.sequential_replay:  # the shadow weights already hold the in-order replay
            w = jnp.where(apply, ag.pend, ag.w)
            oc, oa = ag.opt_c, ag.opt_a
        else:
            wc, oc = actor.apply_increment(self.tx_c, ag.w[0], ag.opt_c, ag.pend[0])
            wa, oa = actor.apply_increment(self.tx_a, ag.w[1], ag.opt_a, ag.pend[1])
            w = jnp.where(apply, jnp.stack([wc, wa]), ag.w)
        centre0 = ag.centre0
        if st.centre_quirk:
            centre0 = jnp.where(ended & (epoch == st.first_epoch) & ag.cand_set, ag.cand, centre0)
        key, k_seed = jax.random.split(key)
        v_prev = jnp.zeros((), F32) if st.reset_value_prev else ag.v_prev
        phi_expl, vmax, vmin = p.exploration.s0 * exploration.gaussian12(k_seed), ag.expl.vmax, ag.expl.vmin
        if st.reset_step_evaluations == 2:
            # exploration.reset_step_evaluations (Exp. 4): the NIMM reset branch evaluates the
            # exploration once more after the re-seed, on phase 0 with the same V_{t-1}/100 as the
            # step's own evaluation: Phi advances one extra step with a fresh Gaussian
            key, k_extra = jax.random.split(key)
            _, phi_expl, vmx0, vmn0, _ = exploration.step(
                phi_expl, exploration.gaussian12(k_extra), p.exploration.value_scale * v_prev, vmax[0], vmin[0], p.exploration,
                form=st.expl_form, update_before=st.expl_update_before, white=st.expl_white)
            vmax, vmin = vmax.at[0].set(vmx0), vmin.at[0].set(vmn0)
        agent = ag.replace(
            w=w, opt_c=tree_where(apply, oc, ag.opt_c), opt_a=tree_where(apply, oa, ag.opt_a),
            pend=w if st.sequential_replay else jnp.zeros_like(ag.pend), centre0=centre0,
            x_prev=jnp.zeros_like(ag.x_prev), u_prev=jnp.zeros((), F32),
            phi_prev=jnp.zeros_like(ag.phi_prev), e_prev=jnp.zeros((), F32),
            v_prev=v_prev, r_prev=jnp.zeros((), F32), expl=exploration.State(phi=phi_expl, vmax=vmax, vmin=vmin))
        return agent, key
