"""A non-editable install from a wheel works outside the checkout (issue 16, item 5).

The wheel is built from a copy of the work tree (``pip wheel --no-deps --no-build-isolation``:
no network), installed with ``--no-deps`` into a fresh venv that borrows this venv's
site-packages for the heavy dependencies (torch is not downloaded again; a ``.pth`` line adds
the folder to ``sys.path`` without running its ``.pth`` files, so this checkout's editable
finder stays out), and run from a temporary folder: the builtin layouts and the default
trainer config must come from the installed package, not from ``configs/``.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("minesar", "learner", "actors", "deploy", "experiments")


def _run(cmd: list[str], cwd: Path, timeout: float = 180) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{' '.join(map(str, cmd))}\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
    return r


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, src / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    dist = tmp / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "--no-index",
          "-w", str(dist), str(src)], cwd=tmp)
    wheels = list(dist.glob("minesar-*.whl"))
    assert len(wheels) == 1, wheels
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=tmp)
    py = venv / "bin" / "python"
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], cwd=tmp).stdout.strip())
    (site / "borrowed_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps", "--no-index",
          str(wheels[0])], cwd=tmp)
    elsewhere = tmp / "elsewhere"
    elsewhere.mkdir()
    return wheels[0], py


def test_the_wheel_holds_the_packages_and_their_data(installed):
    wheel, _ = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    for f in ("minesar/sim/layouts/original.yaml", "minesar/sim/layouts/hard-complex.yaml",
              "minesar/sim/layouts/ablation-low-start.yaml", "learner/configs/paper.yaml",
              "minesar/eval.py", "experiments/table3.py", "deploy/fly.py", "actors/__main__.py"):
        assert f in names, f
    assert not [n for n in names if n.startswith(("tests/", "models/", "docs/", "configs/", "scripts/"))]


def test_installed_package_finds_its_data_outside_the_checkout(installed):
    _, py = installed
    elsewhere = py.parents[2] / "elsewhere"
    code = ("import minesar, learner.config as c, minesar.sim.layout as l; "
            "from minesar.sim import load_layout; "
            "print(minesar.__file__); print(l.LAYOUT_DIR); print(c.DEFAULT_CONFIG); "
            "c.load_config(c.DEFAULT_CONFIG); print(load_layout('hard-complex').name)")
    out = _run([str(py), "-c", code], cwd=elsewhere).stdout.split()
    venv = str(py.parents[1])
    assert all(p.startswith(venv) for p in out[:3]), out   # the installed copy, not the checkout
    assert out[3] == "hard-complex"


def test_eval_and_render_from_the_wheel_outside_the_checkout(installed):
    _, py = installed
    elsewhere = py.parents[2] / "elsewhere"
    r = _run([str(py), "-m", "minesar.eval", "--checkpoint", str(ROOT / "models" / "mine-v1"), "--layout", "original",
              "--episodes", "5", "--workers", "1"], cwd=elsewhere)
    assert "layout original, 5 episodes, stage 2" in r.stdout and "success rate" in r.stdout
    _run([str(py), "-m", "minesar.render", "--layout", "complex", "--out", "layout.png"], cwd=elsewhere)
    assert (elsewhere / "layout.png").stat().st_size > 5000
    r = _run([str(py), "-m", "learner", "--help"], cwd=elsewhere)
    assert "learner/configs/paper.yaml" in r.stdout
    r = _run([str(py), "-m", "deploy.sitl", "--help"], cwd=elsewhere)
    assert "--layout" in r.stdout
