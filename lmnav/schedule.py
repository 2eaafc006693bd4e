"""The trial schedule of Algorithm 2 (spec §1.5 step 4, §1.9): the task's counters, test trials,
the phases that still explore, convergence, the epoch count, and the per-trial history record.

:class:`TaskState` holds the environment's counters of the current trial (sd, counter,
phase_steps, final, above: the fields of :class:`lmnav.envs.nav.NavState`) together with the
learner's schedule (epoch, explore_on, convergence, divergence, the motor command held between
steps). :func:`end_trial` is the schedule's half of a trial start; :mod:`lmnav.loop` composes it
with the agent's (:meth:`lmnav.learner.agent.Agent.end_trial`).
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

F32 = jnp.float32
I32 = jnp.int32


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


def init(static, n_units: int, record_weights: bool = False) -> tuple[TaskState, History]:
    """The schedule before the first trial (epoch = first_epoch, every phase exploring)."""
    nph, cap = static.n_phases, static.epoch_cap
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
        wa=jnp.zeros((cap, n_units if record_weights else 0), F32),
    )
    return task, hist


def end_trial(static, tk: TaskState, h: History, ended, w, w1, v_prev) -> tuple[TaskState, History]:
    """The trial of epoch E has ended (where ``ended``): record it (``w``: the weights after its
    update, ``w1``: the ICO weight, ``v_prev``: V_{t-1} at its end), then after a test trial set
    the phases that still explore (none after the final goal: converged), count the epoch, and
    reset the trial's counters. The task is returned unselected (the caller selects it where
    ``ended``); the history is written only where ``ended``."""
    st, nph = static, static.n_phases
    was_test = (tk.epoch % st.test_every) == 0
    new_epoch = tk.epoch + 1
    on_after = jnp.where(tk.final, False, jnp.arange(nph) >= tk.sd)
    tested = ended & was_test
    explore_on = jnp.where(tested, on_after, tk.explore_on)
    conv_now = tested & ~jnp.any(on_after)
    hi = jnp.clip(tk.epoch - st.first_epoch, 0, st.epoch_cap - 1)

    def put(arr, val):
        return arr.at[hi].set(jnp.where(ended, val, arr[hi]))

    gated = tk.trial_gated.astype(F32) / jnp.maximum(tk.trial_samples, 1).astype(F32)
    hist = History(
        steps=put(h.steps, tk.stepnumber), reached=put(h.reached, tk.sd), test=put(h.test, was_test),
        w1=put(h.w1, w1), wa_absmax=put(h.wa_absmax, jnp.max(jnp.abs(w[1]))), gated=put(h.gated, gated),
        wa=h.wa if h.wa.shape[-1] == 0 else put(h.wa, w[1]))
    z = jnp.zeros((), I32)
    task = tk.replace(
        sd=z, counter=z, phase_steps=z, stepnumber=z, final=jnp.zeros((), bool), above=jnp.zeros((), bool),
        reset_pending=jnp.zeros((), bool), epoch=new_epoch, explore_on=explore_on,
        converged=tk.converged | conv_now, trials=jnp.where(conv_now & ~tk.converged, new_epoch, tk.trials),
        diverged=tk.diverged | ~jnp.all(jnp.isfinite(w)) | ~jnp.isfinite(w1) | ~jnp.isfinite(v_prev),
        trial_gated=z, trial_samples=z)
    return task, hist
