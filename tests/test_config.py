"""Config schema: every kind of bad input is reported with its key path (issue 3)."""

import subprocess
import sys

import pytest

from lmnav.config import ConfigError, config_from_dict, config_to_dict, load_config


def _base():
    return config_to_dict(load_config("exp2"))


def _err(data) -> str:
    with pytest.raises(ConfigError) as e:
        config_from_dict(data)
    return str(e.value)


def test_shipped_configs_load_and_round_trip():
    for name in ("exp1", "exp2", "exp3", "configs/examples/minimal.yaml"):
        cfg = load_config(name)
        assert config_from_dict(config_to_dict(cfg)) == cfg


def test_unknown_key():
    d = _base()
    d["ico"]["muu"] = 0.3
    assert _err(d).startswith("ico.muu: unknown key")


def test_wrong_type_and_out_of_range():
    d = _base()
    d["reward"]["steps"] = "fifty"
    assert _err(d).startswith("reward.steps: expected an integer")
    d = _base()
    d["arena"]["boxes"][1]["size"] = [13.5]
    assert "arena.boxes[1].size" in _err(d)
    d = _base()
    d["learning"]["gamma"] = 1.5
    assert _err(d).startswith("learning.gamma: must be <= 1")
    d = _base()
    d["exploration"]["form"] = "eq8"
    assert _err(d).startswith("exploration.form: must be one of eq7, eq10")
    d = _base()
    d["arena"]["landmarks"][0]["radius"] = 0
    assert _err(d).startswith("arena.landmarks[0].radius: must be > 0")


def test_missing_key():
    d = _base()
    del d["reward"]["radius"]
    assert _err(d) == "reward.radius: missing required key"


def test_inconsistent_references():
    d = _base()
    d["inputs"][0]["landmark"] = "T9"
    assert _err(d).startswith("inputs[0].landmark: no landmark named 'T9'")
    d = _base()
    d["arena"]["sequence"] = ["S1", "S2", "T1"]
    assert "arena.sequence[2]" in _err(d) and "transmitter" in _err(d)
    d = _base()
    d["robot"]["start"] = [5, -10, 90]  # inside box b2 (x 3.5..6.5, y -16.75..-3.25)
    assert _err(d).startswith("robot.start: (5.0, -10.0) is inside or touching arena.boxes[1]")
    d = _base()
    d["robot"]["start"] = [40, 0, 0]
    assert "robot.start" in _err(d) and "not inside the arena" in _err(d)
    d = _base()
    d["conditions"] = {"x": {"ico.nothere": 1}}
    assert _err(d).startswith("conditions.x: ico.nothere")


def test_pi_expressions_and_overrides():
    cfg = load_config("exp2", ["exploration.zeta=12", "inputs.2.bases=6"])
    assert cfg.exploration.zeta == 12.0 and cfg.inputs[2].bases == 6
    assert cfg.inputs[2].range[0] == pytest.approx(-3.141592653589793 - 0.2)
    with pytest.raises(ConfigError, match="learning.nope"):
        load_config("exp2", ["learning.nope=1"])


def test_missing_file_and_unknown_name():
    with pytest.raises(ConfigError, match="no such file"):
        load_config("does/not/exist.yaml")
    with pytest.raises(ConfigError, match="unknown experiment 'exp9'"):
        load_config("exp9")


def test_yaml_is_loaded_safely(tmp_path):
    p = tmp_path / "evil.yaml"
    p.write_text("name: !!python/object/apply:os.system ['echo hacked']\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(p)


def test_set_of_a_key_that_a_condition_sets_is_refused(tmp_path):
    """exp2's condition with_ico sets ico.enabled: true, so a plain --set ico.enabled=false would
    silently do nothing; it is refused, naming the key. The condition itself can be changed."""
    for ov in ("ico.enabled=false", "ico.enabled=true"):
        with pytest.raises(ConfigError, match=r"^--set ico.enabled: conditions.with_ico sets ico.enabled"):
            load_config("exp2", [ov])
    exp1 = load_config("exp1", ["conditions={with_ico: {ico.enabled: true}, without_ico: {ico.enabled: false, ico.mu: 0.1}}"])
    assert dict(exp1.conditions)["without_ico"] == (("ico.enabled", False), ("ico.mu", 0.1))
    with pytest.raises(ConfigError, match=r"^--set ico.mu: conditions.without_ico sets ico.mu"):
        load_config(
            "exp1", ["conditions={with_ico: {ico.enabled: true}, without_ico: {ico.enabled: false, ico.mu: 0.1}}",
                     "ico.mu=0.2"])
    off = load_config("exp2", ["conditions={with_ico: {ico.enabled: false}}"])
    assert dict(off.conditions)["with_ico"] == (("ico.enabled", False),)
    assert load_config("exp2", ["ico.mu=0.2"]).ico.mu == 0.2  # a key no condition sets
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "experiments.stats", "exp2", "--set", "ico.enabled=false", "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.startswith("error: --set ico.enabled: conditions.with_ico sets ico.enabled")
    assert len(r.stderr.strip().splitlines()) == 1 and not out.exists()


def test_cli_bad_config_exits_2_without_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    d = _base()
    import yaml

    d["ico"]["mu"] = -1
    bad.write_text(yaml.safe_dump(d))
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "experiments.stats", str(bad), "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip() == "error: ico.mu: must be >= 0.0; got -1.0"
    assert "Traceback" not in r.stderr and not out.exists()
