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
    pend: jnp.ndarray  # (2, N) increments accumulated in the current trial (batch mode)
    centre0: jnp.ndarray  # (D,) centre of unit 0 (overwritten once: library quirk)
    cand: jnp.ndarray  # (D,) input of the first stored sample
    cand_set: jnp.ndarray  # bool
    x_prev: jnp.ndarray  # (D,)
    v_prev: jnp.ndarray
    e_prev: jnp.ndarray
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
    return KinematicBody(static.obstacles, static.rays, static.start, static.dt, static.body_radius)


def _optimizers(static: Static):
    name_c, m_c, b1_c, b2_c, eps_c = static.critic_opt
    name_a, m_a, b1_a, b2_a, eps_a = static.actor_opt
    return (actor.make_optimizer(name_c, m_c, b1_c, b2_c, eps_c), actor.make_optimizer(name_a, m_a, b1_a, b2_a, eps_a))


def build_input(static: Static, obs: sensors_mod.Observation, sd):
    """x_t: one entry per configured input (bearing / distance / distance_filtered / subgoal)."""
    vals = []
    for signal, li in static.inputs:
        if signal == "subgoal":
            vals.append(sd.astype(F32))
        elif signal == "bearing":
            vals.append(obs.theta[li])
        elif signal == "distance":
            vals.append(obs.d[li])
        else:
            vals.append(obs.d_f[li])
    return jnp.stack(vals)


def init_state(static: Static, body, key, params: Params, record_weights: bool = False) -> LoopState:
    n, dims, nph, nl = static.grid.size, static.grid.dims, static.n_phases, static.n_landmarks
    tx_c, tx_a = _optimizers(static)
    k_body, k_phi, key = jax.random.split(key, 3)
    w = jnp.zeros((2, n), F32)
    vmax, vmin = exploration.init_extrema(nph)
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
        v_prev=jnp.zeros((), F32),
        e_prev=jnp.zeros((), F32),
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
        trial_gated=z, trial_samples=z,
    )
    hist = History(
        steps=jnp.zeros((cap,), I32), reached=jnp.zeros((cap,), I32), test=jnp.zeros((cap,), bool),
        w1=jnp.zeros((cap,), F32), wa_absmax=jnp.zeros((cap,), F32), gated=jnp.zeros((cap,), F32),
        wa=jnp.zeros((cap, n if record_weights else 0), F32),
    )
    nr = len(static.rays.ranges)
    sens = sensors_mod.init(nl, nr, len(static.rays.groups))
    return LoopState(key=key, body=body.init(k_body), sensors=sens, agent=agent, task=task, hist=hist)


def is_done(static: Static, s: LoopState):
    t = s.task
    return t.converged | t.diverged | (t.epoch >= static.epoch_cap)


def make_step(static: Static, body=None):
    """step(state, params) -> (state, metrics): one control step of Algorithm 2 (pure, jittable)."""
    body = body or make_body(static)
    tx_c, tx_a = _optimizers(static)
    grid = static.grid
    nph = static.n_phases
    seq = jnp.asarray(np.array(static.seq), I32)
    lm_xy, lm_dz = landmark_arrays(static)
    ranges = jnp.asarray(static.rays.ranges, F32)
    reset_mask = jnp.asarray(static.bearing_reset)
    n_noise = 2 * static.n_landmarks + len(static.rays.ranges)

    def step(s: LoopState, p: Params):
        key, k_noise, k_g, k_seed = jax.random.split(s.key, 4)
        ag, tk = s.agent, s.task
        # 4. trial start: bookkeeping of the trial that just ended, batch update, resets ---------
        rp = tk.reset_pending
        was_test = (tk.epoch % static.test_every) == 0
        new_epoch = tk.epoch + 1
        on_after = jnp.where(tk.final, False, jnp.arange(nph) >= tk.sd)
        tested = rp & was_test
        explore_on = jnp.where(tested, on_after, tk.explore_on)
        conv_now = tested & ~jnp.any(on_after)
        converged = tk.converged | conv_now
        trials = jnp.where(conv_now & ~tk.converged, new_epoch, tk.trials)
        epoch = jnp.where(rp, new_epoch, tk.epoch)
        apply = rp & jnp.asarray(not static.online)
        if static.skip_first_trial:
            apply = apply & (tk.epoch != static.first_epoch)
        wc, oc = actor.apply_increment(tx_c, ag.w[0], ag.opt_c, ag.pend[0])
        wa, oa = actor.apply_increment(tx_a, ag.w[1], ag.opt_a, ag.pend[1])
        w = jnp.where(apply, jnp.stack([wc, wa]), ag.w)
        opt_c = _tree_where(apply, oc, ag.opt_c)
        opt_a = _tree_where(apply, oa, ag.opt_a)
        diverged = tk.diverged | ~jnp.all(jnp.isfinite(w))
        pend = jnp.where(rp, 0.0, ag.pend)
        centre0 = ag.centre0
        if static.centre_quirk:
            first_update = rp & (tk.epoch == static.first_epoch) & ag.cand_set
            centre0 = jnp.where(first_update, ag.cand, centre0)
        # history of the ended trial
        hi = jnp.clip(tk.epoch - static.first_epoch, 0, static.epoch_cap - 1)
        h = s.hist

        def put(arr, val):
            return arr.at[hi].set(jnp.where(rp, val, arr[hi]))

        gated_frac = tk.trial_gated.astype(F32) / jnp.maximum(tk.trial_samples, 1).astype(F32)
        hist = History(
            steps=put(h.steps, tk.stepnumber), reached=put(h.reached, tk.sd), test=put(h.test, was_test),
            w1=put(h.w1, ag.ico.w1), wa_absmax=put(h.wa_absmax, jnp.max(jnp.abs(w[1]))),
            gated=put(h.gated, gated_frac),
            wa=h.wa if h.wa.shape[1] == 0 else h.wa.at[hi].set(jnp.where(rp, w[1], h.wa[hi])),
        )
        # resets
        g_seed = exploration.gaussian12(k_seed)
        sd = jnp.where(rp, 0, tk.sd)
        counter = jnp.where(rp, 0, tk.counter)
        phase_steps = jnp.where(rp, 0, tk.phase_steps)
        stepnumber = jnp.where(rp, 0, tk.stepnumber)
        final = jnp.where(rp, False, tk.final)
        phi_expl = jnp.where(rp, p.s0 * g_seed, ag.phi_expl)
        sens = _tree_where(rp, sensors_mod.reset_trial(s.sensors, reset_mask), s.sensors)
        x_prev = jnp.where(rp, 0.0, ag.x_prev)
        v_prev = jnp.where(rp, 0.0, ag.v_prev)
        r_prev = jnp.where(rp, 0.0, ag.r_prev)
        e_prev = jnp.where(rp, 0.0, ag.e_prev)
        trial_gated = jnp.where(rp, 0, tk.trial_gated)
        trial_samples = jnp.where(rp, 0, tk.trial_samples)
        # 1. sense -------------------------------------------------------------------------
        pose = body.pose(s.body)
        raw = sensors_mod.landmark_channels(pose, lm_xy, lm_dz, static.kind)
        ray_vals = jnp.maximum(0.0, (ranges - body.ray_lengths(s.body)) / ranges)
        u_noise = jax.random.uniform(k_noise, (n_noise,), F32, -1.0, 1.0)
        sens, obs = sensors_mod.update(sens, raw, ray_vals, u_noise, static.rays.groups, p, static.kind)
        # 2. input --------------------------------------------------------------------------
        x = build_input(static, obs, sd)
        phase_steps = phase_steps + 1
        # 3. failure ------------------------------------------------------------------------
        d_seq = obs.d[seq]
        exempt = jnp.any(d_seq < p.failure_exempt_radius)
        ray_fail = jnp.any(obs.rays > p.failure_threshold) & ~exempt
        trial_steps = stepnumber + 1
        failure = final | (phase_steps > static.phase_timeout) | ray_fail | (trial_steps > static.trial_step_cap)
        # 5. reward ---------------------------------------------------------------------------
        cur = jnp.minimum(sd, nph - 1)
        punish = jnp.any(obs.rays > p.punish_threshold)
        advance = ~punish & (counter > static.reward_steps) & ~final
        inside = ~punish & ~advance & ~final & (d_seq[cur] < p.reward_radius)
        r = jnp.where(punish, -1.0, jnp.where(inside, 1.0, 0.0)).astype(F32)
        counter = jnp.where(advance, 0, counter + inside.astype(I32))
        sd = sd + advance.astype(I32)
        final = final | (advance & (sd >= nph))
        phase_steps = jnp.where(advance, 0, phase_steps)
        phi_expl = jnp.where(advance, p.s0 * g_seed, phi_expl)
        ph = jnp.minimum(sd, nph - 1)
        # 6. ICO ------------------------------------------------------------------------------
        test = (epoch % static.test_every) == 0
        if static.ico_blackout > 0:
            evaluate = (stepnumber > static.ico_blackout) & ~failure
        else:
            evaluate = jnp.asarray(True)
        ico_out, ico_learned, ico_state = ico_mod.step(
            ag.ico, d_seq, obs.theta[seq], ag.theta_prev[seq], sd, explore_on, test, evaluate, p,
            sign=static.bearing_sign, lock_release=static.ico_lock_release, old_input=static.ico_old_input,
            learn_in_test=static.ico_learn_in_test, rule=static.ico_rule)
        # 7. network, exploration, bind -----------------------------------------------------------
        phi = rbf.features(grid, x, centre0 if static.centre_quirk else None)
        v_t = jnp.dot(w[0], phi)
        a_t = jnp.clip(jnp.dot(w[1], phi), -p.actor_clip, p.actor_clip)
        g = exploration.gaussian12(k_g)
        eps, phi_expl, vmx, vmn, m = exploration.step(
            phi_expl, g, p.value_scale * v_prev, ag.vmax[ph], ag.vmin[ph], p,
            form=static.expl_form, update_before=static.expl_update_before, white=static.expl_white)
        vmax, vmin = ag.vmax.at[ph].set(vmx), ag.vmin.at[ph].set(vmn)
        u = policy.bind(a_t, eps, ico_out, ico_out != 0.0, test, ~explore_on[ph], epoch, p, parity=static.parity)
        # 8. learning sample ----------------------------------------------------------------------
        learn = ~failure & (stepnumber >= static.learn_from_step)
        r_td = r_prev if static.td_previous_reward else r
        delta = critic.td_error(r_td, v_t, v_prev, p.gamma)
        delta_p = actor.cacla_value(r_td, v_t, v_prev)
        phi_prev = rbf.features(grid, x_prev, centre0 if static.centre_quirk else None)
        inc_c = critic.increment(delta, phi_prev, learn)
        inc_a, gated = actor.increment(delta_p, e_prev, phi_prev, learn)
        if static.online:
            wc2, oc2 = actor.apply_increment(tx_c, w[0], opt_c, inc_c)
            wa2, oa2 = actor.apply_increment(tx_a, w[1], opt_a, inc_a)
            w = jnp.where(learn, jnp.stack([wc2, wa2]), w)
            opt_c = _tree_where(learn, oc2, opt_c)
            opt_a = _tree_where(learn, oa2, opt_a)
            diverged = diverged | ~jnp.all(jnp.isfinite(w))
        else:
            pend = pend + jnp.stack([inc_c, inc_a])
        cand = jnp.where(learn & ~ag.cand_set, x_prev, ag.cand)
        cand_set = ag.cand_set | learn
        trial_gated = trial_gated + gated.astype(I32)
        trial_samples = trial_samples + learn.astype(I32)
        # 9. motor command -------------------------------------------------------------------------
        motor_on = ~failure & (stepnumber >= static.motor_hold_steps)
        motor_u = jnp.where(motor_on, u, tk.motor_u)
        motor_go = jnp.where(motor_on, 1.0, tk.motor_go)
        motor_go = jnp.where(final, 0.0, motor_go).astype(F32)
        # 10. store for the next step -------------------------------------------------------------
        agent = AgentState(
            w=w, opt_c=opt_c, opt_a=opt_a, pend=pend, centre0=centre0, cand=cand, cand_set=cand_set,
            x_prev=x, v_prev=v_t, e_prev=u - a_t, r_prev=r, phi_expl=phi_expl, vmax=vmax, vmin=vmin,
            ico=ico_state, theta_prev=obs.theta)
        # 11. move, or teleport on failure --------------------------------------------------------
        moved = body.step(s.body, motor_u, motor_go, p)
        new_body = _tree_where(failure, body.reset(s.body), moved)
        task = TaskState(
            sd=sd, counter=counter, phase_steps=phase_steps, stepnumber=stepnumber + 1, epoch=epoch,
            explore_on=explore_on, final=final, reset_pending=failure, motor_u=motor_u, motor_go=motor_go,
            converged=converged, trials=trials, diverged=diverged, total_steps=tk.total_steps + 1,
            trial_gated=trial_gated, trial_samples=trial_samples)
        new = LoopState(key=key, body=new_body, sensors=sens, agent=agent, task=task, hist=hist)
        metrics = dict(u=u, a=a_t, v=v_t, eps=eps, ico=ico_out, r=r, delta=delta, m=m, x=x,
                       pose=jnp.stack(body.pose(s.body)), failure=failure, learn=learn, ico_learned=ico_learned)
        return new, metrics

    return step


def make_chunk(static: Static, body=None):
    """chunk(state, params, max_steps) -> state: at most max_steps steps, stops when done."""
    step = make_step(static, body)

    def chunk(s: LoopState, p: Params, max_steps):
        def cond(c):
            st, i = c
            return (~is_done(static, st)) & (i < max_steps)

        def body_fn(c):
            st, i = c
            st, _ = step(st, p)
            return st, i + 1

        s, _ = jax.lax.while_loop(cond, body_fn, (s, jnp.asarray(0, I32)))
        return s

    return chunk


def make_run(static: Static, body=None, record_weights: bool = False):
    """run(key, params) -> final LoopState: the whole learning run of one seed (jit/vmap-able)."""
    body = body or make_body(static)
    step = make_step(static, body)

    def run(key, p: Params):
        s0 = init_state(static, body, key, p, record_weights)

        def body_fn(st):
            return step(st, p)[0]

        return jax.lax.while_loop(lambda st: ~is_done(static, st), body_fn, s0)

    return run

