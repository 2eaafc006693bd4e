"""A statistics study end to end: run (with checkpoints and resume), report, write results/figures.

Used by ``python -m experiments.stats``; importable for notebooks::

    res = run_with_checkpoints(cfg, seeds=4, chunk_steps=20_000, checkpoint_dir="ck")
    print(report(cfg, res))
    write_outputs(cfg, res, "out")      # stats.json, trials.csv, tests.csv, policies/, figures

Checkpoints (``checkpoint_dir``): the whole batched loop state is saved after every chunk with
orbax (``lmnav.io.checkpoint``: per-leaf sha256, no pickle), the newest ``keep`` are kept. Each
carries the study identity (config, seeds, base seed, physics, conditions) as a fingerprint, the
chunk size and, for a physics body, its geometry and device count (``body_layout``).
``resume=True`` restores the newest one and continues; the per-lane results are then bitwise
those of an uninterrupted run with the same chunk size: ``run_study`` picks the batch width of
each chunk (lane compaction) from the state at the chunk boundary only, and the
saved state is that state, bit for bit. On the CPU a lane's arithmetic does not depend on the
batch width (>= 2) it runs in (``lmnav._xla_cpu``); on other devices that is not guaranteed, so
the chunk size (hence the width schedule) of a resumed run must match.

Divergence: the loop stops a lane whose weights become non-finite (``task.diverged``); in
addition any lane whose final weights or ICO weight are non-finite is reported as diverged here.
A diverged lane is never counted as converged; reports, ``stats.json`` and ``trials.csv`` list
the diverged seeds.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Optional

import jax
import numpy as np

from lmnav import experiment, loop, runner
from lmnav.config import Config, config_to_dict
from lmnav.envs import physics as physics_registry
from lmnav.experiment import StudyResult
from lmnav.safeio import out_file, safe_name  # noqa: F401 - safe_name: re-exported (one place: lmnav.safeio)

FORMAT = "lmnav-study-v2"
POLICIES_FORMAT = "lmnav-study-policies-1"
ROLLOUT_KEY = 12345  # PRNG key of the greedy rollouts (figures and experiments.replay)
PATH_COLUMNS = ("step", "x", "y", "psi", "u", "sd")


# --------------------------------------------------------------------------------------------
# Study identity (what a checkpoint must match to be resumed)
# --------------------------------------------------------------------------------------------


def study_identity(cfg: Config, seeds, seed, physics, condition_names) -> dict:
    """Plain data naming a study: config (with every --set applied), seeds, base seed, physics,
    conditions (in config order). Its fingerprint guards --resume."""
    return {"format": FORMAT, "experiment": cfg.name, "config": config_to_dict(cfg), "seeds": int(seeds or cfg.seeds),
            "seed": int(seed), "physics": physics, "conditions": list(condition_names)}


def fingerprint_payload(cfg: Config, seeds, seed, physics, conditions) -> dict:
    names = [c for c, _ in cfg.conditions]
    if conditions:
        names = [c for c in names if c in set(conditions)]
    return study_identity(cfg, seeds, seed, physics, names)


def _flatten(d, prefix="") -> dict:
    out = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}{k}."))
    elif isinstance(d, list) and any(isinstance(x, (dict, list)) for x in d):
        for i, v in enumerate(d):
            out.update(_flatten(v, f"{prefix}{i}."))
    else:
        out[prefix[:-1]] = d
    return out


def describe_difference(saved: dict, now: dict, limit: int = 6) -> str:
    """'seeds: 2 (checkpoint) vs 3 (now); learning.epoch_cap: 6 vs 7' for two study identities."""
    a, b = _flatten(saved or {}), _flatten(now)
    keys = [k for k in ("experiment", "seeds", "seed", "physics", "conditions", "format") if k in a or k in b]
    keys += sorted(k for k in set(a) | set(b) if k not in keys)
    diffs = [f"{k.removeprefix('config.')}: {a.get(k, '<absent>')!r} (checkpoint) vs {b.get(k, '<absent>')!r} (now)"
             for k in keys if a.get(k, "<absent>") != b.get(k, "<absent>")]
    if not diffs:
        return "the study settings differ (code version?)"
    more = f"; and {len(diffs) - limit} more" if len(diffs) > limit else ""
    return "; ".join(diffs[:limit]) + more


def body_layout(batch, body, devices=None) -> dict:
    """What else fixes a physics lane's last bits, beside the study identity: the body's geometry
    (``--geometry``) and the device count its lanes are sharded over (an MJX lane's bits depend
    on its batch width). Empty for the default (kinematic) body, whose lanes are bitwise the same
    on any device count. Saved with every checkpoint and checked on resume (not part of the
    fingerprint, so checkpoints written before it was saved still resume)."""
    if body is None:
        return {}
    out = {"devices": int(runner.study_devices(int(batch.keys.shape[0]), devices, layout_independent=False))}
    geom = getattr(body, "geom", None)
    if geom is not None and dataclasses.is_dataclass(geom):
        out["geometry"] = dataclasses.asdict(geom)
    return out


def check_layout(saved: Optional[dict], now: dict, d) -> None:
    """Refuse a resume whose body layout differs from the checkpoint's (``body_layout``). A
    checkpoint without one (written before lmnav saved it) is accepted as it is."""
    from lmnav.io import checkpoint as ckpt

    if saved is not None and _flatten(saved) != _flatten(now):
        raise ckpt.CheckpointError(
            f"--resume: the checkpoint in {d} was written with another physics layout "
            f"({describe_difference(saved, now)}); resume with the same --geometry and --devices "
            "(a physics lane's last bits depend on both)")


# --------------------------------------------------------------------------------------------
# Running with checkpoints
# --------------------------------------------------------------------------------------------


class _DropLoopClosedNoise(io.TextIOBase):
    """A sys.stderr wrapper that drops the 'RuntimeError: Event loop is closed' tracebacks which
    orbax / tensorstore worker threads print after a failed (corrupt or truncated) read: the read
    has already raised a CheckpointError, the tracebacks are noise that hides the one-line error."""

    _NOISE = ("self._check_closed()", "raise RuntimeError('Event loop is closed')",
              "RuntimeError: Event loop is closed")

    def __init__(self, real):
        self.real, self.buf, self.pending, self.lock = real, "", 0, threading.Lock()

    def _noise(self, line: str) -> bool:
        t = line.strip()
        return t in self._NOISE or (t.startswith('File "') and "asyncio" in t and "base_events.py" in t
                                    and ("call_soon_threadsafe" in t or "_check_closed" in t))

    def _line(self, line: str) -> None:
        if line.strip() == "Traceback (most recent call last):":
            self.pending += 1
        elif self._noise(line):
            if line.strip().startswith('File "') and "call_soon_threadsafe" in line and self.pending:
                self.pending -= 1  # that header opened a noise traceback
        else:
            self.real.write("Traceback (most recent call last):\n" * self.pending + line)
            self.pending = 0

    def write(self, s):
        with self.lock:
            self.buf += s
            while "\n" in self.buf:
                line, self.buf = self.buf.split("\n", 1)
                self._line(line + "\n")
        return len(s)

    def flush(self):
        self.real.flush()

    def drain(self):
        with self.lock:
            self.real.write("Traceback (most recent call last):\n" * self.pending + self.buf)
            self.pending, self.buf = 0, ""
            self.real.flush()

    def isatty(self):
        return self.real.isatty()

    def fileno(self):
        return self.real.fileno()


@contextlib.contextmanager
def quiet_async_noise(wait_on_error_s: float = 0.5):
    """Filter orbax's 'Event loop is closed' noise from sys.stderr while reading a checkpoint;
    after a failed read, wait briefly so that the worker threads print (and are filtered) first."""
    real, real_hook = sys.stderr, sys.unraisablehook
    filt = _DropLoopClosedNoise(real)

    def hook(u):
        if not (isinstance(u.exc_value, RuntimeError) and "Event loop is closed" in str(u.exc_value)):
            real_hook(u)

    sys.stderr, sys.unraisablehook = filt, hook
    try:
        yield
    except BaseException:
        time.sleep(wait_on_error_s)
        raise
    finally:
        sys.stderr, sys.unraisablehook = real, real_hook
        filt.drain()


def _short(e, limit: int = 260) -> str:
    text = " ".join(str(e).split())
    return text if len(text) <= limit else text[: limit - 5] + " ...)"


def _older_hint(d: Path, step: int) -> str:
    from lmnav.io import checkpoint as ckpt

    older = [s for s in ckpt.all_steps(d) if s != step]
    if not older:
        return ""
    return (f"; older checkpoints exist (chunks {', '.join(map(str, older))}): move {d / str(step)} away "
            "to resume from the previous one")


def _resume_state(d: Path, batch, body, ident: dict, fp: str, chunk_steps: int, layout: Optional[dict] = None):
    from lmnav.io import checkpoint as ckpt

    step = ckpt.latest_step(d) if d.is_dir() else None
    if step is None:
        raise ckpt.CheckpointError(f"--resume: no checkpoint in {d} (nothing to resume; run without --resume "
                                   "to start, with the same --checkpoint-dir)")
    try:  # read the metadata first, to say what differs if the study does not match
        with quiet_async_noise():
            raw = ckpt.read_meta(d, step)
    except ckpt.CheckpointError as e:
        raise ckpt.CheckpointError(f"--resume: {_short(e)}{_older_hint(d, step)}") from e
    if raw.get("fingerprint") != fp:
        saved = (raw.get("user") or {}).get("study")
        raise ckpt.CheckpointError(
            f"--resume: the checkpoint in {d} belongs to a different study ({describe_difference(saved, ident)}); "
            "resume with the same experiment, --set, --seeds, --seed, --physics and --condition, "
            "or use another --checkpoint-dir")
    user = raw.get("user") or {}
    if int(user.get("chunk_steps", chunk_steps)) != int(chunk_steps):
        raise ckpt.CheckpointError(
            f"--resume: the checkpoint in {d} was written with --chunk-steps {user.get('chunk_steps')}, not "
            f"{chunk_steps}; resume with the same chunk size (the lane-compaction schedule, and with it the "
            "last bits of the results, depend on it)")
    check_layout(user.get("layout"), layout or {}, d)
    vinit = loop.make_batch(batch.static, body)[0]
    target = jax.eval_shape(vinit, batch.keys, batch.params)
    try:
        with quiet_async_noise():
            state, meta = ckpt.restore(d, target, step=step, expect_fingerprint=fp)
    except ckpt.CheckpointError as e:
        raise ckpt.CheckpointError(f"--resume: {_short(e)}{_older_hint(d, step)}") from e
    return state, meta


def run_with_checkpoints(cfg: Config, seeds=None, seed=0, physics=physics_registry.DEFAULT, chunk_steps=100_000,
                         progress=None, conditions=None, checkpoint_dir: Optional[Path] = None,
                         resume=False, keep=3, should_stop: Callable[[], bool] = lambda: False,
                         body=None, stop_after_chunks: Optional[int] = None,
                         devices: Optional[int] = None) -> StudyResult:
    """run_study plus orbax checkpoints of the whole batched state after every chunk.

    ``progress(summary)`` is called after every chunk (the keys of ``runner.progress_summary``
    plus ``elapsed_s`` counted over every session of a resumed run, and ``diverged``).
    ``should_stop()`` (e.g. a SIGINT flag) or ``stop_after_chunks`` (chunks of this call) end the
    run after the current chunk, once it is saved; ``res.extra['stopped_early']`` is then True
    (never when every lane has finished anyway).

    Without ``resume`` the checkpoint directory must hold no checkpoint (refused: it would mix
    two runs). With ``resume`` the newest checkpoint is restored and the run continues; refused
    (:class:`~lmnav.io.checkpoint.CheckpointError`) when there is none, when it was written for a
    different config / seeds / base seed / physics / conditions or chunk size, for a physics
    ``body`` with another geometry or device count (:func:`body_layout`), or when it is truncated
    or corrupt. The per-lane results equal those of an uninterrupted run bit for bit
    (on the CPU also when it resumes on another device count). ``devices``: as in ``run_study``.
    """
    from lmnav.io import checkpoint as ckpt

    if resume and checkpoint_dir is None:
        raise ValueError("resume needs a checkpoint_dir")
    if keep is not None and int(keep) < 1:
        raise ValueError(f"keep must be >= 1, got {keep}")
    batch = experiment.prepare(cfg, seeds, seed, conditions)
    body = physics_registry.body_unless_default(batch.static, physics, body)
    ident = study_identity(cfg, seeds, seed, physics, batch.condition_names)
    fp = ckpt.config_fingerprint(ident)
    layout = body_layout(batch, body, devices)
    state, start_chunk, offset, resumed_from, widths = None, 0, 0.0, None, []
    d = Path(checkpoint_dir) if checkpoint_dir is not None else None
    if d is not None:
        if d.exists() and not d.is_dir():
            raise ckpt.CheckpointError(f"--checkpoint-dir {d}: exists and is not a directory")
        if resume:
            state, meta = _resume_state(d, batch, body, ident, fp, chunk_steps, layout)
            start_chunk = int(meta.get("chunk", meta["step"])) + 1
            offset = float(meta.get("elapsed_s") or 0.0)
            resumed_from = int(meta["step"])
            widths = [int(w) for w in meta.get("widths") or []]
        else:
            steps = ckpt.all_steps(d)
            if steps:
                raise ckpt.CheckpointError(
                    f"--checkpoint-dir {d} already holds checkpoints (chunks {steps[0]}..{steps[-1]}); add --resume "
                    "to continue that run, or give an empty directory")

    static = batch.static
    last: dict = {}
    counter = {"chunk": start_chunk, "session": 0}

    def grab(summ):
        last.clear()
        last.update(summ)

    def on_chunk(full):
        counter["session"] += 1
        done = np.asarray(loop.is_done(static, full))
        summ = dict(last)
        summ["elapsed_s"] = offset + float(summ.get("elapsed_s", 0.0))
        summ["diverged"] = int(np.asarray(full.task.diverged).sum())
        widths.append(int(summ.get("width", 0)))
        if progress is not None:
            progress(summ)
        if d is not None:
            ckpt.save(d, counter["chunk"], full,
                      {"chunk": counter["chunk"], "experiment": cfg.name, "chunk_steps": int(chunk_steps),
                       "elapsed_s": summ["elapsed_s"], "finished": bool(done.all()), "lanes_done": int(done.sum()),
                       "width": widths[-1], "widths": widths, "study": ident,
                       **({"layout": layout} if layout else {})},
                      keep=keep, fingerprint=fp)
        counter["chunk"] += 1
        if done.all():
            return False
        return bool(should_stop()) or (stop_after_chunks is not None and counter["session"] >= stop_after_chunks)

    res = experiment.run_study(cfg, seeds=seeds, seed=seed, physics=physics, chunk_steps=chunk_steps,
                               progress=grab, state=state, on_chunk=on_chunk, conditions=conditions, body=body,
                               devices=devices)
    finalize(res)
    res.extra.update(chunk_steps=int(chunk_steps), widths=list(widths), chunks=counter["chunk"],
                     chunks_this_session=counter["session"], resumed_from_chunk=resumed_from,
                     elapsed_total_s=offset + res.wall_s, fingerprint=fp,
                     identity=ident, checkpoint_dir=str(d) if d is not None else None)
    return res


def finalize(res: StudyResult) -> StudyResult:
    """Lanes with non-finite final weights / ICO weight count as diverged (never as converged);
    keeps ``centre0`` of every lane (needed to replay the policies)."""
    full = res.extra.get("state")
    if full is not None:
        res.extra["centre0"] = np.asarray(full.agent.centre0)
    w = np.asarray(res.weights)
    nonfinite = ~np.isfinite(w.reshape(w.shape[0], -1)).all(axis=1) | ~np.isfinite(np.asarray(res.w1))
    res.extra["diverged_by_loop"] = np.asarray(res.diverged).copy()
    res.diverged = np.asarray(res.diverged) | nonfinite
    res.converged = np.asarray(res.converged) & ~res.diverged
    res.trials = [None if dv else t for t, dv in zip(res.trials, res.diverged)]
    return res


# --------------------------------------------------------------------------------------------
# Summaries and report
# --------------------------------------------------------------------------------------------


def _finite_stat(fn, values):
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(fn(v)) if v.size else None


def condition_summaries(res: StudyResult) -> dict:
    from lmnav.io.results import summarize

    out = {}
    for c in res.condition_names:
        lanes = res.lanes_of(c)
        tr = [res.trials[i] for i in lanes]
        s = summarize(tr)
        s["trials"] = tr
        div = [res.seeds[i] for i in lanes if res.diverged[i]]
        s["diverged"] = len(div)
        s["diverged_seeds"] = div
        s["capped_seeds"] = [res.seeds[i] for i in lanes if res.trials[i] is None and not res.diverged[i]]
        ok = [i for i in lanes if not res.diverged[i]]
        s["w1_mean"] = _finite_stat(np.mean, res.w1[ok]) if ok else None
        s["actor_absmax_median"] = (_finite_stat(np.median, np.abs(res.weights[ok, 1]).max(-1)) if ok else None)
        out[c] = s
    return out


def speedup(summ: dict) -> Optional[float]:
    a, b = summ.get("with_ico", {}).get("mean"), summ.get("without_ico", {}).get("mean")
    return float(b / a) if a and b else None


def test_progress(res: StudyResult, lane: int, first_epoch: int = 0) -> list[tuple[int, int, int]]:
    """(E, phases reached, control steps) of every test trial a lane ran, in order (E = the
    epoch counter of the test trial; first_epoch: the config's learning.first_epoch)."""
    h = res.history
    n = int(res.epochs[lane])
    idx = np.flatnonzero(np.asarray(h["test"][lane][:n]))
    return [(int(i) + first_epoch, int(h["reached"][lane][i]), int(h["steps"][lane][i])) for i in idx]


def stuck_phase(tests: list[tuple[int, int, int]], last: int = 20) -> Optional[dict]:
    """Where a censored run's greedy policy stopped: the phase most of its last ``last`` test
    trials ended in, and the first test after which no test got further (None without tests)."""
    if not tests:
        return None
    tail = [r for _, r, _ in tests[-last:]]
    phase = int(np.bincount(tail).argmax())
    since = len(tests)
    while since > 0 and tests[since - 1][1] <= phase:
        since -= 1
    return {"phase": phase, "tests_ending_there": sum(r == phase for r in tail), "of_last": len(tail),
            "no_test_further_since_trial": tests[since][0] if since < len(tests) else None,
            "first_test_trial": tests[0][0]}


def censored_detail(cfg: Config, res: StudyResult) -> dict:
    """Per condition: for each seed that hit the epoch cap, where its test trials stopped ({} for a
    result without per-trial history)."""
    if not res.history:
        return {}
    seq = list(cfg.arena.sequence)
    first = cfg.learning.first_epoch
    out = {}
    for c in res.condition_names:
        rows = []
        for i in res.lanes_of(c):
            if res.trials[i] is not None or res.diverged[i]:
                continue
            sp = stuck_phase(test_progress(res, i, first))
            if sp is not None:
                sp["target"] = seq[sp["phase"]] if sp["phase"] < len(seq) else "final goal reached"
            rows.append({"seed": int(res.seeds[i]), **(sp or {})})
        out[c] = rows
    return out


def _seed_list(seeds) -> str:
    return ", ".join(str(s) for s in seeds[:20]) + (f", ... ({len(seeds)} in all)" if len(seeds) > 20 else "")


def report(cfg: Config, res: StudyResult) -> str:
    from lmnav.io.results import format_table

    summ = condition_summaries(res)
    censored = censored_detail(cfg, res)
    drop = ("trials", "diverged_seeds", "capped_seeds")
    text = [f"{cfg.name} ({res.physics}): {len(res.trials)} runs in one batched call on {res.device}",
            format_table({k: {kk: vv for kk, vv in v.items() if kk not in drop} for k, v in summ.items()},
                         cfg.paper, cfg.authors)]
    sp = speedup(summ)
    if sp is not None:
        pa = dict(cfg.paper)
        ref = (pa["without_ico"].mean / pa["with_ico"].mean) if "with_ico" in pa and "without_ico" in pa else None
        text.append(f"speed-up without/with ICO: {sp:.2f}" + (f" (paper {ref:.2f})" if ref else ""))
    for c, s in summ.items():
        w1 = "-" if s["w1_mean"] is None else f"{s['w1_mean']:.3f}"
        am = "-" if s["actor_absmax_median"] is None else f"{s['actor_absmax_median']:.3f}"
        text.append(f"{c}: converged {s['converged']}/{s['n']}, hit the epoch cap {len(s['capped_seeds'])}, "
                    f"diverged {s['diverged']}; mean final w1 {w1}, median max|w_A| {am}")
        for row in censored.get(c, []):
            if "phase" in row:
                since = row["no_test_further_since_trial"]
                if since is None:
                    tail = ""
                elif since == row["first_test_trial"]:
                    tail = "; no test ever got further"
                else:
                    tail = f"; no test got further since trial {since}"
                text.append(f"  epoch cap, seed {row['seed']}: {row['tests_ending_there']} of its last {row['of_last']} "
                            f"test trials ended in phase {row['phase']} (before {row['target']}){tail}")
        if s["diverged_seeds"]:
            text.append(f"  DIVERGED (non-finite weights; stopped, not counted as converged): seeds "
                        f"{_seed_list(s['diverged_seeds'])}")
    wall = f"wall {res.wall_s:.1f} s (run) + {res.compile_s:.1f} s (compile)"
    if res.extra.get("resumed_from_chunk") is not None:
        wall += (f"; resumed after chunk {res.extra['resumed_from_chunk']}, "
                 f"{res.extra.get('elapsed_total_s', res.wall_s):.1f} s run time over all sessions")
    text.append(f"{wall}, max control steps per lane {int(res.total_steps.max()):,}")
    return "\n".join(text)


def stats_payload(cfg: Config, res: StudyResult) -> dict:
    summ = condition_summaries(res)
    keys = ("n", "converged", "trials", "mean", "sd", "median", "min", "max", "diverged", "diverged_seeds",
            "capped_seeds", "w1_mean")
    out = {
        "experiment": cfg.name, "physics": res.physics, "seeds": len(res.lanes_of(res.condition_names[0])),
        "seed": res.extra.get("seed", 0), "wall_s": res.wall_s, "compile_s": res.compile_s, "device": res.device,
        "conditions": {c: {k: s[k] for k in keys} for c, s in summ.items()},
        "censored": censored_detail(cfg, res),
        "speedup": speedup(summ),
        "paper": {k: dataclasses.asdict(v) for k, v in cfg.paper},
        "authors": {k: dataclasses.asdict(v) for k, v in cfg.authors},
        "config": config_to_dict(cfg),  # the study's whole config, --set overrides included
    }
    for k in ("chunk_steps", "chunks", "resumed_from_chunk", "elapsed_total_s", "fingerprint", "trace"):
        if k in res.extra:
            out[k] = res.extra[k]
    return out


TESTS_FILE = "tests.csv"


def tests_csv_text(cfg: Config, res: StudyResult) -> str:
    """tests.csv: one row per test trial of every lane: seed, condition, trial (E), phases reached,
    control steps (how far each seed's greedy policy got over the run)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(("seed", "condition", "trial", "reached", "steps"))
    for i, (sd, c) in enumerate(zip(res.seeds, res.conditions)):
        for e, r, n in test_progress(res, i, cfg.learning.first_epoch):
            w.writerow([sd, c, e, r, n])
    return buf.getvalue()


def trials_csv_text(res: StudyResult) -> str:
    """trials.csv: seed, condition, trials (empty unless converged), converged, diverged, status, epochs."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(("seed", "condition", "trials", "converged", "diverged", "status", "epochs"))
    for i, (sd, c, t) in enumerate(zip(res.seeds, res.conditions, res.trials)):
        dv = bool(res.diverged[i])
        status = "diverged" if dv else ("converged" if t is not None else "epoch_cap")
        w.writerow([sd, c, "" if t is None else int(t), int(t is not None), int(dv), status, int(res.epochs[i])])
    return buf.getvalue()


# --------------------------------------------------------------------------------------------
# Output files
# --------------------------------------------------------------------------------------------


def policies_meta(cfg: Config, res: StudyResult) -> dict:
    c0 = res.extra.get("centre0")
    if c0 is None:
        raise ValueError("policies_meta: the result has no centre0 (run it with run_with_checkpoints)")
    return {"format": POLICIES_FORMAT, "experiment": cfg.name, "config": config_to_dict(cfg),
            "physics": res.physics, "seed": int(res.extra.get("seed", 0)),
            "seeds_per_condition": len(res.lanes_of(res.condition_names[0])),
            "condition_names": list(res.condition_names), "conditions": list(res.conditions),
            "seeds": [int(s) for s in res.seeds], "trials": res.trials,
            "converged": [bool(x) for x in res.converged], "diverged": [bool(x) for x in res.diverged],
            "centre0": np.asarray(c0, np.float32).tolist(), "fingerprint": res.extra.get("fingerprint", ""),
            # the lane-compaction schedule: lets experiments.replay --animate re-run a lane bitwise
            "chunk_steps": res.extra.get("chunk_steps"), "widths": list(res.extra.get("widths") or [])}


def write_outputs(cfg: Config, res: StudyResult, out: Path, figures: bool = True, body=None,
                  log: Optional[Callable[[str], None]] = None, argv=None, sets=()) -> list[Path]:
    """stats.json, trials.csv, tests.csv, policies/ (weights + centre0 of every lane), figures,
    report.html (``argv``/``sets``: the command line and overrides it records), then manifest.json.

    Every file is written atomically (temporary file + rename; orbax commits its directories
    the same way). stats.json is written first and rewritten with the trace check after the
    figures. The old manifest is removed first and the new one (the run id of stats.json and the
    policies, the sha256 of every file) written last: a folder without one was not finished, and
    a file whose hash differs is another run's (``lmnav.io.results.verify_outputs``).
    """
    from lmnav.io import checkpoint as ckpt
    from lmnav.io import results as rio

    out = rio.begin_outputs(out)  # no manifest until every file of this run is written
    run_id = rio.new_run_id()

    def stats():
        return rio.write_stats(out, {**stats_payload(cfg, res), "run_id": run_id})

    files = [stats()]
    files.append(rio.atomic_write_text(out / rio.TRIALS_FILE, trials_csv_text(res)))
    files.append(rio.atomic_write_text(out / TESTS_FILE, tests_csv_text(cfg, res)))
    files.append(ckpt.save_policies(out / "policies", res.weights, {**policies_meta(cfg, res), "run_id": run_id}))
    if figures:
        files.extend(write_figures(cfg, res, out, body=body, log=log))
        stats()
    from lmnav.io.report import study_report

    files.append(study_report(cfg, res, out, argv, sets))
    files.append(rio.finish_outputs(out, run_id, files, experiment=cfg.name))
    return files


def pick_trace_lane(res: StudyResult) -> Optional[int]:
    """The lane whose weights are traced: the first converged lane of the first condition (with_ico
    in Exp. 1), else the first converged lane, else the first lane that did not diverge."""
    order = [i for c in res.condition_names for i in res.lanes_of(c)]
    for pred in (lambda i: res.conditions[i] == res.condition_names[0] and res.trials[i] is not None,
                 lambda i: res.trials[i] is not None, lambda i: not res.diverged[i]):
        for i in order:
            if pred(i):
                return i
    return None


def trace_lane(cfg: Config, res: StudyResult, lane: int, body=None):
    """Re-run one lane (same key, same params) recording the actor weights after every trial.

    Returns (batch, final single-lane state, trials run, exact). The main run records no weight
    history (it would cost a (trials, units) buffer per lane); this re-run does, at the cost of
    about one lane run.

    Bitwise replay: XLA compiles a batch of width 1 differently from a wider one (on CPU a lane's
    arithmetic is bitwise the same at every width >= 2, but not at width 1). So the lane is re-run
    as two copies (batched arithmetic), compiled with the main run's options, for as many chunks
    as the main run ran at width >= 2, then alone at width 1, following the width schedule of the
    main run (``res.extra['widths']``, kept across resumes in the checkpoints). ``exact`` says
    whether that schedule was known; without it the lane runs alone from the start and may differ
    from the batched result in the last bits (and after many trials in its trial count).
    """
    batch = experiment.prepare(cfg, len(res.lanes_of(res.condition_names[0])), res.extra.get("seed", 0),
                               res.condition_names)
    body = physics_registry.body_unless_default(batch.static, res.physics, body)
    static = batch.static
    widths, chunk_steps = res.extra.get("widths"), res.extra.get("chunk_steps")
    if not widths or not chunk_steps:
        p = jax.tree_util.tree_map(lambda a: a[lane], batch.params)
        s = jax.jit(loop.make_run(static, body, record_weights=True))(batch.keys[lane], p)
        return batch, s, int(s.task.epoch) - static.first_epoch, False
    two = np.asarray([lane, lane])
    ex = runner.executor(static, 1, body, record_weights=True)  # the main run's compile options
    r = runner.run(ex, batch.keys[two], runner.take(batch.params, two), chunk_steps, select=runner.replay(widths))
    s = jax.tree_util.tree_map(lambda a: a[0], r.state)
    return batch, s, int(s.task.epoch) - static.first_epoch, True


def trace_saved_lane(cfg: Config, meta: dict, lane: int, body=None):
    """:func:`trace_lane` for one lane of saved policies (``policies_meta``): the same re-run,
    bitwise where the policies carry the width schedule (saved since report.html / --animate)."""
    import types

    conds = list(meta["conditions"])
    like = types.SimpleNamespace(
        condition_names=list(meta["condition_names"]), physics=meta.get("physics", physics_registry.DEFAULT),
        lanes_of=lambda c: [i for i, x in enumerate(conds) if x == c],
        extra={"seed": int(meta["seed"]), "widths": meta.get("widths"), "chunk_steps": meta.get("chunk_steps")})
    return trace_lane(cfg, like, lane, body)


def path_csv_text(roll: dict) -> str:
    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\n")
    wr.writerow(PATH_COLUMNS)
    for i, (pose, u, sd) in enumerate(zip(roll["pose"], roll["u"], roll["sd"])):
        wr.writerow([i, f"{pose[0]:.6f}", f"{pose[1]:.6f}", f"{pose[2]:.6f}", f"{u:.6f}", int(sd)])
    return buf.getvalue()


def write_figures(cfg: Config, res: StudyResult, out: Path, body=None,
                  log: Optional[Callable[[str], None]] = None) -> list[Path]:
    """The paper's figures: a histogram of trials to convergence per condition (paper mean +- sd
    marked), the with/without-ICO bars (several conditions), and for one lane (see
    :func:`pick_trace_lane`) the actor weight traces, the ICO weight trace, and the greedy path
    of its final policy (+ greedy_path.csv)."""
    from lmnav.io import plots
    from lmnav.io.results import atomic_write_text
    from lmnav.rollout import greedy_rollout

    out = Path(out)
    log = log or (lambda m: None)
    files = []
    summ = condition_summaries(res)
    for c in res.condition_names:
        pv = dict(cfg.paper).get(c)
        files.append(plots.plot_histogram(summ[c]["trials"], out_file(out, f"hist_{c}.png"),
                                          paper_mean=pv.mean if pv else None, paper_sd=pv.sd if pv else None,
                                          title=f"{cfg.name} {c}: trials to convergence"))
    if len(res.condition_names) > 1:
        files.append(plots.plot_condition_bars({c: summ[c]["mean"] for c in res.condition_names},
                                               {c: summ[c]["sd"] for c in res.condition_names},
                                               {k: v.mean for k, v in cfg.paper}, out / "conditions.png",
                                               title=f"{cfg.name}: mean trials to convergence\n(converged: "
                                                     + ", ".join(f"{c} {summ[c]['converged']}/{summ[c]['n']}"
                                                                 for c in res.condition_names) + ")",
                                               counts={c: (summ[c]["converged"], summ[c]["n"])
                                                       for c in res.condition_names}))
    lane = pick_trace_lane(res)
    if lane is None:
        log("figures: every lane diverged, no weight traces or greedy path")
        res.extra["trace"] = None
        return files
    tag = f"{res.conditions[lane]} seed {res.seeds[lane]}"
    log(f"figures: re-running {tag} to record its weights (the main run does not record them)")
    batch, s, n, exact = trace_lane(cfg, res, lane, body)
    conv_t = bool(s.task.converged) and not bool(s.task.diverged)
    wdiff = np.abs(np.asarray(s.agent.w, np.float64) - np.asarray(res.weights[lane], np.float64))
    res.extra["trace"] = {
        "lane": int(lane), "condition": res.conditions[lane], "seed": int(res.seeds[lane]),
        "trials_batched": res.trials[lane], "trials_trace": int(s.task.trials) if conv_t else None,
        "epochs_batched": int(res.epochs[lane]), "epochs_trace": int(n),
        "max_abs_weight_diff": float(np.nanmax(wdiff)) if np.isfinite(wdiff).any() else None,
        "schedule_replayed": exact,
        "bitwise_equal": bool(np.array_equal(np.asarray(s.agent.w), np.asarray(res.weights[lane]), equal_nan=True)),
    }
    tr = res.extra["trace"]
    if not tr["bitwise_equal"]:
        log(f"figures: warning: the re-run of {tag} is not bitwise the batched run (max weight difference "
            f"{tr['max_abs_weight_diff']}; {n} trials vs {tr['epochs_batched']}): the traces show the re-run")
    files.append(plots.plot_weight_traces(np.asarray(s.hist.wa[:n]), out / "actor_weights.png",
                                          title=f"{cfg.name}: actor weights, {tag}"))
    files.append(plots.plot_ico_trace(np.asarray(s.hist.w1[:n]), out / "ico_weight.png",
                                      title=f"{cfg.name}: ICO weight w1, {tag}"))
    p = jax.tree_util.tree_map(lambda a: a[lane], batch.params)
    c0 = res.extra.get("centre0")
    c0 = np.asarray(s.agent.centre0) if c0 is None else np.asarray(c0[lane])
    roll = greedy_rollout(batch.static, np.asarray(res.weights[lane]), c0, p, jax.random.PRNGKey(ROLLOUT_KEY),
                          body=body)
    files.append(plots.plot_arena(cfg, roll["pose"][:, :2], out / "arena_greedy.png",
                                  title=f"{cfg.name}: greedy path of {tag} "
                                        f"(reached {roll['reached']}/{batch.static.n_phases})"))
    files.append(atomic_write_text(out / "greedy_path.csv", path_csv_text(roll)))
    return files


def stderr_log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)
