"""Your own ``lax.scan`` over lmnav's control step: start state, a batch of seeds and of ζ values.

    python examples/own_scan.py [--config exp1] [--steps 6000] [--seeds 4]

``make_step(static, body)`` is one pure control step of the learner (sense, reward, ICO, actor-
critic, exploration, move); ``init_state(static, body, key, params)`` is the start state of a
seed. Trial 0 is a test trial: the weights are zero and exploration is off, so u = 0 and the
robot drives straight until that trial ends (up to ~3,000 steps in Exp. 1, a phase timeout);
learning starts with trial 1. ``make_run`` / ``make_batch`` (or ``lmnav.experiment.run_study``)
run until convergence instead of a fixed number of steps.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from lmnav.config import load_config
from lmnav.envs.physics import make_body
from lmnav.loop import init_state, make_step
from lmnav.params import params_from_config, replace, static_from_config


def run(config: str = "exp1", steps: int = 6000, seeds: int = 4, zetas=(0.1, 0.3)) -> dict:
    cfg = load_config(config)
    static, params = static_from_config(cfg), params_from_config(cfg)
    body = make_body(static)  # the kinematic robot; lmnav.envs.physics.make_body(static, "mjx") for MJX
    step = make_step(static, body)

    def one_lane(key, zeta):
        p = replace(params, {"exploration.zeta": zeta})  # any traced leaf, by its config key
        s0 = init_state(static, body, key, p)

        def f(s, _):
            s, m = step(s, p)
            return s, (m["r"], m["u"], s.task.epoch)

        s, (r, u, epoch) = jax.lax.scan(f, s0, None, length=steps)
        return dict(reward=r.sum(), trials_ended=s.task.epoch - static.first_epoch, first_trial_u=jnp.abs(u[:500]).max(),
                    pose=jnp.stack(body.pose(s.body)))

    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    zs = jnp.asarray(zetas, jnp.float32)
    # seeds x zetas lanes in one jitted call: vmap over the seed keys inside a vmap over zeta
    out = jax.jit(jax.vmap(jax.vmap(one_lane, in_axes=(0, None)), in_axes=(None, 0)))(keys, zs)
    return jax.tree_util.tree_map(np.asarray, out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="exp1")
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--seeds", type=int, default=4)
    args = ap.parse_args(argv)
    out = run(args.config, args.steps, args.seeds)
    print(f"{args.config}: {args.steps} control steps per lane, {args.seeds} seeds x zeta (0.1, 0.3)")
    print(f"  max |u| over the first 500 steps (trial 0, a test trial): {out['first_trial_u'].max():.3g}")
    print(f"  trials ended per lane:\n{out['trials_ended']}")
    print(f"  summed reward per lane:\n{out['reward']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
