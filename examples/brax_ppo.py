"""A third-party trainer on an lmnav task: brax's PPO on :class:`lmnav.envs.brax_adapter.BraxNavEnv`.

    python examples/brax_ppo.py [--config exp1] [--timesteps 2000000] [--num-envs 256] [--episode-length 9000]

PPO sees the environment of :mod:`lmnav.envs.nav` (no ICO, no subgoal-definer logic beyond the SD
input, no learner of the paper): observation = the config's RL inputs x (bearings and SD for
Exp. 1), action = the steering u in [-1, 1] (times the config's final clip), reward = the subgoal
counter's +1 steps (spec §1.8), done = the learner loop's trial end. An episode is one trial.

The number that compares with the paper's learner is the env steps PPO needs until its
deterministic policy reaches the final goal: ``eval/episode_subgoal`` = 3 (Exp. 1's three
phases) and the mean evaluation reward ≈ 3 x 71 (every subgoal's 71 rewarded steps).
At a real size (30 M env steps, 3 seeds, greedy success as a curve) see experiments/ppo_exp1.py
and docs/ppo.md: with brax's usual settings PPO does not learn the whole task in that budget.

Compatibility shim: brax 0.14.2's trainers call ``jax.device_put_replicated``, which jax removed
(0.8+). :func:`install_jax_shim` puts back a version for the local devices (a stacked copy per
device, which is what ``jax.pmap`` takes); it is installed only where jax lacks the function.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp


def install_jax_shim() -> bool:
    """jax.device_put_replicated(x, devices) for brax.training on jax without it; True if installed."""
    if hasattr(jax, "device_put_replicated"):
        return False

    def device_put_replicated(x, devices):
        return jax.tree_util.tree_map(lambda a: jnp.stack([jnp.asarray(a)] * len(devices)), x)

    jax.device_put_replicated = device_put_replicated
    return True


def train(config: str = "exp1", timesteps: int = 2_000_000, num_envs: int = 256, episode_length: int = 9000,
          unroll_length: int = 20, batch_size: int = 256, num_minibatches: int = 8, num_updates_per_batch: int = 4,
          num_evals: int = 10, num_eval_envs: int = 16, learning_rate: float = 3e-4, entropy_cost: float = 1e-3,
          discounting: float = 0.99, seed: int = 0, log=print):
    """brax PPO on the config's task; returns (make_policy, params, list of eval records)."""
    install_jax_shim()
    from brax.training.agents.ppo import train as ppo

    from lmnav.envs.brax_adapter import BraxNavEnv

    env = BraxNavEnv(config)
    records, t0 = [], time.perf_counter()

    def progress(step, metrics):
        rec = dict(env_steps=int(step), wall_s=round(time.perf_counter() - t0, 1),
                   reward=float(metrics.get("eval/episode_reward", float("nan"))),
                   subgoal=float(metrics.get("eval/episode_subgoal", float("nan"))),
                   rewarded=float(metrics.get("eval/episode_rewarded", float("nan"))),
                   length=float(metrics.get("eval/avg_episode_length", float("nan"))))
        records.append(rec)
        log(json.dumps(rec))

    make_policy, params, _ = ppo.train(
        environment=env, num_timesteps=timesteps, episode_length=episode_length, num_envs=num_envs,
        unroll_length=unroll_length, batch_size=batch_size, num_minibatches=num_minibatches,
        num_updates_per_batch=num_updates_per_batch, num_evals=num_evals, num_eval_envs=num_eval_envs,
        learning_rate=learning_rate, entropy_cost=entropy_cost, discounting=discounting,
        normalize_observations=True, deterministic_eval=True, seed=seed, progress_fn=progress,
        max_devices_per_host=1)  # one device: the shim above replicates onto one device only
    return make_policy, params, records


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="exp1")
    ap.add_argument("--timesteps", type=int, default=2_000_000)
    ap.add_argument("--num-envs", type=int, default=256)
    ap.add_argument("--episode-length", type=int, default=9000)
    ap.add_argument("--unroll-length", type=int, default=20)
    ap.add_argument("--batch-size", type=int, default=256)
    ap.add_argument("--num-minibatches", type=int, default=8)
    ap.add_argument("--num-evals", type=int, default=10)
    ap.add_argument("--num-eval-envs", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="write the eval records as JSON here")
    a = ap.parse_args(argv)
    _, _, records = train(a.config, a.timesteps, a.num_envs, a.episode_length, a.unroll_length, a.batch_size,
                          a.num_minibatches, num_evals=a.num_evals, num_eval_envs=a.num_eval_envs, seed=a.seed)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(dict(args=vars(a), device=str(jax.devices()[0]), records=records), f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
