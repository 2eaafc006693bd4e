"""Experiment configuration: YAML -> validated, frozen dataclasses.

A config describes one navigation task completely (arena, robot, sensors, RL inputs and RBF grid,
rewards, learner constants, exploration, ICO, final-output clips, experiment conditions). Loading
checks every key: unknown keys, wrong types, out-of-range values and inconsistent references raise
:class:`ConfigError` naming the key path (``arena.landmarks[2].radius``) and the reason.

Numbers follow ``shared/spec/original-system.md`` (the authors' code). Units: metres, seconds,
radians unless a field says otherwise; NIMM distances are the original quadratic sensor units
(m^2/1000), AMOS distances are 0.1 * metres.

:func:`load_config` accepts a name (``exp1`` -> ``lmnav/configs/exp1.yaml``, shipped inside the
package; a checkout's top-level ``configs/`` is a link to that folder) or a path, plus
``key=value`` overrides (``exploration.zeta=0.3``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import yaml

from lmnav.safeio import InputError, load_yaml_file, load_yaml_text, parse_number, safe_name

__all__ = [
    "ConfigError",
    "Config",
    "load_config",
    "config_from_dict",
    "apply_overrides",
    "config_to_dict",
    "CONFIG_DIR",
]

# the one place that decides where named configs live: inside the package, so that an installed
# lmnav (pip install ., not editable) finds them as a checkout does
CONFIG_DIR = Path(__file__).resolve().parent / "configs"


class ConfigError(ValueError):
    """A configuration problem; the message names the key path and the reason."""


def _f(default=dataclasses.MISSING, *, lo=None, hi=None, choices=None, lo_open=False, doc=""):
    """A dataclass field with validation metadata (inclusive range lo..hi, or choices)."""
    md = {"lo": lo, "hi": hi, "choices": choices, "lo_open": lo_open, "doc": doc}
    if isinstance(default, (list, dict)):
        raise TypeError("use tuples for defaults")
    return field(default=default, metadata=md)


# --------------------------------------------------------------------------------------------
# Schema
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class BoxCfg:
    """A fixed rectangular obstacle; yaw is counter-clockwise about z."""

    centre: tuple[float, float]
    size: tuple[float, float] = _f(doc="length along the box x axis, width (m)")
    yaw_deg: float = _f(0.0, lo=-360.0, hi=360.0)
    height: float = _f(1.0, lo=0.0, lo_open=True)


@dataclass(frozen=True, kw_only=True)
class LandmarkCfg:
    """A sphere the robot can sense (subgoal, goal or transmitter). Spheres never block."""

    name: str
    position: tuple[float, float]
    height: float = _f(doc="centre height above ground (m)")
    radius: float = _f(0.5, lo=0.0, lo_open=True)
    role: str = _f("subgoal", choices=("subgoal", "goal", "transmitter", "unused"))
    bearing_reset: bool = _f(True, doc="reset this landmark's bearing low-pass each trial")


@dataclass(frozen=True, kw_only=True)
class ArenaCfg:
    x_range: tuple[float, float] = _f(doc="inner wall faces, west and east (m)")
    y_range: tuple[float, float] = _f(doc="inner wall faces, south and north (m)")
    landmarks: tuple[LandmarkCfg, ...]
    sequence: tuple[str, ...] = _f(doc="ordered subgoal names; the last one is the final goal")
    wall_thickness: float = _f(0.5, lo=0.0, lo_open=True)
    wall_height: float = _f(0.5, lo=0.0, lo_open=True)
    boxes: tuple[BoxCfg, ...] = ()


@dataclass(frozen=True, kw_only=True)
class RobotCfg:
    kind: str = _f(choices=("nimm", "amos"))
    dt: float = _f(lo=1e-4, hi=1.0, doc="control period (s)")
    speed: float = _f(lo=0.0, lo_open=True, doc="forward speed (m/s) at u = 0")
    turn_rate: float = _f(lo=0.0, doc="yaw rate per unit u (rad/s), clockwise for u > 0")
    start: tuple[float, float, float] = _f(doc="x (m), y (m), heading (deg, CCW from +x)")
    reset: Optional[tuple[float, float, float]] = _f(
        None, doc="pose of every teleport after a failed or finished trial, i.e. the start of trials "
                  "#1, #2, ... (null: robot.start). Exp. 4's original code starts trial #0 at (27, -15) "
                  "and resets to (26, -15) (spec exp4 §4.1)")
    speed_drop: float = _f(0.0, lo=0.0, hi=1.0, doc="v = speed * (1 - speed_drop * |u|)")
    speed_lag: float = _f(0.0, lo=0.0, hi=1.0,
                          doc="kinematic backend: time constant (s) of a first-order lag of the drive from "
                              "standstill: v and omega scale with a drive level that follows the wheel command "
                              "(1 driving, 0 stopped) and is 0 after every teleport to the start (spec §8: NIMM "
                              "tau ~ 0.05 s, full speed in ~0.2 s); 0 = none (instant speed)")
    turn_lag: float = _f(0.0, lo=0.0, hi=1.0,
                         doc="kinematic backend: time constant (s) of a first-order lag of the yaw rate: omega "
                             "follows the commanded -turn_rate * u (times the drive level) instead of taking it at "
                             "once, and is 0 after every teleport; 0 = none (instant yaw). Exp. 4: 0.04, the yaw "
                             "response of the authors' rebuilt simulation (docs/fidelity.md)")
    body_radius: float = _f(0.5, lo=0.0, lo_open=True, doc="collision radius (m)")
    contact_depth: float = _f(0.0, lo=0.0, hi=1.0,
                              doc="kinematic backend: the collision disc (radius body_radius) sits this far (m) "
                                  "behind the body centre along the heading, so the front sinks that much further "
                                  "into an obstacle it drives into head-on (the centre stops body_radius - "
                                  "contact_depth from the face) and no further at its side; 0 = the disc is "
                                  "centred. Exp. 4: 0.05, the stop distance of the authors' rebuilt simulation "
                                  "(docs/fidelity.md)")
    collision: str = _f("slide", choices=("stop", "slide"),
                        doc="a step into a wall/box: slide (keep the tangential part) or stop (stay put)")
    contact_turn_rate: float = _f(0.0, lo=0.0, hi=10.0,
                                  doc="kinematic backend: while a step pushes into a wall/box, the heading also "
                                      "turns towards the obstacle at this rate (rad/s) times sin(angle between "
                                      "heading and the inward contact normal); 0 = none (AMOS: 0.09, fitted to the "
                                      "MJX hexapod, which turns to face a wall it walks into: "
                                      "python -m experiments.contact_turn exp3)")
    control_interval: int = _f(1, lo=1, hi=100, doc="physics steps of 0.01 s per control step")
    sim_step: float = _f(0.01, lo=1e-5, hi=1.0,
                         doc="physics step (s), LPZ simstepsize; dt must equal control_interval * sim_step")
    noise: float = _f(0.05, lo=0.0, hi=1.0, doc="colored uniform sensor-noise strength")
    noise_coef: float = _f(0.9, lo=0.0, hi=1.0, doc="AR(1) coefficient of the sensor noise")


@dataclass(frozen=True, kw_only=True)
class SensorsCfg:
    bearing_filter: float = _f(lo=0.0, hi=1.0, doc="low-pass gain g: y <- g*y + (1-g)*x")
    ray_filter: float = _f(lo=0.0, hi=1.0)
    ray_inside: str = _f("zero", choices=("zero", "exit"),
                         doc="what an IR ray that starts inside a wall/box sees: zero = it hits at length 0 "
                             "(value 1); exit = it hits where it leaves the obstacle, as ODE's ray-box test does "
                             "(nothing if the obstacle is thicker than the ray's range). Exp. 4: exit "
                             "(docs/fidelity.md)")
    component_filter: float = _f(0.0, lo=0.0, hi=1.0, doc="AMOS body-frame component low-pass")
    distance_filter: float = _f(0.0, lo=0.0, hi=1.0, doc="low-pass gain of the d~ signal")
    distance_filter_reset: bool = _f(True, doc="zero d~ at every trial start (spec §1.10 does not list it)")


@dataclass(frozen=True, kw_only=True)
class InputCfg:
    """One RL input dimension and its RBF bases."""

    signal: str = _f(choices=("bearing", "distance", "distance_filtered", "subgoal"))
    range: tuple[float, float] = _f(doc="grid range [min, max]; 'pi' may be written")
    bases: int = _f(lo=1, hi=64)
    landmark: Optional[str] = None
    scale: float = _f(1.0, doc="the input is scale * signal (Exp. 4: 0.1 * d~); the range is on the scaled value")


@dataclass(frozen=True, kw_only=True)
class RewardCfg:
    radius: float = _f(lo=0.0, lo_open=True, doc="D_r in sensor distance units")
    steps: int = _f(lo=0, hi=100000, doc="A: the phase switches after A+1 rewarded steps")
    phase_timeout: int = _f(lo=1, hi=10_000_000, doc="control steps per phase")
    failure_threshold: float = _f(lo=0.0, doc="ray low-pass above this ends the trial")
    punish_threshold: Optional[float] = _f(None, lo=0.0, doc="-punishment every step above (null: none)")
    punishment: float = _f(1.0, lo=0.0, doc="size of the obstacle punishment: r = -punishment (Exp. 4: 2)")
    failure_exempt_radius: Optional[float] = _f(None, lo=0.0, doc="no ray failure within d<this")
    trial_step_cap: Optional[int] = _f(None, lo=1)
    mode: str = _f("steps", choices=("steps", "once"),
                   doc="steps: +1 on each of A+1 steps inside D_r (code); once: +1 when reached (paper)")
    punish_mode: str = _f("every_step", choices=("every_step", "on_entry"),
                          doc="-1 on every step above the threshold (code) or once per entry (paper)")


@dataclass(frozen=True, kw_only=True)
class OptimizerCfg:
    """An optax transformation applied to the accumulated per-trial increment."""

    name: str = _f("sgd", choices=("sgd", "momentum", "adam", "rmsprop"))
    momentum: float = _f(0.9, lo=0.0, hi=1.0)
    b1: float = _f(0.9, lo=0.0, hi=1.0)
    b2: float = _f(0.999, lo=0.0, hi=1.0)
    eps: float = _f(1e-8, lo=0.0)


@dataclass(frozen=True, kw_only=True)
class LearningCfg:
    gamma: float = _f(lo=0.0, hi=1.0)
    critic_lr: float = _f(lo=0.0, doc="lambda")
    actor_lr: float = _f(lo=0.0, doc="eta")
    actor_clip: Optional[float] = _f(None, lo=0.0, doc="clip of the actor output (null: none)")
    sample_clip: Optional[float] = _f(
        None, lo=0.0, lo_open=True,
        doc="the actor sample e: null: e = u - a with u after bind's final clip (Exp. 1-3); a number c: "
            "e = clip(u - a, +-c) with u before the final clip (Exp. 4: c = 1, spec exp4 §4.4)")
    td_reward: str = _f("current", choices=("current", "previous"))
    learn_from_step: int = _f(11, lo=0, hi=100000, doc="first stepnumber that stores a sample")
    reset_value_prev: Optional[bool] = _f(
        None, doc="V_{t-1} is set to 0 at each trial start (null: by robot; AMOS yes, spec §4.4; "
                  "NIMM no: spec §1.10 does not list it, so the previous trial's last V enters step 0's "
                  "exploration amplitude and the phase-0 extrema)")
    skip_first_trial: bool = False
    first_epoch: int = _f(0, lo=0, hi=1)
    epoch_cap: int = _f(lo=1, hi=1_000_000)
    test_every: int = _f(10, lo=1, hi=100000)
    activation_threshold: float = _f(0.01, lo=0.0, hi=1.0)
    rbf_width: str = _f("half_spacing", choices=("half_spacing", "twice_spacing"))
    centre_quirk: bool = _f(True, doc="overwrite unit 0's centre with the first sample (library quirk)")
    learn_in_test: bool = _f(True, doc="the critic (and clip-cut actor) learn in test trials (code)")
    learn_when_explore_off: bool = _f(True, doc="learning continues in phases whose exploration is off (code)")
    update: str = _f("batch", choices=("batch", "online"),
                     doc="batch: weights frozen within a trial, samples applied at trial end; online: Algorithm 2")
    replay: str = _f("frozen_sum", choices=("frozen_sum", "sequential"),
                     doc="batch mode: frozen_sum adds the increments computed with the frozen weights; "
                         "sequential replays the stored (input, target) samples in order against the "
                         "weights being updated (error re-evaluated per sample)")
    critic_optimizer: OptimizerCfg = OptimizerCfg()
    actor_optimizer: OptimizerCfg = OptimizerCfg()


@dataclass(frozen=True, kw_only=True)
class ExplorationCfg:
    form: str = _f(choices=("eq7", "eq10"), doc="eq7: zeta*m*Phi; eq10: zeta*m^2*Phi")
    zeta: float = _f(lo=0.0)
    gain: float = _f(lo=0.0, hi=1.0, doc="low-pass gain k of Phi")
    gain_min: Optional[float] = _f(None, lo=0.0, hi=1.0, doc="state-dependent k=clip(gain*m, gain_min, 1)")
    s0: float = _f(lo=0.0, doc="Phi re-seed scale per trial and phase")
    v1_scale: float = _f(1.0, doc="V1 = v1_scale * Vmax")
    v0_scale: float = _f(0.0, doc="V0 = v0_scale * Vmin")
    value_scale: float = _f(0.01, doc="V enters as value_scale * V")
    update_extrema: str = _f("before", choices=("before", "after"))
    clip: float = _f(lo=0.0)
    noise: str = _f("lowpass", choices=("lowpass", "white"))
    vmax_init: float = _f(0.001, doc="initial per-phase running max of value_scale * V (Exp. 4: 0.01)")
    vmin_init: float = _f(-0.001, doc="initial per-phase running min (Exp. 4: -0.01)")
    reset_step_evaluations: int = _f(
        1, lo=1, hi=2, doc="exploration evaluations in a trial's first step: 2 = the NIMM code's extra call "
                           "in its reset branch (spec exp4 §4.4), which advances Phi once more from the re-seed "
                           "with a fresh Gaussian and updates phase 0's extrema with the same V")


@dataclass(frozen=True, kw_only=True)
class ICOCfg:
    enabled: bool = True
    mu: float = _f(lo=0.0)
    predictive_range: float = _f(lo=0.0)
    reflex_range: float = _f(lo=0.0)
    lock_range: float = _f(lo=0.0)
    theta_min: float = _f(lo=0.0)
    w0: float = _f(1.0)
    clip: float = _f(lo=0.0)
    lock_release: str = _f("out_of_range", choices=("out_of_range", "index_change", "index_or_out"),
                           doc="out_of_range: released when no target is within P (Exp. 1, 2); index_change: "
                               "when the nearest target within P changes (Exp. 3); index_or_out: when the nearest "
                               "index changes, 'none within P' included (Exp. 4, spec exp4 §4.4)")
    old_input: str = _f("same_landmark", choices=("same_landmark", "previous_input"))
    learn_in_test: bool = False
    blackout_steps: int = _f(0, lo=0, hi=100000)
    rule: str = _f("abs", choices=("abs", "signed"))
    learn_gate: str = _f("landmark_phase", choices=("landmark_phase", "current_phase"),
                         doc="w1 learns while the landmark's phase explores (spec §1.7), or only "
                             "while the current phase explores as well")


@dataclass(frozen=True, kw_only=True)
class BindCfg:
    final_clip: Optional[float] = _f(None, lo=0.0)
    explore_only_clip: Optional[float] = _f(None, lo=0.0)
    explore_add_clip: Optional[float] = _f(None, lo=0.0)
    motor_hold_steps: int = _f(0, lo=0, hi=100000)
    parity: str = _f("code", choices=("code", "paper"))


@dataclass(frozen=True, kw_only=True)
class PaperValue:
    mean: float
    sd: Optional[float] = None
    source: str = ""


@dataclass(frozen=True, kw_only=True)
class Config:
    name: str
    arena: ArenaCfg
    robot: RobotCfg
    sensors: SensorsCfg
    inputs: tuple[InputCfg, ...]
    reward: RewardCfg
    learning: LearningCfg
    exploration: ExplorationCfg
    ico: ICOCfg
    bind: BindCfg
    seeds: int = _f(60, lo=1, hi=1_000_000, doc="seeds per condition")
    variant: str = _f("code", choices=("code", "paper"),
                      doc="code: the authors' code (spec); paper: the paper's text where it differs (spec §5)")
    # extra overrides of variant 'paper' for this experiment (e.g. Exp. 3's zeta 0.04)
    paper_variant: tuple[tuple[str, Any], ...] = ()
    description: str = ""
    # condition name -> {dotted key: value}; every condition is run in the same batched call
    conditions: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = (("default", ()),)
    paper: tuple[tuple[str, PaperValue], ...] = ()
    authors: tuple[tuple[str, PaperValue], ...] = ()


# --------------------------------------------------------------------------------------------
# Generic validation
# --------------------------------------------------------------------------------------------


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp)).replace("typing.", "")


def _parse_number(value, path):
    """A number field written as text: whitelisted arithmetic only (lmnav.safeio.parse_number)."""
    if isinstance(value, str):
        try:
            return parse_number(value, path)
        except InputError as e:
            raise ConfigError(str(e)) from None
    return value


def _convert(tp, value, path):
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        if value is None:
            return None
        return _convert(non_none[0], value, path)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a mapping, got {type(value).__name__}")
        return _build(tp, value, path)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path}: expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{path}: expected a list of {len(args)} values, got {len(value)}")
        return tuple(_convert(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if tp is float:
        value = _parse_number(value, path)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path}: expected a number, got {type(value).__name__} {value!r}")
        if isinstance(value, int) and abs(value) > 1e300:
            raise ConfigError(f"{path}: must be finite, got an integer of {len(str(abs(value)))} digits")
        if not math.isfinite(float(value)):
            raise ConfigError(f"{path}: must be finite, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"{path}: expected an integer, got {type(value).__name__} {value!r}")
        return int(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {type(value).__name__} {value!r}")
        return value
    if tp is Any:
        return value
    raise TypeError(f"unsupported schema type {tp} at {path}")


def _check_meta(f: dataclasses.Field, value, path):
    md = f.metadata
    if value is None:
        return
    if md.get("choices") is not None and value not in md["choices"]:
        raise ConfigError(f"{path}: must be one of {', '.join(map(str, md['choices']))}; got {value!r}")
    lo, hi = md.get("lo"), md.get("hi")
    vals = value if isinstance(value, tuple) else (value,)
    for v in vals:
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            continue
        if lo is not None and (v < lo or (md.get("lo_open") and v <= lo)):
            op = ">" if md.get("lo_open") else ">="
            raise ConfigError(f"{path}: must be {op} {lo}; got {v!r}")
        if hi is not None and v > hi:
            raise ConfigError(f"{path}: must be <= {hi}; got {v!r}")


def _build(cls, data: dict, path: str):
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            where = f"{path}.{key}" if path else str(key)
            raise ConfigError(f"{where}: unknown key (allowed: {', '.join(sorted(names))})")
    kwargs = {}
    for f in dataclasses.fields(cls):
        sub = f"{path}.{f.name}" if path else f.name
        if f.name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{sub}: missing required key")
            continue
        raw = data[f.name]
        if cls is Config and f.name == "conditions":
            value = _conditions(raw, sub)
        elif cls is Config and f.name == "paper_variant":
            if not isinstance(raw, dict):
                raise ConfigError(f"{sub}: expected a mapping of dotted keys to values")
            value = tuple((str(k), v) for k, v in raw.items())
        elif cls is Config and f.name in ("paper", "authors"):
            value = _paper(raw, sub)
        else:
            value = _convert(hints[f.name], raw, sub)
        _check_meta(f, value, sub)
        kwargs[f.name] = value
    return cls(**kwargs)


def _conditions(raw, path):
    if not isinstance(raw, dict) or not raw:
        raise ConfigError(f"{path}: expected a non-empty mapping of condition name -> overrides")
    out = []
    for name, ov in raw.items():
        ov = ov or {}
        if not isinstance(ov, dict):
            raise ConfigError(f"{path}.{name}: expected a mapping of dotted keys to values")
        out.append((str(name), tuple((str(k), v) for k, v in ov.items())))
    return tuple(out)


def _paper(raw, path):
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping of condition name -> {{mean, sd}}")
    return tuple((str(k), _convert(PaperValue, v, f"{path}.{k}")) for k, v in raw.items())


# --------------------------------------------------------------------------------------------
# Cross-field checks
# --------------------------------------------------------------------------------------------


def _point_in_box(px, py, box: BoxCfg, margin=0.0) -> bool:
    c, s = math.cos(math.radians(box.yaw_deg)), math.sin(math.radians(box.yaw_deg))
    dx, dy = px - box.centre[0], py - box.centre[1]
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    qx = min(max(lx, -box.size[0] / 2), box.size[0] / 2)
    qy = min(max(ly, -box.size[1] / 2), box.size[1] / 2)
    return math.hypot(lx - qx, ly - qy) < margin or (abs(lx) <= box.size[0] / 2 and abs(ly) <= box.size[1] / 2)


def _check_targets(a: ArenaCfg) -> None:
    """Subgoals and goals lie inside the arena walls and outside every box (else no trial can
    reach them). Transmitters and unused landmarks may lie anywhere (Exp. 2's are outside)."""
    for i, lm in enumerate(a.landmarks):
        if lm.role not in ("subgoal", "goal"):
            continue
        px, py = lm.position
        if not (a.x_range[0] < px < a.x_range[1] and a.y_range[0] < py < a.y_range[1]):
            raise ConfigError(f"arena.landmarks[{i}].position: {lm.role} {lm.name!r} at ({px}, {py}) is outside "
                              f"the arena (x {a.x_range[0]}..{a.x_range[1]}, y {a.y_range[0]}..{a.y_range[1]})")
        for j, b in enumerate(a.boxes):
            if _point_in_box(px, py, b):
                raise ConfigError(f"arena.landmarks[{i}].position: {lm.role} {lm.name!r} at ({px}, {py}) is "
                                  f"inside arena.boxes[{j}]")


def _check_condition_names(names) -> None:
    """Condition names become file names (lmnav.safeio.safe_name): two may not map to one file."""
    seen: dict = {}
    for n in names:
        k = safe_name(n)
        if k in seen:
            raise ConfigError(f"conditions.{n}: its file name {k!r} is the same as that of condition {seen[k]!r}")
        seen[k] = n


def _check_consistency(cfg: Config) -> None:
    """Combinations of individually valid values that cannot describe a working task."""
    rb = cfg.robot
    # the controller runs every control_interval physics steps (spec §1.1): dt = control_interval * simstepsize
    if not math.isclose(rb.dt, rb.control_interval * rb.sim_step, rel_tol=1e-9, abs_tol=1e-12):
        raise ConfigError(f"robot.dt: {rb.dt} s is not robot.control_interval ({rb.control_interval}) x "
                          f"robot.sim_step ({rb.sim_step} s) = {rb.control_interval * rb.sim_step:.6g} s")
    rw = cfg.reward
    if rw.mode == "steps" and rw.steps + 2 > rw.phase_timeout:
        raise ConfigError(f"reward.phase_timeout: {rw.phase_timeout} steps cannot hold the {rw.steps + 1} rewarded "
                          f"steps and the switch step that a phase needs (reward.steps = {rw.steps})")
    ex = cfg.exploration
    if not ex.vmax_init > ex.vmin_init:
        raise ConfigError(f"exploration.vmax_init: must be > exploration.vmin_init ({ex.vmin_init}); got {ex.vmax_init}")
    ico = cfg.ico
    if not ico.lock_range < ico.predictive_range:
        raise ConfigError(f"ico.lock_range: {ico.lock_range} must be < ico.predictive_range ({ico.predictive_range}); "
                          f"otherwise ICO locks as soon as a target enters its range and never acts")
    if ico.reflex_range > ico.predictive_range:
        raise ConfigError(f"ico.reflex_range: {ico.reflex_range} must be <= ico.predictive_range "
                          f"({ico.predictive_range}); ICO is evaluated only within the predictive range")
    n_ph = len(cfg.arena.sequence)
    for i, inp in enumerate(cfg.inputs):
        if inp.scale == 0.0:
            raise ConfigError(f"inputs[{i}].scale: must not be 0 (the input would be constant)")
        if inp.signal == "subgoal":
            vals = sorted((0.0, inp.scale * (n_ph - 1)))  # the scaled SD values 0 .. n_phases - 1
            if not (inp.range[0] <= vals[0] and vals[1] <= inp.range[1]):
                raise ConfigError(f"inputs[{i}].range: the subgoal input takes the values {vals[0]:g}..{vals[1]:g} "
                                  f"({n_ph} targets, scale {inp.scale:g}); the grid {list(inp.range)} does not "
                                  f"cover them")


def validate(cfg: Config) -> Config:
    a = cfg.arena
    if not a.x_range[0] < a.x_range[1]:
        raise ConfigError("arena.x_range: min must be < max")
    if not a.y_range[0] < a.y_range[1]:
        raise ConfigError("arena.y_range: min must be < max")
    names = [lm.name for lm in a.landmarks]
    for i, n in enumerate(names):
        if names.index(n) != i:
            raise ConfigError(f"arena.landmarks[{i}].name: duplicate landmark name {n!r}")
    if not a.sequence:
        raise ConfigError("arena.sequence: needs at least one subgoal")
    for i, n in enumerate(a.sequence):
        if n not in names:
            raise ConfigError(f"arena.sequence[{i}]: no landmark named {n!r} (have: {', '.join(names)})")
        lm = a.landmarks[names.index(n)]
        if lm.role not in ("subgoal", "goal"):
            raise ConfigError(f"arena.sequence[{i}]: landmark {n!r} has role {lm.role!r}, not subgoal/goal")
    if len(set(a.sequence)) != len(a.sequence):
        raise ConfigError("arena.sequence: a landmark appears twice")
    for i, b in enumerate(a.boxes):
        if b.size[0] <= 0 or b.size[1] <= 0:
            raise ConfigError(f"arena.boxes[{i}].size: both sides must be > 0")
    _check_targets(a)
    r = cfg.robot.body_radius
    if cfg.robot.contact_depth >= r:
        raise ConfigError(f"robot.contact_depth: {cfg.robot.contact_depth} must be < robot.body_radius ({r})")
    poses = [("robot.start", cfg.robot.start)] + ([("robot.reset", cfg.robot.reset)] if cfg.robot.reset else [])
    for key, (x0, y0, _) in poses:
        if not (a.x_range[0] + r <= x0 <= a.x_range[1] - r and a.y_range[0] + r <= y0 <= a.y_range[1] - r):
            raise ConfigError(f"{key}: ({x0}, {y0}) is not inside the arena walls (body radius {r} m)")
        for i, b in enumerate(a.boxes):
            if _point_in_box(x0, y0, b, margin=r):
                raise ConfigError(f"{key}: ({x0}, {y0}) is inside or touching arena.boxes[{i}]")
    _check_consistency(cfg)
    n_sub = 0
    for i, inp in enumerate(cfg.inputs):
        p = f"inputs[{i}]"
        if not inp.range[0] < inp.range[1]:
            raise ConfigError(f"{p}.range: min must be < max")
        if inp.signal == "subgoal":
            n_sub += 1
            if inp.landmark is not None:
                raise ConfigError(f"{p}.landmark: the subgoal input takes no landmark")
        else:
            if inp.landmark is None:
                raise ConfigError(f"{p}.landmark: signal {inp.signal!r} needs a landmark")
            if inp.landmark not in names:
                raise ConfigError(f"{p}.landmark: no landmark named {inp.landmark!r} (have: {', '.join(names)})")
    if not cfg.inputs:
        raise ConfigError("inputs: needs at least one input")
    if n_sub > 1:
        raise ConfigError("inputs: at most one subgoal (SD) input")
    if cfg.robot.kind == "amos" and cfg.sensors.component_filter <= 0.0:
        pass  # allowed: unfiltered components
    if cfg.exploration.gain_min is not None and cfg.exploration.gain_min > 1.0:
        raise ConfigError("exploration.gain_min: must be <= 1")
    lrn = cfg.learning
    if lrn.update == "batch" and lrn.replay == "sequential":
        for k in ("critic_optimizer", "actor_optimizer"):
            if getattr(lrn, k).name != "sgd":
                raise ConfigError(f"learning.{k}.name: replay 'sequential' applies plain per-sample SGD; "
                                  f"use replay: frozen_sum for other optax transformations")
    cond_names = [c for c, _ in cfg.conditions]
    _check_condition_names(cond_names)
    for cname, ov in cfg.conditions:
        try:
            apply_overrides(cfg, [f"{k}={_yaml_dump_scalar(v)}" for k, v in ov], check_conditions=False)
        except ConfigError as e:
            raise ConfigError(f"conditions.{cname}: {e}") from None
    for key, _ in cfg.paper + cfg.authors:
        if key not in cond_names:
            raise ConfigError(f"paper.{key}: no condition named {key!r} (have: {', '.join(cond_names)})")
    return cfg


def _yaml_dump_scalar(v) -> str:
    return yaml.safe_dump(v, default_flow_style=True).strip().removesuffix("...").strip()


# --------------------------------------------------------------------------------------------
# Loading, overrides, serialising
# --------------------------------------------------------------------------------------------


def config_from_dict(data: dict) -> Config:
    if not isinstance(data, dict):
        raise ConfigError("config: the file must hold a mapping at the top level")
    return validate(_build(Config, data, ""))


def config_to_dict(obj) -> Any:
    """Plain-data form (dicts, lists, numbers) of a config; round-trips through config_from_dict."""
    if isinstance(obj, Config):
        out = {f.name: config_to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
        out["conditions"] = {n: {k: v for k, v in ov} for n, ov in obj.conditions}
        out["paper_variant"] = {k: v for k, v in obj.paper_variant}
        out["paper"] = {n: config_to_dict(v) for n, v in obj.paper}
        out["authors"] = {n: config_to_dict(v) for n, v in obj.authors}
        return out
    if dataclasses.is_dataclass(obj):
        return {f.name: config_to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [config_to_dict(v) for v in obj]
    return obj


def resolve_config_path(name_or_path: str | os.PathLike) -> Path:
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if p.is_dir():
            raise ConfigError(f"config: {str(p)!r} is a directory, not a YAML file")
        if not p.exists():
            raise ConfigError(f"config: no such file {str(p)!r}")
        if not p.is_file():
            raise ConfigError(f"config: {str(p)!r} is not a regular file")
        return p
    cand = CONFIG_DIR / f"{name_or_path}.yaml"
    if cand.is_file():
        return cand
    known = sorted(q.stem for q in CONFIG_DIR.glob("*.yaml")) if CONFIG_DIR.is_dir() else []
    raise ConfigError(f"config: unknown experiment {str(name_or_path)!r} (known: {', '.join(known)}; or give a .yaml path)")


def load_yaml(path: Path) -> dict:
    """Plain data of a config file: size-bounded, no aliases, no duplicate keys (lmnav.safeio)."""
    try:
        return load_yaml_file(path, "config")
    except InputError as e:
        raise ConfigError(str(e)) from None


def load_config(name_or_path: str | os.PathLike, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """The validated config of an experiment name or YAML path, with the user's ``--set`` overrides.

    An override of a key that a condition also sets is refused: the condition would win, and the
    ``--set`` would silently do nothing (``--set ico.enabled=false`` on exp2's ``with_ico``)."""
    path = resolve_config_path(name_or_path)
    cfg = config_from_dict(load_yaml(path))
    if not overrides:
        return cfg
    cfg = apply_overrides(cfg, overrides)
    _check_not_shadowed(cfg, overrides)
    return cfg


def _check_not_shadowed(cfg: Config, overrides) -> None:
    by_condition = [(name, k) for name, ov in cfg.conditions for k, _ in ov]
    for ov in overrides:
        key = ov.split("=", 1)[0].strip()
        if key in ("variant", "conditions") or key.startswith("conditions."):
            continue
        for name, k in by_condition:
            if k == key or k.startswith(key + ".") or key.startswith(k + "."):
                raise ConfigError(f"--set {key}: conditions.{name} sets {k}, which overrides it in every run of "
                                  f"that condition; change the condition instead (--set 'conditions={{...}}')")


def _set_path(data, keys, value, full):
    node = data
    for i, k in enumerate(keys[:-1]):
        if isinstance(node, list):
            try:
                node = node[int(k)]
            except (ValueError, IndexError):
                raise ConfigError(f"{full}: bad index {k!r}") from None
            continue
        if not isinstance(node, dict) or k not in node:
            raise ConfigError(f"{full}: unknown key {'.'.join(keys[: i + 1])!r}")
        node = node[k]
    last = keys[-1]
    if isinstance(node, list):
        try:
            node[int(last)] = value
        except (ValueError, IndexError):
            raise ConfigError(f"{full}: bad index {last!r}") from None
    elif isinstance(node, dict):
        if last not in node:
            raise ConfigError(f"{full}: unknown key {'.'.join(keys)!r}")
        node[last] = value
    else:
        raise ConfigError(f"{full}: {'.'.join(keys[:-1])!r} is not a mapping")


# The paper's text where it differs from the code (spec §5), one documented option each.
PAPER_PRESET = (
    ("learning.update", "online"),                 # Algorithm 2: updates inside the trial
    ("reward.mode", "once"),                       # +1 once per subgoal reached
    ("reward.punish_mode", "on_entry"),            # -1 when it hits an obstacle
    ("bind.parity", "paper"),                      # Algorithm 1: even -> eps + a, odd -> eps
    ("exploration.noise", "white"),                # white N(0, 1) exploration (Eq. 7 / 10)
    ("exploration.value_scale", 1.0),              # V enters unscaled
    ("learning.rbf_width", "twice_spacing"),       # width twice the neighbour distance
    ("learning.activation_threshold", 0.0),        # no activation threshold
    ("learning.learn_in_test", False),             # no learning in test trials ...
    ("learning.learn_when_explore_off", False),    # ... or in phases whose exploration is off
    ("ico.rule", "signed"),                        # dw1 = mu p dr0/dt
)


def _split_variant(overrides):
    variant, rest = None, []
    for ov in overrides:
        if "=" in ov and ov.split("=", 1)[0].strip() == "variant":
            variant = ov.split("=", 1)[1].strip()
        else:
            rest.append(ov)
    return variant, rest


def _override_value(raw: str, key: str):
    """The value of a ``--set key=value``: YAML plain data through the same safe loader as the
    files (no aliases, no duplicate keys, bounded); text that is not YAML stays a string."""
    if raw.strip() == "":
        return None
    try:
        return load_yaml_text(raw, f"--set {key}")
    except InputError as e:
        if "not valid YAML" in str(e):
            return raw
        raise ConfigError(str(e)) from None


def apply_overrides(cfg: Config, overrides, check_conditions=True) -> Config:
    """Return a new config with ``dotted.key=value`` overrides applied (values parsed as YAML).

    ``variant=paper`` applies :data:`PAPER_PRESET` and the config's ``paper_variant`` first, so
    that explicit overrides still win.
    """
    variant, overrides = _split_variant(list(overrides))
    if variant is not None and variant != cfg.variant:
        if variant not in ("code", "paper"):
            raise ConfigError(f"variant: must be one of code, paper; got {variant!r}")
        if variant == "code":
            raise ConfigError("variant: a 'paper' config cannot be turned back into 'code'; load the YAML again")
        pre = [f"{k}={_yaml_dump_scalar(v)}" for k, v in PAPER_PRESET + cfg.paper_variant]
        cfg = apply_overrides(cfg, pre, check_conditions=False)
        data = config_to_dict(cfg)
        data["variant"] = "paper"
        cfg = _build(Config, data, "")
    data = config_to_dict(cfg)
    for ov in overrides:
        if "=" not in ov:
            raise ConfigError(f"--set {ov!r}: expected key=value")
        key, raw = ov.split("=", 1)
        key = key.strip()
        value = _override_value(raw, key)
        _set_path(data, key.split("."), value, key)
    new = _build(Config, data, "")
    return validate(new) if check_conditions else new
