"""Fuzz test of the config loader and the --set parser (issue 23): random mutations of the
shipped experiment YAMLs (types, values, structure, aliases, unicode, text-level damage) must load
or be refused with a ConfigError (the CLIs print it as one line and exit 2), never another
exception, never a hang (a per-case alarm). In-process (load + validate, no runs), deterministic
(derandomized, no example database), ~30-60 s; plus a few CLI cases in subprocesses."""

from __future__ import annotations

import contextlib
import signal
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")  # in the dev extra (pyproject.toml)
from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from conftest import ROOT, run_module  # noqa: E402

from experiments._cli import CLIError, parse_sets  # noqa: E402
from lmnav.config import Config, ConfigError, apply_overrides, config_from_dict, load_config  # noqa: E402
from lmnav.safeio import load_yaml_text  # noqa: E402

CONFIGS = sorted(p for p in (ROOT / "configs").glob("exp*.yaml"))  # exp1-3 (and exp4 once it is on main)
TEXTS = {p.stem: p.read_text() for p in CONFIGS}
CASE_LIMIT_S = 10  # a case that takes longer is a hang

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                    phases=[Phase.explicit, Phase.generate, Phase.shrink],
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@contextlib.contextmanager
def time_limit(seconds=CASE_LIMIT_S):
    """Fail a case that uses more than ``seconds`` of CPU time (a hang: 9**9**9, an alias bomb).
    CPU time, not wall time, so that a loaded machine does not fail the test."""
    def boom(signum, frame):
        raise TimeoutError(f"case took more than {seconds} s of CPU time")

    old = signal.signal(signal.SIGPROF, boom)
    signal.setitimer(signal.ITIMER_PROF, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.signal(signal.SIGPROF, old)


def check_one_line(e: BaseException):
    msg = str(e)
    assert msg and len(" ".join(msg.split())) > 3, repr(msg)


def load_text(text: str, tmp: Path):
    p = tmp / "fuzz.yaml"
    p.write_text(text, encoding="utf-8")
    with time_limit():
        try:
            cfg = load_config(p)
        except ConfigError as e:
            check_one_line(e)
            return None
    assert isinstance(cfg, Config)
    return cfg


# --------------------------------------------------------------------------------------------
# Strategies
# --------------------------------------------------------------------------------------------

EXPRS = ["pi", "-pi - 0.2", "9**9**9", "1/0", "__import__('os')", "().__class__", "2**64", "1e309", "nan",
         "(-1)**0.5", "pi*" * 40 + "1", "0x10", "1_0", "∞", "١", "1e-400"]
scalars = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-(10**30), max_value=10**30), st.integers(-3, 70),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=30), st.sampled_from(EXPRS),
    st.sampled_from(["subgoal", "goal", "transmitter", "nimm", "amos", "eq7", "eq10", "batch", "online"]),
)
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                        st.dictionaries(st.text(max_size=8), inner, max_size=3)),
                      max_leaves=8)


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))


def _get(node, path):
    for k in path:
        node = node[k]
    return node


@st.composite
def mutated_data(draw):
    import copy

    name = draw(st.sampled_from(sorted(TEXTS)))
    data = copy.deepcopy(load_yaml_text(TEXTS[name], name))
    for _ in range(draw(st.integers(1, 4))):
        paths = [p for p in _paths(data) if p]
        path = draw(st.sampled_from(paths))
        parent, key = _get(data, path[:-1]), path[-1]
        op = draw(st.sampled_from(["replace", "delete", "add", "wrap", "swap_type"]))
        if op == "replace":
            parent[key] = draw(values)
        elif op == "delete":
            del parent[key]
        elif op == "add" and isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=12))] = draw(values)
        elif op == "add":
            parent.append(draw(values))
        elif op == "wrap":
            parent[key] = [parent[key]] if draw(st.booleans()) else {"x": parent[key]}
        else:
            v = parent[key]
            parent[key] = str(v) if not isinstance(v, str) else draw(st.sampled_from([0, 1.5, True, None, [v]]))
    return data


@st.composite
def mutated_text(draw):
    """Text-level damage of a YAML file: aliases, duplicate lines, truncation, unicode, tabs."""
    text = TEXTS[draw(st.sampled_from(sorted(TEXTS)))]
    lines = text.splitlines()
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["dup", "alias", "anchor_alias", "unicode", "tab", "truncate", "merge", "tag",
                                   "indent"]))
        if op == "dup":
            lines.insert(i, lines[i])
        elif op == "alias":
            lines[i] = lines[i].split(":")[0] + ": *nowhere" if ":" in lines[i] else lines[i]
        elif op == "anchor_alias":
            lines.insert(0, "x_anchor: &a [1, 2, 3]")
            lines.append("y_alias: [*a, *a, *a]")
        elif op == "unicode":
            s = draw(st.text(min_size=1, max_size=6))
            j = draw(st.integers(0, len(lines[i])))
            lines[i] = lines[i][:j] + s + lines[i][j:]
        elif op == "tab":
            lines[i] = "\t" + lines[i]
        elif op == "truncate":
            lines = lines[: i + 1]
            lines[-1] = lines[-1][: draw(st.integers(0, len(lines[-1])))]
        elif op == "merge":
            lines.append("extra: {<<: *a}")
        elif op == "tag":
            lines[i] = lines[i].replace(": ", ": !!python/object/apply:os.system ", 1)
        else:
            lines[i] = " " * draw(st.integers(1, 5)) + lines[i]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# Tests
# --------------------------------------------------------------------------------------------


def test_every_shipped_config_is_fuzzed():
    assert {"exp1", "exp2", "exp3"} <= set(TEXTS)


@SETTINGS
@given(data=mutated_data())
def test_mutated_structure_loads_or_is_refused(data, tmp_path_factory):
    import yaml

    text = yaml.safe_dump(data, allow_unicode=True, sort_keys=False)
    load_text(text, tmp_path_factory.mktemp("f"))


@SETTINGS
@given(text=mutated_text())
def test_damaged_text_loads_or_is_refused(text, tmp_path_factory):
    load_text(text, tmp_path_factory.mktemp("f"))


KEYS = ["exploration.zeta", "ico.mu", "learning.epoch_cap", "seeds", "arena.landmarks.0.position", "robot.start",
        "inputs.0.range", "conditions", "description", "variant", "arena.x_range.1", "reward.mode", "nope.x",
        "arena.landmarks.99.name", "", ".", "a..b", "learning", "exploration"]


@SETTINGS
@given(name=st.sampled_from(sorted(TEXTS)), key=st.one_of(st.sampled_from(KEYS), st.text(max_size=20)),
       value=st.one_of(st.sampled_from(EXPRS + ["[1, 2]", "{a: 1, a: 2}", "&a [*a]", "[&a 1, *a]", "{x: [",
                                                "null", "!!binary aGk=", "1e999", "paper", "'''", "\u202e"]),
                       st.text(max_size=40)))
def test_set_parser(name, key, value):
    base = load_config(name)
    with time_limit():
        try:
            cfg = apply_overrides(base, parse_sets([f"{key}={value}"]))
        except (ConfigError, CLIError) as e:
            check_one_line(e)
            return
    assert isinstance(cfg, Config)


@SETTINGS
@given(data=mutated_data())
def test_config_from_dict_of_foreign_data(data):
    """What experiments.replay feeds the loader from a saved file: plain data of any shape."""
    with time_limit():
        try:
            config_from_dict(data)
        except ConfigError as e:
            check_one_line(e)


@pytest.mark.parametrize("damage", ["\tname: exp1\n", "arena: &x {}\nrobot: *x\n", "ä: 1\n"])
def test_cli_cases(env, tmp_path, damage):
    p = tmp_path / "c.yaml"
    p.write_text(TEXTS["exp1"] + damage if not damage.startswith("\t") else damage + TEXTS["exp1"],
                 encoding="utf-8")
    r = run_module(env, "experiments.stats", p, "--seeds", "2", timeout=120)
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(err) == 1 and err[0].startswith("error: "), r.stderr[-2000:]
    assert "Traceback" not in r.stderr
