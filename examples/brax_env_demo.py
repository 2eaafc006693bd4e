"""Drive an lmnav task through the brax Env interface with a random policy.

Builds :class:`lmnav.envs.brax_adapter.BraxNavEnv` for a config (default Exp. 1), wraps it in
brax's ``EpisodeWrapper`` and ``VmapWrapper`` (a batch of independent robots), and steps a
uniformly random steering policy for 100 control steps (1 s of Exp. 1) under ``jax.jit``,
printing the rewards. The random walk rarely reaches a subgoal within 1 s, so most rewards are 0;
pass ``--steps 3000`` for a longer drive.

    python examples/brax_env_demo.py [--config exp1] [--backend kinematic|mjx] [--batch 8] [--steps 100]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.wrappers.training import EpisodeWrapper, VmapWrapper

from lmnav.envs.brax_adapter import BraxNavEnv
from lmnav.envs.physics import BACKENDS, DEFAULT


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="exp1")
    ap.add_argument("--backend", default=DEFAULT, choices=BACKENDS)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    base = BraxNavEnv(args.config, backend=args.backend)
    env = VmapWrapper(EpisodeWrapper(base, episode_length=base.static.phase_timeout * base.static.n_phases,
                                     action_repeat=1), batch_size=args.batch)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    print(f"{args.config} / {args.backend}: observation_size {base.observation_size}, action_size "
          f"{base.action_size} (u = action * {base.action_scale}), dt {base.dt} s, batch {args.batch}")

    key = jax.random.PRNGKey(args.seed)
    key, k = jax.random.split(key)
    t0 = time.perf_counter()
    state = reset(k)
    key, k = jax.random.split(key)
    state = step(state, jax.random.uniform(k, (args.batch, 1), minval=-1.0, maxval=1.0))
    jax.block_until_ready(state.obs)
    print(f"compile (reset + step): {time.perf_counter() - t0:.1f} s")

    total = np.asarray(state.reward)
    t0 = time.perf_counter()
    for i in range(1, args.steps):
        key, k = jax.random.split(key)
        state = step(state, jax.random.uniform(k, (args.batch, 1), minval=-1.0, maxval=1.0))
        total = total + np.asarray(state.reward)
        if (i + 1) % max(1, args.steps // 5) == 0:
            print(f"step {i + 1:5d}: reward {np.asarray(state.reward)}  done {np.asarray(state.done).astype(int)}")
    wall = time.perf_counter() - t0
    x, y, psi = jax.vmap(base.pose)(state)
    print(f"summed rewards per robot: {total}")
    print("final positions (m): " + " ".join(f"({a:.2f}, {b:.2f})" for a, b in zip(np.asarray(x), np.asarray(y))))
    print(f"episode lengths: {np.asarray(state.info['steps']).astype(int)}; obs finite: "
          f"{bool(jnp.all(jnp.isfinite(state.obs)))}; {wall / max(1, args.steps - 1) * 1e3:.2f} ms per step")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
