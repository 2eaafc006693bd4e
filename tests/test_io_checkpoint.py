"""lmnav.io.checkpoint: orbax save/restore, keep-last-N, fingerprints, corruption detection."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from lmnav.io import checkpoint as ck

# A failed orbax restore can leave tensorstore callbacks that fire after orbax closed its asyncio
# loop ("Event loop is closed", printed as an unraisable exception); it is harmless.
_orbax_loop_noise = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")


@struct.dataclass
class Inner:
    w: jnp.ndarray
    flag: jnp.ndarray


@struct.dataclass
class State:
    key: jnp.ndarray
    inner: Inner
    hist: dict


def _state(seed=0):
    k = jax.random.key(seed)
    return State(
        key=k,
        inner=Inner(w=jax.random.normal(jax.random.key(seed + 1), (2, 300), jnp.float32), flag=jnp.array([True, False, True])),
        hist={
            "steps": jnp.arange(10, dtype=jnp.int32) * (seed + 1),
            "raw_key": jax.random.PRNGKey(seed + 7),  # uint32 raw key
            "keys": jax.random.split(k, 3),  # batched typed keys
            "wa": jnp.zeros((10, 0), jnp.float32),  # zero-size leaf (no weight trace)
            "scalar": jnp.asarray(3.25, jnp.float32),
            "np": np.arange(4, dtype=np.int64),
        },
    )


def _assert_same(a, b):
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    assert ta == tb
    for x, y in zip(la, lb):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            assert jax.dtypes.issubdtype(y.dtype, jax.dtypes.prng_key)
            assert jax.random.key_impl(x) == jax.random.key_impl(y)
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        assert type(x) is type(y) or (isinstance(x, jax.Array) and isinstance(y, jax.Array))
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_round_trip_nested_pytree(tmp_path):
    s = _state(0)
    d = tmp_path / "ck"
    out = ck.save(d, 5, s, {"fingerprint": "fp-1", "seeds": np.int64(30), "note": "x"})
    assert out == d.absolute() / "5" and out.is_dir()
    assert ck.latest_step(d) == 5
    r, meta = ck.restore(d, _state(1), expect_fingerprint="fp-1")  # values of the target are ignored
    _assert_same(r, s)
    assert meta["fingerprint"] == "fp-1" and meta["step"] == 5 and meta["seeds"] == 30 and meta["note"] == "x"
    assert isinstance(meta["checksum"], str) and len(meta["checksum"]) == 64
    # the restored typed key behaves like the original
    assert float(jax.random.uniform(r.key)) == float(jax.random.uniform(s.key))
    # abstract target
    abstract = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype) if isinstance(x, jax.Array) else x, s)
    r2, _ = ck.restore(d, abstract)
    _assert_same(r2, s)


def test_keep_last_n_and_explicit_step(tmp_path):
    d = tmp_path / "ck"
    assert ck.latest_step(d) is None and ck.all_steps(d) == []
    for step in range(5):
        ck.save(d, step * 10, _state(step), {"fingerprint": "f"}, keep=2)
    assert ck.all_steps(d) == [30, 40]
    assert ck.latest_step(d) == 40
    r, m = ck.restore(d, _state(), step=30)
    _assert_same(r, _state(3))
    assert m["step"] == 30
    with pytest.raises(ck.CheckpointError, match="no checkpoint for step 0"):
        ck.restore(d, _state(), step=0)
    ck.save(d, 40, _state(9), {"fingerprint": "f"}, keep=2)  # re-saving a step replaces it
    _assert_same(ck.restore(d, _state())[0], _state(9))


def test_missing_directory_and_fingerprint(tmp_path):
    with pytest.raises(ck.CheckpointError, match="no checkpoint"):
        ck.restore(tmp_path / "nope", _state())
    (tmp_path / "empty").mkdir()
    with pytest.raises(ck.CheckpointError, match="no checkpoint"):
        ck.restore(tmp_path / "empty", _state())
    fp_a = ck.config_fingerprint({"a": 1, "b": [1, 2]})
    ck.save(tmp_path / "ck", 1, _state(), {"config": {"a": 1, "b": [1, 2]}})  # fingerprint from meta["config"]
    _, m = ck.restore(tmp_path / "ck", _state(), expect_fingerprint=fp_a)
    assert m["fingerprint"] == fp_a
    with pytest.raises(ck.CheckpointError, match="different config"):
        ck.restore(tmp_path / "ck", _state(), expect_fingerprint=ck.config_fingerprint({"a": 2, "b": [1, 2]}))
    with pytest.raises(ValueError):
        ck.save(tmp_path / "ck2", 1, _state(), {})  # no fingerprint at all


def test_config_fingerprint_canonical():
    from lmnav.config import config_to_dict, load_config

    a = ck.config_fingerprint({"b": (1, 2.5), "a": {"y": True, "x": None}})
    b = ck.config_fingerprint({"a": {"x": None, "y": True}, "b": [np.int64(1), np.float64(2.5)]})
    assert a == b and len(a) == 64
    assert a != ck.config_fingerprint({"b": [1, 2.5], "a": {"y": False, "x": None}})
    cfg = load_config("exp1")
    assert ck.config_fingerprint(cfg) == ck.config_fingerprint(config_to_dict(cfg))
    assert ck.config_fingerprint(cfg) != ck.config_fingerprint(load_config("exp1", ["exploration.zeta=0.3"]))


def test_target_mismatch_raises(tmp_path):
    d = tmp_path / "ck"
    ck.save(d, 1, _state(), {"fingerprint": "f"})
    s = _state()
    bad_shape = s.replace(inner=s.inner.replace(w=jnp.zeros((2, 301), jnp.float32)))
    with pytest.raises(ck.CheckpointError, match="does not match"):
        ck.restore(d, bad_shape)
    bad_dtype = s.replace(inner=s.inner.replace(flag=jnp.zeros((3,), jnp.int32)))
    with pytest.raises(ck.CheckpointError, match="does not match"):
        ck.restore(d, bad_dtype)
    with pytest.raises(ck.CheckpointError, match="leaves"):
        ck.restore(d, {"only": jnp.zeros(3)})


def _data_files(step_dir: Path):
    files = [p for p in (step_dir / "state").rglob("*") if p.is_file() and p.parent.name == "d"]
    assert files, "orbax layout changed: no data files under state/**/d/"
    return files


@_orbax_loop_noise
@pytest.mark.parametrize("mode", ["flip", "truncate"])
def test_corrupt_array_files_detected(tmp_path, mode):
    d = tmp_path / "ck"
    s = _state()
    step_dir = ck.save(d, 3, s, {"fingerprint": "f"})
    for f in _data_files(step_dir):
        data = bytearray(f.read_bytes())
        if mode == "flip":
            mid = len(data) // 2
            for i in range(mid, min(len(data), mid + 16)):
                data[i] ^= 0xFF
        else:
            data = data[: len(data) // 3]
        f.write_bytes(bytes(data))
    with pytest.raises(ck.CheckpointError, match="corrupt"):
        ck.restore(d, s)


@_orbax_loop_noise
def test_corrupt_or_missing_metadata_detected(tmp_path):
    d = tmp_path / "ck"
    s = _state()
    step_dir = ck.save(d, 3, s, {"fingerprint": "f"})
    meta_file = step_dir / "meta" / "metadata"
    assert meta_file.is_file()
    meta_file.write_text(meta_file.read_text()[:50])
    with pytest.raises(ck.CheckpointError, match="corrupt"):
        ck.restore(d, s)
    step_dir = ck.save(d, 4, s, {"fingerprint": "f"})
    import shutil

    shutil.rmtree(step_dir / "state")
    with pytest.raises(ck.CheckpointError, match="corrupt"):
        ck.restore(d, s, step=4)


@_orbax_loop_noise
def test_policies_round_trip(tmp_path):
    w = np.random.default_rng(0).normal(size=(4, 2, 25)).astype(np.float32)
    d = tmp_path / "pol"
    ck.save_policies(d, w, {"condition": "with_ico", "seeds": [0, 1, 2, 3]})
    w2 = w * 2
    ck.save_policies(d, w2, {"condition": "with_ico", "seeds": [0, 1, 2, 3], "v": 2})
    got, meta = ck.load_policies(d)
    assert isinstance(got, np.ndarray) and got.dtype == np.float32
    np.testing.assert_array_equal(got, w2)
    assert meta["v"] == 2 and meta["seeds"] == [0, 1, 2, 3]
    assert ck.all_steps(d) == [1]
    for f in _data_files(d / "1"):
        b = bytearray(f.read_bytes())
        b[len(b) // 2] ^= 0xFF
        f.write_bytes(bytes(b))
    with pytest.raises(ck.CheckpointError):
        ck.load_policies(d)
    with pytest.raises(ck.CheckpointError, match="no checkpoint"):
        ck.load_policies(tmp_path / "none")


def test_bit_flip_that_orbax_reads_silently_is_caught_by_checksum(tmp_path):
    # tensorstore returns the altered values of a flipped chunk without an error: only the sha256
    # stored in the metadata notices
    s = {"w": np.linspace(0, 1, 4000, dtype=np.float32), "i": np.arange(50, dtype=np.int32)}
    step_dir = ck.save(tmp_path / "ck", 1, s, {"fingerprint": "f"})
    big = max(_data_files(step_dir), key=lambda p: p.stat().st_size)
    b = bytearray(big.read_bytes())
    mid = len(b) // 2
    for i in range(mid, mid + 8):
        b[i] ^= 0xFF
    big.write_bytes(bytes(b))
    with pytest.raises(ck.CheckpointError, match="checksum mismatch in leaf \\['w'\\]"):
        ck.restore(tmp_path / "ck", s)
