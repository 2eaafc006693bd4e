"""The installed package works away from a checkout: configs, assets and the CLIs ship in the wheel.

A non-editable wheel of this checkout's sources is built with the running interpreter's setuptools (no build
isolation, so nothing is downloaded) and installed with ``--no-deps`` into a fresh virtual
environment in a temporary folder. That environment sees the running environment's third-party
packages (jax, flax, ...) through a ``.pth`` file naming a folder of links to them, with every
``lmnav`` / ``experiments`` entry (and the editable-install hooks) left out, so the only lmnav it
can import is the installed one. Then, from another folder:

* ``load_config("exp1")`` and ``load_config("examples/minimal")`` find the packaged YAML files,
* the MJX asset ``envs/assets/amos2.xml`` is in the package,
* ``python -m experiments.stats exp1 --seeds 1 --set learning.epoch_cap=2`` runs and prints its table.
"""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_OURS = ("lmnav", "experiments", "__editable__")


def _can_build_wheel() -> bool:
    """setuptools >= 70.1 builds wheels itself; older ones need the ``wheel`` package."""
    try:
        import setuptools
    except ImportError:
        return False
    major, minor = (int(x) for x in setuptools.__version__.split(".")[:2])
    if (major, minor) >= (70, 1):
        return True
    try:
        import wheel  # noqa: F401
    except ImportError:
        return False
    return True


def _dependency_links(dst: Path) -> Path:
    """A folder of links to the running environment's site-packages entries, lmnav's own left out."""
    dst.mkdir()
    dirs = [sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"], *site.getsitepackages()]
    for d in dict.fromkeys(Path(x) for x in dirs):
        if not d.is_dir():
            continue
        for entry in d.iterdir():
            low = entry.name.lower()
            if low.startswith(_OURS) or low.endswith(".pth") or (dst / entry.name).exists():
                continue
            (dst / entry.name).symlink_to(entry)
    return dst


@pytest.mark.skipif(not _can_build_wheel(), reason="the running setuptools cannot build a wheel without "
                    "downloading (needs setuptools>=70.1, which the dev extra installs)")
def test_installed_wheel_runs_from_another_folder(tmp_path):
    # build from a copy of the sources, so that no build/ or egg-info of the checkout can leak in
    src = tmp_path / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in ("lmnav", "experiments"):
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                            "--no-index", "-w", str(wheels), str(src)],
                           capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert build.returncode == 0, build.stdout + build.stderr
    (whl,) = wheels.glob("lmnav-*.whl")

    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    (Path(purelib) / "lmnav_test_deps.pth").write_text(str(_dependency_links(tmp_path / "deps")) + "\n")
    inst = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                           "--target", purelib, str(whl)], capture_output=True, text=True, timeout=300)
    assert inst.returncode == 0, inst.stdout + inst.stderr

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env.update(JAX_PLATFORMS="cpu", PYTHONUNBUFFERED="1")
    check = subprocess.run([str(py), "-c", (
        "import lmnav, experiments, pathlib; from lmnav.config import load_config, CONFIG_DIR\n"
        "print(lmnav.__file__); print(experiments.__file__)\n"
        "print(load_config('exp1').name, load_config('examples/minimal').name)\n"
        "print((pathlib.Path(lmnav.__file__).parent / 'envs' / 'assets' / 'amos2.xml').is_file())\n"
        "print(sorted(p.stem for p in CONFIG_DIR.glob('*.yaml')))")],
        cwd=elsewhere, env=env, capture_output=True, text=True, timeout=300)
    assert check.returncode == 0, check.stderr
    lm_file, exp_file, names, asset, known = check.stdout.strip().splitlines()
    assert Path(lm_file).resolve().is_relative_to(Path(purelib).resolve()), lm_file  # not the checkout
    assert Path(exp_file).resolve().is_relative_to(Path(purelib).resolve()), exp_file
    assert names.split()[0] == "exp1" and asset == "True"
    shipped = sorted(p.stem for p in (ROOT / "lmnav" / "configs").glob("*.yaml"))
    assert {"exp1", "exp2", "exp3", "exp4"} <= set(shipped)
    assert known == str(shipped)  # every config of the source tree is in the wheel

    run = subprocess.run([str(py), "-m", "experiments.stats", "exp1", "--seeds", "1", "--set",
                          "learning.epoch_cap=2", "--quiet"], cwd=elsewhere, env=env, capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "exp1" in run.stdout and "paper" in run.stdout.lower(), run.stdout
    assert list(elsewhere.iterdir()) == []  # nothing written without --out
