"""Algorithm 2 as the authors' code runs it: the environment (lmnav.envs.nav) and the agent
(lmnav.learner.agent) composed into one control step and scheduled until convergence.

``make_step(static, body)`` -> ``step(state, params) -> (state, metrics)`` is one pure, jittable
control step following spec §1.5: 1. sense, 2. the RL input x_t = [..., SD] (the environment);
4. if the previous step ended a trial, the agent's end of trial (batch update through the optax
transformations, resets) and the schedule's (lmnav.schedule: test-trial flags, convergence,
history); 3. failure and 5. reward (the environment); 6.-8., 10. ICO, V_t and a_t, eps_t, bind
-> u_t, the learning sample, the memory of the step (the agent); 9. the motor command (held for
the first steps of a trial, zero after the final goal); 11. move, or teleport on failure.

``make_run(static, body)`` -> ``run(key, params) -> LoopState`` loops ``step`` in a
``lax.while_loop`` until convergence, the epoch cap or divergence; ``jax.vmap(run)`` evaluates
many seeds (and parameter sets) in one call. ``make_chunk`` advances a state by at most K steps
(for progress bars and checkpoints) with the same per-seed results; ``make_batch`` is the
batched runner they are built on.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lmnav import rbf, schedule
from lmnav.envs import sensors as sensors_mod
from lmnav.envs.nav import NavEnv, build_input  # noqa: F401  (loop.build_input: re-exported)
from lmnav.envs.kinematic import KinematicBody
from lmnav.envs.physics import make_body
from lmnav.learner.agent import SCATTER_WINDOW, Agent, AgentState, Percept, Schedule, tree_where  # noqa: F401
from lmnav.nested_loop import GPU_UNROLL, advance, default_unroll  # noqa: F401  (re-exported)
from lmnav.params import Params, Static
from lmnav.schedule import History, TaskState

F32 = jnp.float32
I32 = jnp.int32


@struct.dataclass
class LoopState:
    key: jnp.ndarray
    body: object
    sensors: sensors_mod.SensorState
    agent: AgentState
    task: TaskState
    hist: History


def init_state(static: Static, body, key, params: Params, record_weights: bool = False) -> LoopState:
    k_body, k_phi, key = jax.random.split(key, 3)
    agent = Agent(static).init(k_phi, params)
    task, hist = schedule.init(static, static.grid.size, record_weights)
    sens = sensors_mod.init(static.n_landmarks, len(static.rays.ranges), len(static.rays.groups))
    return LoopState(key=key, body=body.init(k_body), sensors=sens, agent=agent, task=task, hist=hist)


def is_done(static: Static, s: LoopState):
    t = s.task
    return t.converged | t.diverged | (t.epoch >= static.epoch_cap)


class _Kernel:
    """The two halves of a control step, shared by the single-lane and the batched loops: the
    environment (:class:`lmnav.envs.nav.NavEnv`) and the agent (:class:`lmnav.learner.agent.Agent`)
    composed and scheduled.

    trial_start(s, p): where ``reset_pending`` (a no-op elsewhere), the end of the trial that just
      ended: the agent's (batch weight update, resets) and the schedule's (history record,
      test-trial flags, convergence, epoch, counters). Trials end rarely, so the batched loop
      runs it only when some lane needs it.
    control(s, p) -> (s, metrics): sensing to motion, every step.
    """

    def __init__(self, static: Static, body):
        self.static, self.body = static, body
        self.env = NavEnv(static, body)  # sense / judge / move: the environment's half of a step
        self.agent = Agent(static)  # the learner's half
        self.reset_mask = jnp.asarray(static.bearing_reset)
        self.n_noise = self.env.n_noise

    def trial_start(self, s: LoopState, p: Params) -> LoopState:
        st, ag, tk = self.static, s.agent, s.task
        rp = tk.reset_pending & ~is_done(st, s)
        agent, key = self.agent.end_trial(ag, s.key, rp, tk.epoch, p)
        task, hist = schedule.end_trial(st, tk, s.hist, rp, agent.w, ag.ico.w1, ag.v_prev)
        sens = sensors_mod.reset_trial(s.sensors, self.reset_mask, st.distance_filter_reset)
        new = LoopState(key=key, body=s.body, sensors=sens, agent=agent, task=task, hist=s.hist)
        new = tree_where(rp, new, s)
        return new.replace(hist=hist)

    def control(self, s: LoopState, p: Params, gate=None):
        """One control step; with ``gate`` (a bool) the step is applied only where it is True.

        A gated-off step leaves the state bitwise unchanged: the weight / increment arrays get
        -0.0 added at the window's units (x + -0.0 == x for every float x, so the scatter stays
        in place instead of a select copying 2 x N floats), every other leaf is selected.
        """
        st, body, env, tk, nn = self.static, self.body, self.env, s.task, self.n_noise
        act = ~is_done(st, s)
        key, k = jax.random.split(s.key)
        rnd = jax.random.uniform(k, (nn + 24,), F32)  # sensor noise, the exploration's Gaussians
        g, g_seed = rbf.lane_sum(rnd[nn:nn + 12]) - 6.0, rbf.lane_sum(rnd[nn + 12:]) - 6.0
        # 1. sense, 2. input, 3. failure and 5. reward (the environment) --------------------------
        sens, obs = env.sense(s.sensors, s.body, 2.0 * rnd[:nn] - 1.0, p.env)
        x = build_input(st, obs, tk.sd)
        stepnumber = tk.stepnumber
        j = env.judge(p.env, obs, tk.sd, tk.counter, tk.final, tk.above, tk.phase_steps, stepnumber)
        failure, rw = j.failure, j.reward
        # 6.-8., 10. ICO, network, exploration, bind, learning sample (the agent) -----------------
        pc = Percept(x=x, theta=obs.theta, d_seq=j.d_seq, r=rw.r, advance=rw.advance, sd=rw.sd, failure=failure)
        sc = Schedule(act=act, stepnumber=stepnumber, epoch=tk.epoch, explore_on=tk.explore_on, diverged=tk.diverged)
        o, agent = self.agent.step(s.agent, pc, sc, g, g_seed, p, gate)
        # 9. motor command (held for the first steps of a trial, zero after the final goal) --------
        motor_on = ~failure & (stepnumber >= st.motor_hold_steps)
        motor_u = jnp.where(motor_on, o.u, tk.motor_u)
        motor_go = jnp.where(rw.final, 0.0, jnp.where(motor_on, 1.0, tk.motor_go)).astype(F32)
        # 11. move, or teleport on failure (the environment) -------------------------------------
        new_body = env.move(s.body, motor_u, motor_go, p.env, teleport=failure)
        task = tk.replace(
            sd=rw.sd, counter=rw.counter, phase_steps=j.phase_steps, stepnumber=stepnumber + 1, final=rw.final,
            above=rw.above, reset_pending=failure, motor_u=motor_u, motor_go=motor_go, diverged=o.diverged,
            total_steps=tk.total_steps + act.astype(I32),
            trial_gated=tk.trial_gated + o.gated.astype(I32), trial_samples=tk.trial_samples + o.learn.astype(I32))
        new = LoopState(key=key, body=new_body, sensors=sens, agent=agent, task=task, hist=s.hist)
        metrics = dict(u=o.u, a=o.a, v=o.v, eps=o.eps, ico=o.ico, r=rw.r, delta=o.delta, m=o.m, x=x,
                       pose=jnp.stack(body.pose(s.body)), failure=failure, learn=o.learn, ico_learned=o.ico_learned)
        if gate is not None:  # w, pend: gated in place by the agent; hist: untouched by a control step
            new = tree_where(gate, new, s)
            a = agent
            new = new.replace(agent=new.agent.replace(w=a.w, pend=a.pend, opt_c=a.opt_c, opt_a=a.opt_a))
        return new, metrics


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


def make_chunk(static: Static, body=None, unroll: int | None = None):
    """chunk(state, params, max_steps) -> state: at most max_steps steps, stops when done.

    The single-seed program is the batched one with one lane, so a single run and the same seed
    in a batch of one are bit-identical.
    """
    _, bchunk, _ = make_batch(static, body, unroll=unroll)

    def chunk(s: LoopState, p: Params, max_steps):
        return _unlane(bchunk(_lane(s), _lane(p), max_steps))

    return chunk


def make_batch(static: Static, body=None, record_weights: bool = False, unroll: int | None = None):
    """Batched runner over a leading lane axis (seeds x parameter sets), without per-lane loops.

    Returns (init, chunk, run):
      init(keys (B,), params (B,...)) -> batched LoopState
      chunk(state, params, max_steps) -> state advanced until every lane is done or max_steps
      run(keys, params) -> final batched LoopState
    The loop predicate is a scalar (any lane still running), so no per-iteration select of the
    whole carry is needed; finished lanes keep their frozen results (see make_step).
    Results equal jax.vmap(make_run(...)) lane by lane.
    """
    kinematic = body is None or isinstance(body, KinematicBody)
    body = body or make_body(static)
    k = _Kernel(static, body)
    unroll = default_unroll(kinematic) if unroll is None else int(unroll)
    vstart = jax.vmap(k.trial_start)

    def vcontrol(s, p, gate=None):
        if gate is None:
            return jax.vmap(k.control)(s, p)
        return jax.vmap(k.control, in_axes=(0, 0, None))(s, p, gate)

    vinit = jax.vmap(lambda k, p: init_state(static, body, k, p, record_weights))

    def running(s):
        return jnp.any(~is_done(static, s))

    def pending(s):  # a running lane has just ended a trial (finished lanes keep their flag)
        return jnp.any(s.task.reset_pending & ~is_done(static, s))

    def chunk(s, p, max_steps):
        return advance(vstart, vcontrol, pending, running, s, p, max_steps, unroll)

    def run(keys, p):
        return chunk(vinit(keys, p), p, jnp.asarray(_NO_LIMIT, I32))

    return vinit, chunk, run


def make_run(static: Static, body=None, record_weights: bool = False, unroll: int | None = None):
    """run(key, params) -> final LoopState: the whole learning run of one seed (jit/vmap-able).

    A batch of one lane of :func:`make_batch` (bit-identical to that seed run in a batch of one).
    """
    _, _, brun = make_batch(static, body, record_weights, unroll)

    def run(key, p: Params):
        return _unlane(brun(key[None], _lane(p)))

    return run
