"""A statistics study end to end: run (with checkpoints and resume), report, write results/figures.

Used by ``python -m experiments.stats``; importable for notebooks.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np

from lmnav import experiment, loop
from lmnav.config import Config, config_to_dict
from lmnav.experiment import StudyResult

FORMAT = "lmnav-study-v1"


def fingerprint_payload(cfg: Config, seeds, seed, physics, conditions) -> dict:
    return {"format": FORMAT, "config": config_to_dict(cfg), "seeds": seeds or cfg.seeds, "seed": seed,
            "physics": physics, "conditions": list(conditions) if conditions else None}


def run_with_checkpoints(cfg: Config, seeds=None, seed=0, physics="kinematic", chunk_steps=100_000,
                         progress=None, conditions=None, checkpoint_dir: Optional[Path] = None,
                         resume=False, keep=3, should_stop: Callable[[], bool] = lambda: False,
                         body=None) -> StudyResult:
    """run_study plus orbax checkpoints of the whole batched state after every chunk.

    With ``resume`` the newest checkpoint in ``checkpoint_dir`` is restored (refused if it was
    written for a different config / seeds / physics, or if it is corrupt) and the run continues;
    the per-seed results equal those of an uninterrupted run.
    """
    state, on_chunk, start_chunk = None, None, 0
    if checkpoint_dir is not None:
        from lmnav.io import checkpoint as ckpt

        fp = ckpt.config_fingerprint(fingerprint_payload(cfg, seeds, seed, physics, conditions))
        batch = experiment.prepare(cfg, seeds, seed, conditions)
        if body is None and physics != "kinematic":
            from lmnav.envs.physics import make_body

            body = make_body(batch.static, physics)
        if resume:
            vinit = loop.make_batch(batch.static, body)[0]
            target = jax.eval_shape(vinit, batch.keys, batch.params)
            state, meta = ckpt.restore(checkpoint_dir, target, expect_fingerprint=fp)
            start_chunk = int(meta.get("chunk", 0)) + 1
        counter = {"chunk": start_chunk}

        def on_chunk(s):
            ckpt.save(checkpoint_dir, counter["chunk"], s, {"chunk": counter["chunk"], "experiment": cfg.name},
                      keep=keep, fingerprint=fp)
            counter["chunk"] += 1
            return should_stop()
    else:
        def on_chunk(s):
            return should_stop()

    return experiment.run_study(cfg, seeds=seeds, seed=seed, physics=physics, chunk_steps=chunk_steps,
                                progress=progress, state=state, on_chunk=on_chunk, conditions=conditions,
                                body=body)


def condition_summaries(res: StudyResult) -> dict:
    from lmnav.io.results import summarize

    out = {}
    for c in res.condition_names:
        lanes = res.lanes_of(c)
        tr = [res.trials[i] for i in lanes]
        s = summarize(tr)
        s["trials"] = tr
        s["diverged"] = int(res.diverged[lanes].sum())
        s["w1_mean"] = float(np.mean(res.w1[lanes]))
        s["actor_absmax_median"] = float(np.median(np.abs(res.weights[lanes, 1]).max(-1)))
        out[c] = s
    return out


def speedup(summ: dict) -> Optional[float]:
    a, b = summ.get("with_ico", {}).get("mean"), summ.get("without_ico", {}).get("mean")
    return float(b / a) if a and b else None


def report(cfg: Config, res: StudyResult) -> str:
    from lmnav.io.results import format_table

    summ = condition_summaries(res)
    text = [f"{cfg.name} ({res.physics}): {len(res.trials)} runs in one batched call on {res.device}",
            format_table({k: {kk: vv for kk, vv in v.items() if kk != 'trials'} for k, v in summ.items()},
                         cfg.paper, cfg.authors)]
    sp = speedup(summ)
    if sp is not None:
        pa = dict(cfg.paper)
        ref = (pa["without_ico"].mean / pa["with_ico"].mean) if "with_ico" in pa and "without_ico" in pa else None
        text.append(f"speed-up without/with ICO: {sp:.2f}" + (f" (paper {ref:.2f})" if ref else ""))
    for c, s in summ.items():
        text.append(f"{c}: diverged {s['diverged']}, mean final w1 {s['w1_mean']:.3f}, "
                    f"median max|w_A| {s['actor_absmax_median']:.3f}")
    text.append(f"wall {res.wall_s:.1f} s (run) + {res.compile_s:.1f} s (compile), "
                f"max control steps per lane {int(res.total_steps.max()):,}")
    return "\n".join(text)


def stats_payload(cfg: Config, res: StudyResult) -> dict:
    summ = condition_summaries(res)
    return {
        "experiment": cfg.name, "physics": res.physics, "seeds": len(res.lanes_of(res.condition_names[0])),
        "wall_s": res.wall_s, "compile_s": res.compile_s, "device": res.device,
        "conditions": {c: {k: s[k] for k in ("n", "converged", "trials", "mean", "sd", "median", "min", "max",
                                             "diverged", "w1_mean")} for c, s in summ.items()},
        "speedup": speedup(summ),
        "paper": {k: dataclasses.asdict(v) for k, v in cfg.paper},
        "authors": {k: dataclasses.asdict(v) for k, v in cfg.authors},
    }


def trace_lane(cfg: Config, res: StudyResult, lane: int, body=None):
    """Re-run one lane alone (same key, same params) recording the actor weights after every trial."""
    batch = experiment.prepare(cfg, len(res.lanes_of(res.condition_names[0])), res.extra.get("seed", 0),
                               res.condition_names)
    p = jax.tree_util.tree_map(lambda a: a[lane], batch.params)
    run = jax.jit(loop.make_run(batch.static, body, record_weights=True))
    s = run(batch.keys[lane], p)
    n = int(s.task.epoch) - batch.static.first_epoch
    return batch, s, n


def write_outputs(cfg: Config, res: StudyResult, out: Path, figures: bool = True) -> list[Path]:
    from lmnav.io import results as rio

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = [rio.write_stats(out, stats_payload(cfg, res))]
    rows = [{"seed": sd, "condition": c, "trials": t} for sd, c, t in zip(res.seeds, res.conditions, res.trials)]
    files.append(rio.write_trials_csv(out, rows))
    from lmnav.io import checkpoint as ckpt

    files.append(ckpt.save_policies(out / "policies", res.weights,
                                    {"experiment": cfg.name, "conditions": res.conditions, "seeds": res.seeds,
                                     "trials": res.trials}))
    if figures:
        files.extend(write_figures(cfg, res, out))
    return files


def write_figures(cfg: Config, res: StudyResult, out: Path) -> list[Path]:
    from lmnav.io import plots
    from lmnav.rollout import greedy_rollout

    files = []
    summ = condition_summaries(res)
    for c in res.condition_names:
        pv = dict(cfg.paper).get(c)
        files.append(plots.plot_histogram(summ[c]["trials"], out / f"hist_{c}.png",
                                          paper_mean=pv.mean if pv else None, paper_sd=pv.sd if pv else None,
                                          title=f"{cfg.name} {c}: trials to convergence"))
    if len(res.condition_names) > 1:
        files.append(plots.plot_condition_bars({c: summ[c]["mean"] or 0.0 for c in res.condition_names},
                                               {c: summ[c]["sd"] or 0.0 for c in res.condition_names},
                                               {k: v.mean for k, v in cfg.paper}, out / "conditions.png"))
    conv = [i for i in range(len(res.trials)) if res.trials[i] is not None]
    if conv:
        lane = conv[0]
        batch, s, n = trace_lane(cfg, res, lane)
        p = jax.tree_util.tree_map(lambda a: a[lane], batch.params)
        roll = greedy_rollout(batch.static, np.asarray(s.agent.w), np.asarray(s.agent.centre0), p,
                              jax.random.PRNGKey(12345))
        tag = f"{res.conditions[lane]} seed {res.seeds[lane]}"
        files.append(plots.plot_arena(cfg, roll["pose"][:, :2], out / "arena_greedy.png",
                                      title=f"{cfg.name}: greedy path of {tag} "
                                            f"(reached {roll['reached']}/{batch.static.n_phases})"))
        files.append(plots.plot_weight_traces(np.asarray(s.hist.wa[:n]), out / "actor_weights.png",
                                              title=f"{cfg.name}: actor weights, {tag}"))
        files.append(plots.plot_ico_trace(np.asarray(s.hist.w1[:n]), out / "ico_weight.png",
                                          title=f"{cfg.name}: ICO weight w1, {tag}"))
        import csv
        import io

        buf = io.StringIO()
        wr = csv.writer(buf)
        wr.writerow(["step", "x", "y", "psi", "u", "sd"])
        for i, (pose, u, sd) in enumerate(zip(roll["pose"], roll["u"], roll["sd"])):
            wr.writerow([i, f"{pose[0]:.4f}", f"{pose[1]:.4f}", f"{pose[2]:.4f}", f"{u:.5f}", int(sd)])
        from lmnav.io.results import atomic_write_text

        files.append(atomic_write_text(out / "greedy_path.csv", buf.getvalue()))
    return files
