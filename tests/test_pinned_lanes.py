"""Pinned lanes: a few seeds of Exp. 1-3 (kinematic, CPU, small epoch cap) must give bitwise the
trial counts, step counts, ICO weight and final weights that they gave when the pins were taken.

This is the guard for refactors and for new config keys whose defaults must leave Exp. 1-3
unchanged. The pins live in ``tests/data/pinned_lanes.json``; re-pin only for a change that is
meant to alter the numbers (and say so in the commit):

    python -m tests.test_pinned_lanes --write
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

PINS = Path(__file__).with_name("data") / "pinned_lanes.json"
# (pin name: config, seeds per condition, overrides): small caps keep the runs at ~1 min in all
CASES = {
    "exp1": ("exp1", 2, ["learning.epoch_cap=12"]),
    "exp2": ("exp2", 2, ["learning.epoch_cap=6"]),
    "exp3": ("exp3", 2, ["learning.epoch_cap=4"]),
    # Exp. 4 before its two measured robot constants (robot.turn_lag 0, robot.speed_lag 0.05):
    # pinned from branch exp4 (f5d5807's code, the 60-seed call's), so the keys' off state is that code
    "exp4_f5d5807": ("exp4", 2, ["learning.epoch_cap=2", "robot.turn_lag=0", "robot.speed_lag=0.05",
                                 "robot.contact_depth=0", "sensors.ray_inside=zero"]),
    # Exp. 4 before the contact keys (robot.contact_depth 0, sensors.ray_inside zero): the pin of
    # 1b88d8a's configs/exp4.yaml, so the keys' off state is that code
    "exp4_1b88d8a": ("exp4", 2, ["learning.epoch_cap=2", "robot.contact_depth=0", "sensors.ray_inside=zero"]),
    # configs/exp4.yaml as it is (turn_lag 0.04, speed_lag 0.28 since 973ba13; contact_depth 0.05 and
    # ray_inside exit since this commit): re-pinned there
    "exp4": ("exp4", 2, ["learning.epoch_cap=2"]),
}


def _digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]


def lanes(name: str) -> list[dict]:
    from lmnav import experiment
    from lmnav.config import load_config

    config, seeds, ov = CASES[name]
    cfg = load_config(config, ov)
    r = experiment.run_study(cfg, seeds=seeds, chunk_steps=20_000)
    out = []
    for i in range(len(r.seeds)):
        out.append(dict(condition=r.conditions[i], seed=int(r.seeds[i]), epochs=int(r.epochs[i]),
                        trials=r.trials[i], total_steps=int(r.total_steps[i]),
                        w1=float(np.float32(r.w1[i])).hex(), weights=_digest(np.asarray(r.weights[i])),
                        steps=_digest(np.asarray(r.history["steps"][i]))))
    return out


@pytest.mark.parametrize("name", sorted(CASES))
def test_pinned_lanes(name):
    pins = json.loads(PINS.read_text())[name]
    got = lanes(name)
    assert got == pins, f"{name}: lanes differ from the pins (tests/data/pinned_lanes.json)"


if __name__ == "__main__":
    if "--write" in sys.argv:
        PINS.parent.mkdir(exist_ok=True)
        only = [a for a in sys.argv[1:] if a in CASES]  # --write NAME ...: re-pin those only
        pins = json.loads(PINS.read_text()) if PINS.exists() else {}
        pins.update({n: lanes(n) for n in (only or sorted(CASES))})
        PINS.write_text(json.dumps(dict(sorted(pins.items())), indent=1) + "\n")
        print("wrote", PINS)
