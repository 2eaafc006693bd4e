"""Does brax's PPO learn Exp. 1, and in how many environment steps against the paper's learner?

    python -m experiments.ppo_exp1 [--timesteps 30000000] [--num-envs 64] [--num-evals 61]
                                   [--eval-episodes 32] [--seed 0] [--seeds 1] [--json OUT]

PPO (``brax.training.agents.ppo``, through :mod:`examples.brax_ppo`'s jax shim) trains on
:class:`lmnav.envs.brax_adapter.BraxNavEnv` of the config (Exp. 1: NIMM, kinematic body). It sees
the environment only (no ICO, no exploration unit, no learner of the paper): observation = the RL
inputs (bearings of S1, S2, G3 and SD), action = steering in [-1, 1] (times bind.final_clip 0.4),
reward = the env's (+1 on each of the 71 rewarded steps at the current subgoal), done = the
learner loop's trial end (final goal reached, phase timeout 3000 steps, failure, 10000-step cap).
An episode is one trial.

Every ``(timesteps / (num_evals - 1))`` env steps the current policy is evaluated on
``--eval-episodes`` fresh episodes (the same keys each time) until every episode is done:

* greedy (deterministic: the tanh of the mean action): ``success`` = the fraction of episodes
  that reach all targets in order (the env's final flag, the paper's test-trial criterion),
  ``phases`` = mean subgoals completed (0..3), mean return and length;
* stochastic (the behaviour policy PPO collects with), on half as many episodes: the same
  numbers, which show whether the reward reaches the training data at all.

The comparison: the paper's learner (lmnav's loop) converges when one greedy test trial reaches
the final goal; its control steps to convergence per lane (all trials, test trials included) are
read from ``--learner-lanes`` (the ablation study's ``code`` = with ICO and ``no_ico`` = without
ICO lanes, 60 seeds each). ``--json OUT`` writes everything (commit, device, command, wall and
compile time, settings, the curve, the comparison).

PPO settings are fixed before the run (docs/ppo.md says why): discount 0.999 (a horizon of
~1000 steps ~ one phase; the paper's gamma is 0.9999), GAE 0.95, lr 3e-4, entropy 1e-3, clip 0.3,
observation normalisation on, policy and value MLPs (64, 64), unroll 32, 4 minibatches of 64
x 32 steps, 4 epochs per batch, episode_length 10000 (the task's trial cap).
"""

from __future__ import annotations

import csv
import json
import math
import os
import shlex
import sys
import time
from pathlib import Path

from experiments._cli import check_args, check_out_file, fail, parser, run_guarded, write_json_report

ROOT = Path(__file__).resolve().parents[1]
LEARNER_LANES = ROOT / "docs" / "results" / "exp1_ablations_lanes.csv"

# local integer bounds (name -> (lo, hi)), checked before any work
BOUNDS = {"timesteps": (1, 200_000_000), "num_envs": (1, 4096), "episode_length": (1, 100_000),
          "unroll_length": (1, 10_000), "batch_size": (1, 65_536), "num_minibatches": (1, 1024),
          "updates_per_batch": (1, 100), "num_evals": (2, 1000), "eval_episodes": (2, 4096),
          "seed": (0, 2**31 - 1), "seeds": (1, 100), "hidden": (1, 4096)}


def _load_brax_ppo():
    """examples/brax_ppo.py (the jax shim) as a module."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("lmnav_example_brax_ppo", ROOT / "examples" / "brax_ppo.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def make_evaluator(env, n_episodes: int, max_steps: int, seed: int = 10_000):
    """jitted (policy params, deterministic) -> per-episode (final reached, phases, return, length),
    ``n_episodes`` fresh episodes (fixed keys) run until all are done or ``max_steps``."""
    import jax
    import jax.numpy as jnp

    keys = jax.random.split(jax.random.PRNGKey(seed), n_episodes)
    n_phases = env.static.n_phases

    def run(policy):
        s0 = jax.vmap(env.reset)(keys)
        z = jnp.zeros((n_episodes,), jnp.float32)
        carry0 = (s0, jnp.zeros((n_episodes,), bool), jnp.zeros((n_episodes,), bool), z, z, jnp.zeros((), jnp.int32))

        def cond(c):
            return (c[5] < max_steps) & ~jnp.all(c[1])

        def body(c):
            s, done, final, ret, length, i = c
            act, _ = policy(s.obs, jax.random.fold_in(jax.random.PRNGKey(seed), i))
            s2 = jax.vmap(env.step)(s, act)
            alive = ~done
            ret = ret + jnp.where(alive, s2.reward, 0.0)
            length = length + alive.astype(jnp.float32)
            final = final | (alive & s2.pipeline_state.final)
            # a finished env is frozen (kept as it was), so its numbers stop where it ended
            s2 = jax.tree_util.tree_map(lambda a, b: jnp.where(done.reshape(done.shape + (1,) * (a.ndim - 1)), b, a),
                                        s2, s)
            return s2, done | (s2.done > 0), final, ret, length, i + 1

        s, done, final, ret, length, _ = jax.lax.while_loop(cond, body, carry0)
        phases = jnp.where(final, n_phases, jnp.minimum(s.pipeline_state.sd, n_phases)).astype(jnp.float32)
        return final, phases, ret, length

    return run


def learner_steps(path: Path) -> dict:
    """The paper's learner (lmnav loop, kinematic Exp. 1): control steps and trials to convergence
    per lane, from an ablation study's lanes CSV (variants 'code' = with ICO, 'no_ico')."""
    import numpy as np

    if not path.is_file():
        fail(f"--learner-lanes: no such file {path}")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out = {}
    for variant, name in (("code", "with_ico"), ("no_ico", "without_ico")):
        lanes = [r for r in rows if r.get("variant") == variant]
        conv = [r for r in lanes if r.get("converged") == "True"]
        if not lanes:
            fail(f"--learner-lanes: {path} has no '{variant}' lanes")
        steps = np.array([int(r["total_steps"]) for r in conv], float)
        trials = np.array([int(r["trials"]) for r in conv], float)
        out[name] = dict(variant=variant, n=len(lanes), converged=len(conv),
                         steps_mean=float(steps.mean()), steps_median=float(np.median(steps)),
                         steps_min=float(steps.min()), steps_max=float(steps.max()),
                         steps_p90=float(np.percentile(steps, 90)),
                         trials_mean=float(trials.mean()), trials_median=float(np.median(trials)))
    return out


def _rel(path) -> str:
    p = Path(path).resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p)


def first_step(curve, key: str, at_least: float):
    """The env steps of the first evaluation with curve[key] >= at_least (None if never)."""
    return next((r["env_steps"] for r in curve if r[key] >= at_least), None)


def answer_of(curve) -> dict:
    """Where a curve crosses the success thresholds (env steps, None if never) and its best values."""
    return dict(first_greedy_success=first_step(curve, "success", 1e-9),
                greedy_success_ge_50=first_step(curve, "success", 0.5),
                greedy_success_ge_90=first_step(curve, "success", 0.9),
                final_success=curve[-1]["success"], best_success=max(r["success"] for r in curve),
                best_phases=max(r["phases"] for r in curve), first_stoch_reward=first_step(curve, "stoch_ret", 1.0))


def print_run(seed: int, res: dict) -> None:
    print(f"PPO seed {seed}:")
    print(f"{'env steps':>11} {'greedy success':>14} {'phases':>6} {'return':>7} {'stoch ret':>9}")
    for r in res["curve"]:
        print(f"{r['env_steps']:>11,} {r['success']:>14.3f} {r['phases']:>6.2f} {r['ret']:>7.1f} {r['stoch_ret']:>9.1f}")
    for k, v in res["answer"].items():
        print(f"  {k}: {v}")
    print(f"  wall {res['wall_s']} s (evaluation {res['eval_s']} s)")


def read_results(path) -> dict:
    """A results file of this CLI (bounded size, JSON only, the keys the figure reads checked)."""
    from lmnav.io.results import MAX_JSON_BYTES

    p = Path(path)
    if not p.is_file():
        fail(f"--from-json: no such file {p}")
    if p.stat().st_size > MAX_JSON_BYTES:
        fail(f"--from-json: {p} is larger than {MAX_JSON_BYTES} bytes")
    try:
        d = json.loads(p.read_text())
        ok = (isinstance(d, dict) and all(k in d for k in ("runs", "learner", "experiment", "device", "commit"))
              and all(isinstance(r.get("curve"), list) for r in d["runs"]))
    except (ValueError, AttributeError, TypeError):
        ok = False
    if not ok:
        fail(f"--from-json: {p} is not a results file of experiments.ppo_exp1")
    return d


def plot_curves(out: dict, path) -> None:
    """Greedy success and phases reached over env steps (one line per PPO seed), with the paper's
    learner's median env steps to convergence (with / without ICO) as vertical lines."""
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from lmnav.io.results import atomic_write_bytes

    fig = Figure(figsize=(8.0, 5.2), dpi=100)
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for i, run in enumerate(out["runs"]):
        x, c = [r["env_steps"] / 1e6 for r in run["curve"]], f"C{i % 10}"
        ax1.plot(x, [r["success"] for r in run["curve"]], marker=".", color=c, label=f"PPO seed {run['seed']}")
        ax2.plot(x, [r["phases"] for r in run["curve"]], marker=".", color=c, label=f"PPO seed {run['seed']} greedy")
        ax2.plot(x, [r["stoch_phases"] for r in run["curve"]], ls=":", color=c, alpha=0.8,
                 label=f"PPO seed {run['seed']} stochastic")
    for name, ls in (("with_ico", "--"), ("without_ico", "-.")):
        d = out["learner"][name]
        for ax in (ax1, ax2):
            ax.axvline(d["steps_median"] / 1e6, color="k", ls=ls, lw=1,
                       label=f"paper's learner {name.replace('_', ' ')}: median {d['steps_median'] / 1e6:.2f} M"
                       if ax is ax1 else None)
    ax1.set_ylabel("greedy success\n(all targets in order)")
    ax1.set_ylim(-0.05, 1.05)
    ax2.set_ylabel("phases completed (0-3)")
    ax2.set_ylim(-0.1, 3.1)
    ax2.set_xlabel("PPO env steps (millions)")
    ax1.legend(fontsize=7, loc="upper right")
    ax2.legend(fontsize=7, loc="upper right", ncol=2)
    ax1.set_title(f"brax PPO on {out['experiment'].removeprefix('ppo_')} ({out['device']}, commit {out['commit'][:7]})",
                  fontsize=9)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    atomic_write_bytes(Path(path), buf.getvalue())


def study(config="exp1", timesteps=30_000_000, num_envs=64, episode_length=10_000, unroll_length=32,
          batch_size=64, num_minibatches=4, updates_per_batch=4, num_evals=61, eval_episodes=32,
          learning_rate=3e-4, entropy_cost=1e-3, discounting=0.999, hidden=64, seed=0, log=print):
    """Train PPO and evaluate it along the way; returns a dict (settings, curve, wall, compile)."""
    mod = _load_brax_ppo()
    mod.install_jax_shim()
    import functools

    import jax
    import numpy as np
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo

    from lmnav.envs.brax_adapter import BraxNavEnv

    env = BraxNavEnv(config)
    ev_g = make_evaluator(env, eval_episodes, episode_length)
    ev_s = make_evaluator(env, max(eval_episodes // 2, 1), episode_length, seed=20_000)
    curve, train_metrics, t0 = [], {}, time.perf_counter()
    timing = dict(eval_s=0.0)
    compiled = {}

    def progress(step, metrics):
        train_metrics[int(step)] = {k: float(v) for k, v in metrics.items()
                                    if np.ndim(v) == 0 and k.startswith("training/")}

    def on_params(step, make_policy, params):
        t = time.perf_counter()
        if "g" not in compiled:
            compiled["g"] = jax.jit(lambda p: ev_g(make_policy(p, deterministic=True)))
            compiled["s"] = jax.jit(lambda p: ev_s(make_policy(p, deterministic=False)))
        g = jax.device_get(compiled["g"](params))
        s = jax.device_get(compiled["s"](params))
        rec = dict(env_steps=int(step), wall_s=round(time.perf_counter() - t0, 1),
                   success=float(np.mean(g[0])), phases=float(np.mean(g[1])), ret=float(np.mean(g[2])),
                   length=float(np.mean(g[3])), stoch_success=float(np.mean(s[0])),
                   stoch_phases=float(np.mean(s[1])), stoch_ret=float(np.mean(s[2])),
                   stoch_length=float(np.mean(s[3])))
        timing["eval_s"] += time.perf_counter() - t
        curve.append(rec)
        log(json.dumps(rec))

    net = functools.partial(ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=(hidden, hidden),
                            value_hidden_layer_sizes=(hidden, hidden))
    ppo.train(environment=env, num_timesteps=timesteps, episode_length=episode_length, num_envs=num_envs,
              unroll_length=unroll_length, batch_size=batch_size, num_minibatches=num_minibatches,
              num_updates_per_batch=updates_per_batch, num_evals=num_evals, learning_rate=learning_rate,
              entropy_cost=entropy_cost, discounting=discounting, gae_lambda=0.95, clipping_epsilon=0.3,
              normalize_observations=True, reward_scaling=1.0, network_factory=net, seed=seed,
              run_evals=False, progress_fn=progress, policy_params_fn=on_params,
              max_devices_per_host=1)  # one device (lmnav makes one per CPU core; the shim replicates onto one)
    wall = time.perf_counter() - t0
    for r in curve:
        r.update(train_metrics.get(r["env_steps"], {}))
    return dict(curve=curve, wall_s=round(wall, 1), eval_s=round(timing["eval_s"], 1),
                settings=dict(config=config, timesteps=timesteps, num_envs=num_envs, episode_length=episode_length,
                              unroll_length=unroll_length, batch_size=batch_size, num_minibatches=num_minibatches,
                              updates_per_batch=updates_per_batch, num_evals=num_evals,
                              eval_episodes=eval_episodes, stoch_eval_episodes=max(eval_episodes // 2, 1),
                              learning_rate=learning_rate, entropy_cost=entropy_cost, discounting=discounting,
                              gae_lambda=0.95, clipping_epsilon=0.3, normalize_observations=True,
                              hidden=[hidden, hidden], seed=seed, action_scale=env.action_scale,
                              env_steps_per_update=batch_size * unroll_length * num_minibatches))


def main(argv=None) -> int:
    ap = parser("ppo_exp1", __doc__, "seed", "seeds", "json", epilog_from=2,
                seed=dict(help="first PPO seed (default 0)"),
                seeds=dict(default=1, help="PPO runs, seeds --seed.. (default 1), one after another"),
                json=dict(help="write the results as JSON to OUT (rewritten after every run)"))
    ap.add_argument("--config", default="exp1", help="task config (default exp1)")
    ap.add_argument("--timesteps", type=int, default=30_000_000, help="PPO env steps per run (default 30,000,000)")
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--episode-length", type=int, default=10_000, help="step cap of an episode (default: "
                    "Exp. 1's trial cap 10000)")
    ap.add_argument("--unroll-length", type=int, default=32)
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--num-minibatches", type=int, default=4)
    ap.add_argument("--updates-per-batch", type=int, default=4)
    ap.add_argument("--num-evals", type=int, default=61, help="evaluations, the first at step 0 (default 61)")
    ap.add_argument("--eval-episodes", type=int, default=32, help="greedy episodes per evaluation (default 32)")
    ap.add_argument("--learning-rate", type=float, default=3e-4)
    ap.add_argument("--entropy-cost", type=float, default=1e-3)
    ap.add_argument("--discounting", type=float, default=0.999)
    ap.add_argument("--hidden", type=int, default=64, help="width of the two hidden layers (default 64)")
    ap.add_argument("--learner-lanes", default=str(LEARNER_LANES),
                    help="lanes CSV of the paper's learner (default docs/results/exp1_ablations_lanes.csv)")
    ap.add_argument("--figure", default=None, metavar="PNG", help="draw the curves (after the run, or of --from-json)")
    ap.add_argument("--from-json", default=None, metavar="JSON", help="no training: draw --figure from this results file")
    a = ap.parse_args(argv)

    def go() -> int:
        check_args(a)
        if a.from_json is not None:
            if a.figure is None:
                fail("--from-json: give --figure PNG")
            check_out_file(a.figure, "--figure")
            plot_curves(read_results(a.from_json), a.figure)
            print(f"wrote {a.figure}")
            return 0
        for name, (lo, hi) in BOUNDS.items():
            v = getattr(a, name)
            if not lo <= v <= hi:
                fail(f"--{name.replace('_', '-')}: must lie in {lo}..{hi:,}, got {v:,}")
        for name, (lo, hi) in dict(learning_rate=(0.0, 1.0), entropy_cost=(0.0, 10.0), discounting=(0.0, 1.0)).items():
            v = getattr(a, name)
            if not (math.isfinite(v) and lo <= v <= hi) or (v == 0.0 and name != "entropy_cost"):
                fail(f"--{name.replace('_', '-')}: must lie in {'[' if name == 'entropy_cost' else '('}{lo}, {hi}], got {v}")
        if (a.batch_size * a.num_minibatches) % a.num_envs:
            fail(f"--batch-size x --num-minibatches ({a.batch_size * a.num_minibatches}) must be a multiple "
                 f"of --num-envs ({a.num_envs})")
        check_out_file(a.json, "--json")
        check_out_file(a.figure, "--figure")
        learner = learner_steps(Path(a.learner_lanes))
        from lmnav.config import load_config

        load_config(a.config)  # a bad config name: one line, before any work
        import jax

        from lmnav.experiment import device_name
        from lmnav.io.report import git_commit

        def summary(runs):
            settings = dict(runs[0]["settings"], seeds=[r["seed"] for r in runs])
            settings.pop("seed")
            return dict(experiment="ppo_" + load_config(a.config).name, commit=commit, device=device_name(),
                        jax=jax.__version__, brax=__import__("brax").__version__, command=command,
                        wall_s=round(sum(r["wall_s"] for r in runs), 1), load_avg_start=load0,
                        load_avg_end=[round(x, 2) for x in os.getloadavg()], settings=settings, learner=learner,
                        learner_source=_rel(a.learner_lanes),
                        runs=[{k: v for k, v in r.items() if k != "settings"} for r in runs],
                        complete=len(runs) == a.seeds)

        commit = git_commit(ROOT)
        command = "python -m experiments.ppo_exp1 " + " ".join(shlex.quote(x) for x in (argv or sys.argv[1:]))
        load0 = [round(x, 2) for x in os.getloadavg()]
        runs = []
        for seed in range(a.seed, a.seed + a.seeds):
            res = study(a.config, a.timesteps, a.num_envs, a.episode_length, a.unroll_length, a.batch_size,
                        a.num_minibatches, a.updates_per_batch, a.num_evals, a.eval_episodes, a.learning_rate,
                        a.entropy_cost, a.discounting, a.hidden, seed,
                        log=lambda s: print(s, file=sys.stderr, flush=True))
            res["answer"] = answer_of(res["curve"])
            runs.append(dict(seed=seed, **res))
            print_run(seed, res)
            write_json_report(a.json, summary(runs))  # after every run: a cut-off study keeps its runs
        if a.figure:
            plot_curves(summary(runs), a.figure)
            print(f"wrote {a.figure}")
        for name, d in learner.items():
            print(f"paper's learner {name}: {d['steps_mean']:,.0f} env steps mean, {d['steps_median']:,.0f} median "
                  f"({d['converged']}/{d['n']} converged)")
        return 0

    return run_guarded(go)


if __name__ == "__main__":
    raise SystemExit(main())
