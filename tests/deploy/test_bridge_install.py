"""The companion computer's install: the minesar-bridge wheel alone, in a fresh venv without
torch, flies an exported policy against ``deploy.sitl`` (issue 16, item 5).

``bridge/`` builds the wheel from this repository's sources (``bridge/bridge_backend.py``
stages the files ``deploy/fly.py`` imports, found by reading their import statements). It is
installed into a venv made with ``--without-pip`` and nothing borrowed from this one; pip
resolves its dependencies (onnxruntime, pymavlink, numpy and theirs) from a wheelhouse outside
the repository, ``~/.cache/minesar/wheels/bridge`` (``MINESAR_BRIDGE_WHEELHOUSE``), filled once
by ``pip download`` from the configured index. The policy is exported, and the SITL run, with this
venv (torch, pymunk); the bridge runs from the fresh venv in a folder outside the checkout.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

pytest.importorskip("onnxruntime")  # the export's parity gate (this venv)

from deploy.link import free_udp_ports  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
BRIDGE = ROOT / "bridge"
WHEELHOUSE = Path(os.environ.get("MINESAR_BRIDGE_WHEELHOUSE", Path.home() / ".cache" / "minesar" / "wheels" / "bridge"))
NOT_ON_A_COMPANION = ("torch", "pymunk", "eclipse-zenoh", "pettingzoo", "gymnasium", "msgpack", "pyyaml", "matplotlib")
EPISODES = 3


def _run(cmd: list, cwd: Path, timeout: float = 300, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run([str(c) for c in cmd], cwd=cwd, capture_output=True, text=True, timeout=timeout)
    if check:
        assert r.returncode == 0, f"{' '.join(map(str, cmd))}\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
    return r


def _backend():
    sys.path.insert(0, str(BRIDGE))
    try:
        import bridge_backend
    finally:
        sys.path.remove(str(BRIDGE))
    return bridge_backend


def _staged_modules() -> list[str]:
    return _backend().closure(ROOT)


def _dotted(path: str) -> str:
    return path.removesuffix(".py").removesuffix("/__init__").replace("/", ".")


def _requires(wheel: Path) -> list[str]:
    z = zipfile.ZipFile(wheel)
    meta = z.read(next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))).decode()
    return [line.split(":", 1)[1].strip() for line in meta.splitlines() if line.startswith("Requires-Dist:")]


@pytest.fixture(scope="module")
def bridge_venv(tmp_path_factory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("bridge")
    dist = tmp / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "--no-index",
          "-w", dist, BRIDGE], cwd=tmp)
    wheels = list(dist.glob("minesar_bridge-*.whl"))
    assert len(wheels) == 1, wheels
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=tmp)
    py = venv / "bin" / "python"
    install = [sys.executable, "-m", "pip", "--python", py, "install", "-q", "--no-index", "--find-links", WHEELHOUSE,
               wheels[0]]
    if _run(install, cwd=tmp, check=False).returncode != 0:  # the wheelhouse lacks something: fill it once
        WHEELHOUSE.mkdir(parents=True, exist_ok=True)
        got = _run([sys.executable, "-m", "pip", "download", "-q", "-d", WHEELHOUSE, *_requires(wheels[0])], cwd=tmp,
                   check=False)
        if got.returncode != 0:
            pytest.skip(f"cannot fetch the bridge's dependencies into {WHEELHOUSE}: {got.stderr[-500:]}")
        _run(install, cwd=tmp)
    (tmp / "elsewhere").mkdir()
    return wheels[0], py


def test_the_bridge_wheel_holds_what_fly_imports_and_nothing_else(bridge_venv) -> None:
    wheel, _ = bridge_venv
    names = [n for n in zipfile.ZipFile(wheel).namelist() if ".dist-info/" not in n]
    assert sorted(names) == _staged_modules()
    assert {"deploy/fly.py", "deploy/bridge.py", "minesar/mavlink/observation.py", "minesar/sim/spec.py"} <= set(names)
    assert not [n for n in names if n.startswith(("minesar/nn/", "minesar/wire/", "learner/", "actors/"))
                or n in ("minesar/sim/env.py", "deploy/export.py", "deploy/sitl.py")], names
    assert sorted(_requires(wheel)) == ["numpy>=1.26", "onnxruntime>=1.18", "pymavlink>=2.4.40"]
    assert sorted(r.split(">")[0] for r in _requires(wheel)) == sorted(_backend().ALLOWED)
    bridge_version = tomllib.loads((BRIDGE / "pyproject.toml").read_text())["project"]["version"]
    assert bridge_version == tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    for m in names:  # built from the repository's files, not copies of them
        assert zipfile.ZipFile(wheel).read(m) == (ROOT / m).read_bytes(), m


def test_the_bridge_venv_has_no_torch_and_its_own_copy(bridge_venv) -> None:
    _, py = bridge_venv
    venv = py.parents[1]
    elsewhere = py.parents[2] / "elsewhere"
    listed = json.loads(_run([sys.executable, "-m", "pip", "--python", py, "list", "--format", "json"],
                             cwd=elsewhere).stdout)
    installed = {d["name"].lower().replace("_", "-") for d in listed}
    assert {"minesar-bridge", "onnxruntime", "pymavlink", "numpy"} <= installed, installed
    assert not installed & set(NOT_ON_A_COMPANION), installed
    for mod in ("torch", "pymunk", "zenoh", "pettingzoo", "minesar.sim.env", "learner", "actors"):
        r = _run([py, "-c", f"import {mod}"], cwd=elsewhere, check=False)
        assert r.returncode != 0 and "ModuleNotFoundError" in r.stderr, (mod, r.stderr)
    where = _run([py, "-c", "import deploy.bridge, minesar.mavlink; print(deploy.bridge.__file__); "
                  "print(minesar.mavlink.__file__)"], cwd=elsewhere).stdout.split()
    assert all(p.startswith(str(venv)) for p in where), where
    size = sum(f.stat().st_size for f in venv.rglob("*") if f.is_file() and not f.is_symlink())
    print(f"bridge venv: {size / 2**20:.0f} MiB, {len(installed)} distributions: {', '.join(sorted(installed))}")


def test_a_flight_from_the_bridge_wheel_outside_the_checkout(bridge_venv, exported_policy) -> None:
    """Every episode the SITL runs ends as the bridge says; every project module the flight
    imports (``-X importtime``) is one the wheel holds."""
    _, py = bridge_venv
    elsewhere = py.parents[2] / "elsewhere"
    pu, pg = free_udp_ports(2)
    fly_json, sitl_json = elsewhere / "fly.json", elsewhere / "sitl.json"
    fly = subprocess.Popen([str(py), "-X", "importtime", "-m", "deploy.fly", "--policy", str(exported_policy),
                            "--uav", f"udpin:127.0.0.1:{pu}", "--ugv", f"udpin:127.0.0.1:{pg}",
                            "--episodes", str(EPISODES), "--json", str(fly_json), "--connect-timeout", "30"],
                           cwd=elsewhere, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sitl = subprocess.Popen([sys.executable, "-m", "deploy.sitl", "--layout", "original", "--seed", "0",
                             "--uav", f"udpout:127.0.0.1:{pu}", "--ugv", f"udpout:127.0.0.1:{pg}", "--speed", "0",
                             "--lockstep", "--episodes", str(EPISODES), "--quiet", "--json", str(sitl_json)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out, err = fly.communicate(timeout=120)
        sitl_out, _ = sitl.communicate(timeout=30)
    finally:
        for p in (fly, sitl):
            if p.poll() is None:
                p.kill()
                p.wait()
    logs = [line for line in err.splitlines() if not line.startswith("import time:")]
    assert fly.returncode == 0, out + "\n".join(logs)[-3000:]
    assert sitl.returncode == 0, sitl_out[-3000:]
    summary, world = json.loads(fly_json.read_text()), json.loads(sitl_json.read_text())
    assert summary["episodes"] == world["episodes"] == EPISODES
    assert [r["success"] for r in summary["results"]] == [r["success"] for r in world["results"]]
    assert summary["success_rate"] >= 2 / 3, summary["results"]
    assert world["refused"] == {"uav": {}, "ugv": {}} and world["lockstep_timeouts"] == 0
    assert summary["latency_telemetry_to_setpoint"]["ugv"]["n"] > 50
    imported = {m.group(1) for m in re.finditer(r"^import time:\s+\d+ \|\s+\d+ \|\s+(\S+)$", err, re.M)}
    ours = {m for m in imported if m.split(".")[0] in ("deploy", "minesar")} | {"deploy.fly"}  # fly runs as __main__
    shipped = {_dotted(m) for m in _staged_modules()}
    assert ours <= shipped, ours - shipped
    print(f"bridge flight: {summary['episodes']} episodes, success {summary['success_rate']:.0%}, "
          f"{len(ours)} of the wheel's {len(shipped)} project modules imported; {out.strip().splitlines()[-1]}")


def _tree(tmp: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp / rel).write_text(text)
    return tmp


def test_the_staging_follows_every_import_and_refuses_heavy_ones(tmp_path) -> None:
    """Relative, function-level and ``from package import module`` imports are followed (with the
    packages' ``__init__.py``); a TYPE_CHECKING import is not; torch anywhere on the path, even
    inside a function, refuses the build naming the file; so does a project module that is not there."""
    backend = _backend()
    base = {"deploy/__init__.py": "",
            "deploy/fly.py": "from deploy import link\ndef main():\n    from minesar.mavlink import x\n",
            "deploy/link.py": "import socket\nimport numpy as np\n", "deploy/export.py": "import torch\n",
            "minesar/__init__.py": "", "minesar/mavlink/__init__.py": "from ._link import y\nfrom .x import z\n",
            "minesar/mavlink/_link.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import torch\n",
            "minesar/mavlink/x.py": "from .. import stats\n", "minesar/stats.py": "import math\n",
            "minesar/unused.py": ""}
    root = _tree(tmp_path / "ok", base)
    assert backend.closure(root) == ["deploy/__init__.py", "deploy/fly.py", "deploy/link.py", "minesar/__init__.py",
                                     "minesar/mavlink/__init__.py", "minesar/mavlink/_link.py", "minesar/mavlink/x.py",
                                     "minesar/stats.py"]
    heavy = _tree(tmp_path / "heavy", dict(base, **{"minesar/stats.py": "def f():\n    import torch.nn\n"}))
    with pytest.raises(backend.BridgeImportError, match="minesar/stats.py imports 'torch.nn'"):
        backend.closure(heavy)
    missing = _tree(tmp_path / "missing", dict(base, **{"deploy/link.py": "from deploy.gone import thing\n"}))
    with pytest.raises(backend.BridgeImportError, match="deploy/link.py imports 'deploy.gone'"):
        backend.closure(missing)
