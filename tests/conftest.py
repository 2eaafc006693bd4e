import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def docs_script(name: str):
    """A script of docs/ (``docs/<name>.py``), imported as a module (the docs scripts are no package)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "docs" / f"{name}.py")
    m = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(m)
    return m


# a tiny study for CLI tests: 2 seeds per condition, 6 trials, small chunks
TINY = ["--seeds", "2", "--set", "learning.epoch_cap=6", "--chunk-steps", "3000"]


@pytest.fixture(scope="module")
def env(pytestconfig):
    """Subprocess environment: CPU, and a persistent compilation cache under .pytest_cache (the
    CLI runs compile the same chunk functions; the cache turns most compiles into loads)."""
    e = dict(os.environ)
    e.update(JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1",
             JAX_COMPILATION_CACHE_DIR=str(pytestconfig.cache.mkdir("lmnav_jax_cache")),
             JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0.5")
    return e


def run_module(env, module, *args, timeout=400):
    """Run ``python -m module args`` from the repo root; returns the CompletedProcess."""
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def nontrivial_png(path, min_colours: int = 8):
    """Assert that a PNG is a real picture (size, pixel variance, several colours); returns it."""
    import numpy as np
    from matplotlib.image import imread

    path = Path(path)
    assert path.is_file() and path.stat().st_size > 5000, path
    img = imread(str(path))[..., :3]
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
    assert float(img.std()) > 0.02, f"{path.name}: blank image"
    assert len(np.unique(img.reshape(-1, 3), axis=0)) >= min_colours, f"{path.name}: too few colours"
    return img
