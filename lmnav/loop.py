"""Algorithm 2 as the authors' code runs it: one control step, and the run until convergence.

``make_step(static, body)`` -> ``step(state, params) -> (state, metrics)`` is one pure, jittable
control step over (robot, sensors, agent, task) following spec §1.5 step by step:

 1. sense (noise, bearings, distances, ray side sums, low-passes)
 2. build the RL input x_t = [..., SD]; count the phase step
 4. if the previous step ended a trial: test-trial bookkeeping, batch weight update through the
    optax transformations, per-trial resets
 3. failure test (after the resets, so that a fresh trial never inherits the last one's flags)
 5. reward: subgoal counter / phase switch, obstacle punishment
 6. ICO unit
 7. V_t, a_t; exploration eps_t from V_{t-1}; Algorithm 1 (bind) -> u_t
 8. learning sample (x_{t-1}, delta_t, delta'_t, e_{t-1}) accumulated into the pending increments
 9-11. motor command (held for the first steps of a trial, zero after the final goal), store
    x_{t-1}, e, V_{t-1}; on failure teleport to the start pose and flag the reset

``make_run(static, body)`` -> ``run(key, params) -> LoopState`` loops ``step`` in a
``lax.while_loop`` until convergence, the epoch cap or divergence; ``jax.vmap(run)`` evaluates
many seeds (and parameter sets) in one call. ``make_chunk`` advances a state by at most K steps
(for progress bars and checkpoints) with the same per-seed results.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lmnav import rbf
from lmnav import task as task_mod
from lmnav.envs import sensors as sensors_mod
from lmnav.envs.kinematic import KinematicBody
from lmnav.learner import actor, critic, exploration, ico as ico_mod, policy
from lmnav.params import Params, Static, landmark_arrays

F32 = jnp.float32
I32 = jnp.int32


def _tree_where(c, a, b):
    return jax.tree_util.tree_map(lambda x, y: jnp.where(c, x, y), a, b)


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
    phi_expl: jnp.ndarray  # exploration low-pass state Phi
    vmax: jnp.ndarray  # (n_phases,)
    vmin: jnp.ndarray  # (n_phases,)
    ico: ico_mod.ICOState
    theta_prev: jnp.ndarray  # (n_landmarks,) previous step's theta~


@struct.dataclass
class TaskState:
    sd: jnp.ndarray  # current subgoal index (the SD input)
    counter: jnp.ndarray  # rewarded steps in the current phase
    phase_steps: jnp.ndarray
    stepnumber: jnp.ndarray  # steps since the trial started
    epoch: jnp.ndarray  # E: trials ended so far (+ first_epoch)
    explore_on: jnp.ndarray  # (n_phases,) bool
    final: jnp.ndarray  # final goal reached in this trial
    reset_pending: jnp.ndarray  # the previous step ended the trial
    motor_u: jnp.ndarray  # steering command applied to the body
    motor_go: jnp.ndarray  # 1: motors on, 0: stopped
    converged: jnp.ndarray
    trials: jnp.ndarray  # "Epochs Number" at convergence, -1 if none
    diverged: jnp.ndarray
    total_steps: jnp.ndarray  # control steps simulated (all trials)
    trial_gated: jnp.ndarray  # CACLA-gated samples in the current trial
    trial_samples: jnp.ndarray  # stored samples in the current trial
    above: jnp.ndarray  # a ray low-pass was above the punishment threshold on the last step


@struct.dataclass
class History:
    """Per-trial summaries (index = trial number E - first_epoch), written at each trial end."""

    steps: jnp.ndarray  # (cap,) control steps of the trial
    reached: jnp.ndarray  # (cap,) phases completed (n_phases = final goal)
    test: jnp.ndarray  # (cap,) bool, test trial
    w1: jnp.ndarray  # (cap,) ICO weight after the trial
    wa_absmax: jnp.ndarray  # (cap,) max |w_A| after the trial's update
    gated: jnp.ndarray  # (cap,) fraction of stored samples with delta' > 0
    wa: jnp.ndarray  # (cap, N) or (cap, 0): actor weights after each trial (trace runs only)


@struct.dataclass
class LoopState:
    key: jnp.ndarray
    body: object
    sensors: sensors_mod.SensorState
    agent: AgentState
    task: TaskState
    hist: History


def make_body(static: Static) -> KinematicBody:
    return KinematicBody(static.obstacles, static.rays, static.start, static.dt, static.body_radius,
                         static.collision, static.contact_turn, static.speed_lag, reset_pose=static.reset_pose)


def _optimizers(static: Static):
    name_c, m_c, b1_c, b2_c, eps_c = static.critic_opt
    name_a, m_a, b1_a, b2_a, eps_a = static.actor_opt
    return (actor.make_optimizer(name_c, m_c, b1_c, b2_c, eps_c), actor.make_optimizer(name_a, m_a, b1_a, b2_a, eps_a))


def build_input(static: Static, obs: sensors_mod.Observation, sd):
    """x_t: one entry per configured input (bearing / distance / distance_filtered / subgoal)."""
    vals = []
    for (signal, li), scale in zip(static.inputs, static.input_scale):
        if signal == "subgoal":
            v = sd.astype(F32)
        elif signal == "bearing":
            v = obs.theta[li]
        elif signal == "distance":
            v = obs.d[li]
        else:
            v = obs.d_f[li]
        vals.append(v if scale == 1.0 else F32(scale) * v)  # inputs[i].scale (Exp. 4: 0.1 d~)
    return jnp.stack(vals)


def init_state(static: Static, body, key, params: Params, record_weights: bool = False) -> LoopState:
    n, dims, nph, nl = static.grid.size, static.grid.dims, static.n_phases, static.n_landmarks
    tx_c, tx_a = _optimizers(static)
    k_body, k_phi, key = jax.random.split(key, 3)
    w = jnp.zeros((2, n), F32)
    vmax, vmin = exploration.init_extrema(nph, vmax=params.vmax_init, vmin=params.vmin_init)
    cap = static.epoch_cap
    agent = AgentState(
        w=w,
        opt_c=actor.init_opt_state(tx_c, w[0], params.critic_lr),
        opt_a=actor.init_opt_state(tx_a, w[1], params.actor_lr),
        pend=jnp.zeros((2, n), F32),
        centre0=jnp.asarray(static.grid.centre_of(0)),
        cand=jnp.zeros((dims,), F32),
        cand_set=jnp.zeros((), bool),
        x_prev=jnp.zeros((dims,), F32),
        phi_prev=jnp.zeros((rbf.window_size(static.grid) if _windowed(static) else n,), F32),
        idx_prev=jnp.zeros((rbf.window_size(static.grid) if _windowed(static) else 0,), I32),
        v_prev=jnp.zeros((), F32),
        e_prev=jnp.zeros((), F32),
        u_prev=jnp.zeros((), F32),
        r_prev=jnp.zeros((), F32),
        phi_expl=params.s0 * exploration.gaussian12(k_phi),
        vmax=vmax,
        vmin=vmin,
        ico=ico_mod.init(),
        theta_prev=jnp.zeros((nl,), F32),
    )
    z = jnp.zeros((), I32)
    task = TaskState(
        sd=z, counter=z, phase_steps=z, stepnumber=z, epoch=jnp.asarray(static.first_epoch, I32),
        explore_on=jnp.ones((nph,), bool), final=jnp.zeros((), bool), reset_pending=jnp.zeros((), bool),
        motor_u=jnp.zeros((), F32), motor_go=jnp.zeros((), F32), converged=jnp.zeros((), bool),
        trials=jnp.asarray(-1, I32), diverged=jnp.zeros((), bool), total_steps=z,
        trial_gated=z, trial_samples=z, above=jnp.zeros((), bool),
    )
    hist = History(
        steps=jnp.zeros((cap,), I32), reached=jnp.zeros((cap,), I32), test=jnp.zeros((cap,), bool),
        w1=jnp.zeros((cap,), F32), wa_absmax=jnp.zeros((cap,), F32), gated=jnp.zeros((cap,), F32),
        wa=jnp.zeros((cap, n if record_weights else 0), F32),
    )
    nr = len(static.rays.ranges)
    sens = sensors_mod.init(nl, nr, len(static.rays.groups))
    return LoopState(key=key, body=body.init(k_body), sensors=sens, agent=agent, task=task, hist=hist)


def _windowed(static: Static) -> bool:
    return rbf.window_supported(static.grid)


def is_done(static: Static, s: LoopState):
    t = s.task
    return t.converged | t.diverged | (t.epoch >= static.epoch_cap)


class _Kernel:
    """The two halves of a control step, shared by the single-lane and the batched loops.

    trial_start(s, p): bookkeeping of the trial that just ended (test-trial flags, convergence,
      epoch), the batch weight update, the history record, per-trial resets; applied where
      ``reset_pending`` (a no-op elsewhere). Trials end rarely, so the batched loop runs it only
      when some lane needs it.
    control(s, p) -> (s, metrics): sensing to motion, every step.
    """

    def __init__(self, static: Static, body):
        self.static, self.body = static, body
        self.tx_c, self.tx_a = _optimizers(static)
        self.seq = jnp.asarray(np.array(static.seq), I32)
        self.lm_xy, self.lm_dz = landmark_arrays(static)
        self.ranges = jnp.asarray(static.rays.ranges, F32)
        self.reset_mask = jnp.asarray(static.bearing_reset)
        self.n_noise = 2 * static.n_landmarks + len(static.rays.ranges)
        self.windowed = _windowed(static)
        self.plain_sgd = all(o[0] == "sgd" for o in (static.critic_opt, static.actor_opt))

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
        """pend (2, N) += inc (2, W or N) at the feature indices."""
        if idx is None:
            return pend + inc
        return pend.at[:, idx].add(inc)

    def trial_start(self, s: LoopState, p: Params) -> LoopState:
        st, ag, tk = self.static, s.agent, s.task
        nph = st.n_phases
        rp = tk.reset_pending & ~is_done(st, s)
        was_test = (tk.epoch % st.test_every) == 0
        new_epoch = tk.epoch + 1
        on_after = jnp.where(tk.final, False, jnp.arange(nph) >= tk.sd)
        tested = rp & was_test
        explore_on = jnp.where(tested, on_after, tk.explore_on)
        conv_now = tested & ~jnp.any(on_after)
        apply = rp & jnp.asarray(not st.online)
        if st.skip_first_trial:
            apply = apply & (tk.epoch != st.first_epoch)
        if st.sequential_replay:  # the shadow weights already hold the in-order replay
            w = jnp.where(apply, ag.pend, ag.w)
            oc, oa = ag.opt_c, ag.opt_a
        else:
            wc, oc = actor.apply_increment(self.tx_c, ag.w[0], ag.opt_c, ag.pend[0])
            wa, oa = actor.apply_increment(self.tx_a, ag.w[1], ag.opt_a, ag.pend[1])
            w = jnp.where(apply, jnp.stack([wc, wa]), ag.w)
        centre0 = ag.centre0
        if st.centre_quirk:
            centre0 = jnp.where(rp & (tk.epoch == st.first_epoch) & ag.cand_set, ag.cand, centre0)
        # history of the ended trial
        hi = jnp.clip(tk.epoch - st.first_epoch, 0, st.epoch_cap - 1)
        h = s.hist

        def put(arr, val):
            return arr.at[hi].set(jnp.where(rp, val, arr[hi]))

        gated = tk.trial_gated.astype(F32) / jnp.maximum(tk.trial_samples, 1).astype(F32)
        hist = History(
            steps=put(h.steps, tk.stepnumber), reached=put(h.reached, tk.sd), test=put(h.test, was_test),
            w1=put(h.w1, ag.ico.w1), wa_absmax=put(h.wa_absmax, jnp.max(jnp.abs(w[1]))), gated=put(h.gated, gated),
            wa=h.wa if h.wa.shape[-1] == 0 else put(h.wa, w[1]))
        key, k_seed = jax.random.split(s.key)
        z = jnp.zeros((), I32)
        v_prev = jnp.zeros((), F32) if st.reset_value_prev else ag.v_prev
        phi_expl, vmax, vmin = p.s0 * exploration.gaussian12(k_seed), ag.vmax, ag.vmin
        if st.reset_step_evaluations == 2:
            # exploration.reset_step_evaluations (Exp. 4): the NIMM reset branch evaluates the
            # exploration once more after the re-seed, on phase 0 with the same V_{t-1}/100 as the
            # step's own evaluation: Phi advances one extra step with a fresh Gaussian
            key, k_extra = jax.random.split(key)
            _, phi_expl, vmx0, vmn0, _ = exploration.step(
                phi_expl, exploration.gaussian12(k_extra), p.value_scale * v_prev, vmax[0], vmin[0], p,
                form=st.expl_form, update_before=st.expl_update_before, white=st.expl_white)
            vmax, vmin = vmax.at[0].set(vmx0), vmin.at[0].set(vmn0)
        agent = ag.replace(
            w=w, opt_c=_tree_where(apply, oc, ag.opt_c), opt_a=_tree_where(apply, oa, ag.opt_a),
            pend=w if st.sequential_replay else jnp.zeros_like(ag.pend), centre0=centre0,
            x_prev=jnp.zeros_like(ag.x_prev), u_prev=jnp.zeros((), F32),
            phi_prev=jnp.zeros_like(ag.phi_prev), e_prev=jnp.zeros((), F32),
            v_prev=v_prev, r_prev=jnp.zeros((), F32), phi_expl=phi_expl, vmax=vmax, vmin=vmin)
        task = tk.replace(
            sd=z, counter=z, phase_steps=z, stepnumber=z, final=jnp.zeros((), bool), above=jnp.zeros((), bool),
            reset_pending=jnp.zeros((), bool), epoch=new_epoch, explore_on=explore_on,
            converged=tk.converged | conv_now, trials=jnp.where(conv_now & ~tk.converged, new_epoch, tk.trials),
            diverged=tk.diverged | ~jnp.all(jnp.isfinite(w)) | ~jnp.isfinite(ag.ico.w1) | ~jnp.isfinite(ag.v_prev),
            trial_gated=z, trial_samples=z)
        new = LoopState(key=key, body=s.body, sensors=sensors_mod.reset_trial(s.sensors, self.reset_mask,
                                                                               st.distance_filter_reset),
                        agent=agent, task=task, hist=h)
        new = _tree_where(rp, new, s)
        return new.replace(hist=hist)

    def control(self, s: LoopState, p: Params):
        st, body, ag, tk = self.static, self.body, s.agent, s.task
        nph, seq = st.n_phases, self.seq
        act = ~is_done(st, s)
        key, k = jax.random.split(s.key)
        rnd = jax.random.uniform(k, (self.n_noise + 24,), F32)
        g = rbf.lane_sum(rnd[self.n_noise:self.n_noise + 12]) - 6.0
        g_seed = rbf.lane_sum(rnd[self.n_noise + 12:]) - 6.0
        # 1. sense ---------------------------------------------------------------------------
        raw = sensors_mod.landmark_channels(body.pose(s.body), self.lm_xy, self.lm_dz, st.kind)
        ray_vals = jnp.maximum(0.0, (self.ranges - body.ray_lengths(s.body)) / self.ranges)
        sens, obs = sensors_mod.update(s.sensors, raw, ray_vals, 2.0 * rnd[:self.n_noise] - 1.0,
                                       st.rays.groups, p, st.kind)
        # 2. input ----------------------------------------------------------------------------
        sd = tk.sd
        x = build_input(st, obs, sd)
        phase_steps = tk.phase_steps + 1
        stepnumber = tk.stepnumber
        # 3. failure --------------------------------------------------------------------------
        d_seq = obs.d[seq]
        failure = task_mod.failure(st, p, d_seq, obs.rays, tk.final, phase_steps, stepnumber + 1)
        # 5. reward ---------------------------------------------------------------------------
        rw = task_mod.reward_step(st, p, d_seq, obs.rays, sd, tk.counter, tk.final, tk.above)
        r, advance, above, sd, counter, final = rw.r, rw.advance, rw.above, rw.sd, rw.counter, rw.final
        phase_steps = jnp.where(advance, 0, phase_steps)
        phi_expl = jnp.where(advance, p.s0 * g_seed, ag.phi_expl)
        ph = jnp.minimum(sd, nph - 1)
        # 6. ICO ------------------------------------------------------------------------------
        test = (tk.epoch % st.test_every) == 0
        evaluate = act
        if st.ico_blackout > 0:
            evaluate = evaluate & (stepnumber > st.ico_blackout) & ~failure
        ico_out, ico_learned, ico_state = ico_mod.step(
            ag.ico, d_seq, obs.theta[seq], ag.theta_prev[seq], sd, tk.explore_on, test, evaluate, p,
            sign=st.bearing_sign, lock_release=st.ico_lock_release, old_input=st.ico_old_input,
            learn_in_test=st.ico_learn_in_test, rule=st.ico_rule, gate=st.ico_learn_gate)
        # 7. network, exploration, bind ---------------------------------------------------------
        idx, phi = self.features(x, ag.centre0)
        out = self.readout(ag.w, idx, phi)
        v_t = out[0]
        a_t = jnp.clip(out[1], -p.actor_clip, p.actor_clip)
        eps, phi_expl, vmx, vmn, m = exploration.step(
            phi_expl, g, p.value_scale * ag.v_prev, ag.vmax[ph], ag.vmin[ph], p,
            form=st.expl_form, update_before=st.expl_update_before, white=st.expl_white)
        u_raw = policy.bind_unclipped(a_t, eps, ico_out, ico_out != 0.0, test, ~tk.explore_on[ph], tk.epoch, p,
                                      parity=st.parity)
        u = jnp.clip(u_raw, -p.final_clip, p.final_clip)
        # the actor sample e_t: u - a (u after the final clip), or (learning.sample_clip, Exp. 4)
        # clip(u - a, +-c) with u before the final clip
        e_t = jnp.clip(u_raw - a_t, -p.sample_clip, p.sample_clip) if st.sample_unclipped else u - a_t
        # 8. learning sample --------------------------------------------------------------------
        learn = ~failure & (stepnumber >= st.learn_from_step) & act
        if not st.learn_in_test:
            learn = learn & ~test
        if not st.learn_when_explore_off:
            learn = learn & tk.explore_on[ph]
        r_td = ag.r_prev if st.td_previous_reward else r
        delta = critic.td_error(r_td, v_t, ag.v_prev, p.gamma)
        delta_p = actor.cacla_value(r_td, v_t, ag.v_prev)
        inc_c = critic.increment(delta, ag.phi_prev, learn)
        inc_a, gated = actor.increment(delta_p, ag.e_prev, ag.phi_prev, learn)
        w, opt_c, opt_a, pend, diverged = ag.w, ag.opt_c, ag.opt_a, ag.pend, tk.diverged
        idx_prev = ag.idx_prev if self.windowed else None
        if st.online and self.plain_sgd and idx_prev is not None:
            # plain SGD: w + lr * inc at the window's units only (the same arithmetic as the
            # optax sgd transformation applied to the dense increment, without touching all N)
            lr = jnp.stack([p.critic_lr, p.actor_lr])[:, None]
            w = self.accumulate(w, idx_prev, lr * jnp.stack([inc_c, inc_a]))
            diverged = diverged | ~(jnp.all(jnp.isfinite(v_t)) & jnp.isfinite(a_t))
        elif st.online:
            inc = self.accumulate(jnp.zeros_like(pend), idx_prev, jnp.stack([inc_c, inc_a]))
            wc2, oc2 = actor.apply_increment(self.tx_c, w[0], opt_c, inc[0])
            wa2, oa2 = actor.apply_increment(self.tx_a, w[1], opt_a, inc[1])
            w = jnp.where(learn, jnp.stack([wc2, wa2]), w)
            opt_c, opt_a = _tree_where(learn, oc2, opt_c), _tree_where(learn, oa2, opt_a)
            diverged = diverged | ~jnp.all(jnp.isfinite(w))
        elif st.sequential_replay:
            # replay this sample now against the shadow weights (== the in-order replay at trial end)
            sh = self.readout(pend, idx_prev, ag.phi_prev)
            delta_s = r_td + p.gamma * v_t - sh[0]  # target r + gamma V_t (frozen) minus the current V
            e_s = ag.u_prev - jnp.clip(sh[1], -p.actor_clip, p.actor_clip)
            inc_s = jnp.stack([p.critic_lr * critic.increment(delta_s, ag.phi_prev, learn),
                               p.actor_lr * jnp.where(gated, e_s, 0.0) * ag.phi_prev])
            pend = self.accumulate(pend, idx_prev, inc_s)
        else:
            pend = self.accumulate(pend, idx_prev, jnp.stack([inc_c, inc_a]))
        # 9. motor command -----------------------------------------------------------------------
        motor_on = ~failure & (stepnumber >= st.motor_hold_steps)
        motor_u = jnp.where(motor_on, u, tk.motor_u)
        motor_go = jnp.where(final, 0.0, jnp.where(motor_on, 1.0, tk.motor_go)).astype(F32)
        # 10. store for the next step -----------------------------------------------------------
        agent = ag.replace(
            w=w, opt_c=opt_c, opt_a=opt_a, pend=pend,
            cand=jnp.where(learn & ~ag.cand_set, ag.x_prev, ag.cand), cand_set=ag.cand_set | learn,
            x_prev=x, phi_prev=phi, idx_prev=ag.idx_prev if idx is None else idx, v_prev=v_t, e_prev=e_t, u_prev=u, r_prev=r, phi_expl=phi_expl,
            vmax=ag.vmax.at[ph].set(vmx), vmin=ag.vmin.at[ph].set(vmn), ico=ico_state, theta_prev=obs.theta)
        # 11. move, or teleport on failure ------------------------------------------------------
        new_body = _tree_where(failure, body.reset(s.body), body.step(s.body, motor_u, motor_go, p))
        task = tk.replace(
            sd=sd, counter=counter, phase_steps=phase_steps, stepnumber=stepnumber + 1, final=final,
            above=above, reset_pending=failure, motor_u=motor_u, motor_go=motor_go, diverged=diverged,
            total_steps=tk.total_steps + act.astype(I32),
            trial_gated=tk.trial_gated + gated.astype(I32), trial_samples=tk.trial_samples + learn.astype(I32))
        new = LoopState(key=key, body=new_body, sensors=sens, agent=agent, task=task, hist=s.hist)
        metrics = dict(u=u, a=a_t, v=v_t, eps=eps, ico=ico_out, r=r, delta=delta, m=m, x=x,
                       pose=jnp.stack(body.pose(s.body)), failure=failure, learn=learn, ico_learned=ico_learned)
        return new, metrics


def _advance(start, control, pending, running, s, p, max_steps):
    """At most max_steps steps of ``(start where pending, then control)`` while ``running``.

    Two nested loops run exactly that sequence of steps: the outer one does the trial-start half
    of a step where a trial has just ended (``pending``: running lanes only; finished lanes keep
    their flag), the inner one runs the control steps until some trial ends. Keeping the
    conditional out of the inner loop lets XLA update the weight and increment arrays in place;
    with the conditional in the loop body it copied both (2 x N floats per lane) on every step.
    """

    def inner_cond(c):
        st, i = c
        return running(st) & (i < max_steps) & ~pending(st)

    def inner_body(c):
        return control(c[0], p)[0], c[1] + 1

    def outer_cond(c):
        return running(c[0]) & (c[1] < max_steps)

    def outer_body(c):
        st, i = c
        st = jax.lax.cond(pending(st), start, lambda a, b: a, st, p)
        # every control step runs in the inner loop's body (one compiled computation), so a
        # lane's arithmetic does not depend on when other lanes end their trials
        return jax.lax.while_loop(inner_cond, inner_body, (st, i))

    return jax.lax.while_loop(outer_cond, outer_body, (s, jnp.asarray(0, I32)))[0]


_NO_LIMIT = np.iinfo(np.int32).max


def make_step(static: Static, body=None):
    """step(state, params) -> (state, metrics): one control step of Algorithm 2 (pure, jittable).

    A finished lane (converged, capped or diverged) may keep being stepped inside a batch; every
    result it carries (weights, w1, epoch, history, counters) stays frozen.
    """
    k = _Kernel(static, body or make_body(static))

    def step(s: LoopState, p: Params):
        s = jax.lax.cond(s.task.reset_pending, k.trial_start, lambda a, b: a, s, p)
        return k.control(s, p)

    return step


def _lane(tree):
    return jax.tree_util.tree_map(lambda x: x[None], tree)


def _unlane(tree):
    return jax.tree_util.tree_map(lambda x: x[0], tree)


def make_chunk(static: Static, body=None):
    """chunk(state, params, max_steps) -> state: at most max_steps steps, stops when done.

    The single-seed program is the batched one with one lane, so a single run and the same seed
    in a batch of one are bit-identical.
    """
    _, bchunk, _ = make_batch(static, body)

    def chunk(s: LoopState, p: Params, max_steps):
        return _unlane(bchunk(_lane(s), _lane(p), max_steps))

    return chunk


def make_batch(static: Static, body=None, record_weights: bool = False):
    """Batched runner over a leading lane axis (seeds x parameter sets), without per-lane loops.

    Returns (init, chunk, run):
      init(keys (B,), params (B,...)) -> batched LoopState
      chunk(state, params, max_steps) -> state advanced until every lane is done or max_steps
      run(keys, params) -> final batched LoopState
    The loop predicate is a scalar (any lane still running), so no per-iteration select of the
    whole carry is needed; finished lanes keep their frozen results (see make_step).
    Results equal jax.vmap(make_run(...)) lane by lane.
    """
    body = body or make_body(static)
    k = _Kernel(static, body)
    vstart, vcontrol = jax.vmap(k.trial_start), jax.vmap(k.control)

    vinit = jax.vmap(lambda k, p: init_state(static, body, k, p, record_weights))

    def running(s):
        return jnp.any(~is_done(static, s))

    def pending(s):  # a running lane has just ended a trial (finished lanes keep their flag)
        return jnp.any(s.task.reset_pending & ~is_done(static, s))

    def chunk(s, p, max_steps):
        return _advance(vstart, vcontrol, pending, running, s, p, max_steps)

    def run(keys, p):
        return chunk(vinit(keys, p), p, jnp.asarray(_NO_LIMIT, I32))

    return vinit, chunk, run


def make_run(static: Static, body=None, record_weights: bool = False):
    """run(key, params) -> final LoopState: the whole learning run of one seed (jit/vmap-able).

    A batch of one lane of :func:`make_batch` (bit-identical to that seed run in a batch of one).
    """
    _, _, brun = make_batch(static, body, record_weights)

    def run(key, p: Params):
        return _unlane(brun(key[None], _lane(p)))

    return run
