"""ONNX export: graph contract, parity with torch on 10,000 recorded observations, manifest, errors."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ort = pytest.importorskip("onnxruntime")

from deploy.export import export, verify  # noqa: E402
from deploy.manifest import ManifestError, load_manifest  # noqa: E402
from minesar.sim.spec import OBS_DIM, OBS_SLICES  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "models" / "mine-v1"


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("export")
    manifest = export(MODEL, out)  # parity on 10,000 observations per agent, or ManifestError
    return out, manifest


def test_export_writes_models_and_manifest(exported) -> None:
    out, m = exported
    assert {p.name for p in out.iterdir()} >= {"uav.onnx", "ugv.onnx", "manifest.json"}
    assert m["parity"]["uav"]["observations"] >= 10_000 and m["parity"]["ugv"]["observations"] >= 10_000
    assert m["parity"]["uav"]["max_abs_diff"] <= 1e-5
    assert m["parity"]["ugv"]["mismatches"] == 0
    loaded = load_manifest(out)  # hashes and observation layout check out
    assert loaded["agents"]["uav"]["action"]["type_mask"] == 128
    assert [c["vx"] for c in loaded["agents"]["ugv"]["action"]["commands"]] == [1.5, 1.5, 1.5, 3, 3, 3, 0.75, 0.75]
    fields = {f["name"]: f for f in loaded["agents"]["uav"]["observation"]}
    assert fields["forward_ranges"]["source"]["message"] == "OBSTACLE_DISTANCE"
    assert fields["down_ranges"]["source"]["message"] == "DISTANCE_SENSOR"
    assert fields["down_victim"]["source"]["message"] == "LANDING_TARGET"
    assert [fields[n]["index"] for n in OBS_SLICES["uav"]] == [[s.start, s.stop] for s in OBS_SLICES["uav"].values()]
    prov = loaded["provenance"]
    assert prov["env_steps"] > 0 and prov["config_sha256"] and prov["project_version"]


def test_graph_contract_dynamic_batch(exported) -> None:
    out, _ = exported
    for agent, dtype in (("uav", np.float32), ("ugv", np.int64)):
        sess = ort.InferenceSession(str(out / f"{agent}.onnx"), providers=["CPUExecutionProvider"])
        (inp,) = sess.get_inputs()
        assert inp.name == "obs" and inp.shape[1] == OBS_DIM[agent] and not isinstance(inp.shape[0], int)
        for n in (1, 7, 300):
            x = np.random.default_rng(n).normal(size=(n, OBS_DIM[agent])).astype(np.float32)
            (y,) = sess.run(["action"], {"obs": x})
            assert y.dtype == dtype and y.shape[0] == n
            if agent == "uav":
                assert y.shape == (n, 4) and np.all(np.abs(y) <= 1.0)
            else:
                assert y.shape == (n,) and y.min() >= 0 and y.max() <= 7


def test_verify_detects_a_changed_model(exported, tmp_path) -> None:
    out, _ = exported
    assert verify(out, parity_observations=500)["ugv"]["mismatches"] == 0
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in out.iterdir():
        (bad / f.name).write_bytes(f.read_bytes())
    data = bytearray((bad / "uav.onnx").read_bytes())
    data[-10] ^= 0xFF
    (bad / "uav.onnx").write_bytes(bytes(data))
    with pytest.raises(ManifestError, match="sha256"):
        load_manifest(bad)
    m = json.loads((bad / "manifest.json").read_text())
    m["agents"]["uav"]["observation"][0]["index"] = [0, 8]
    (bad / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ManifestError, match="observation layout"):
        load_manifest(bad, check_hashes=False)


def test_a_graph_that_disagrees_with_torch_is_refused_and_no_manifest_written(tmp_path, monkeypatch) -> None:
    """The parity gate: ONNX graphs that are off (UAV by 1e-3, well inside a loose tolerance; UGV by
    one action index) are refused with both reasons, and the folder gets no manifest."""
    import torch

    import deploy.export as ex

    real = ex._exportable

    class Off(torch.nn.Module):
        def __init__(self, inner: torch.nn.Module, n_actions: int) -> None:
            super().__init__()
            self.inner, self.n = inner, n_actions

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            out = self.inner(obs)
            return (out + 1e-3).clamp(-1.0, 1.0) if out.is_floating_point() else (out + 1) % self.n

    def off_exportable(policy):
        return Off(real(policy), policy.action_spec.dim).eval()

    monkeypatch.setattr(ex, "_exportable", off_exportable)
    out = tmp_path / "off"
    with pytest.raises(ManifestError, match="export parity failed") as e:
        export(MODEL, out, parity_observations=300)
    msg = str(e.value)
    assert "uav: max |onnx - torch| = 0.001 > 1e-05" in msg
    assert "ugv: 300 of 300 actions differ" in msg
    assert {p.name for p in out.iterdir()} == {"uav.onnx", "ugv.onnx"}   # no manifest.json, no .tmp


@pytest.mark.parametrize("make_bad, needle", [
    (lambda d: None, "not found"),                                   # missing folder
    (lambda d: d.mkdir(), "no uav.pt"),                              # empty folder
    (lambda d: (d.mkdir(), (d / "uav.pt").write_bytes(b"junk")), "not a readable policy"),
])
def test_bad_checkpoint_is_one_line_error(tmp_path, make_bad, needle) -> None:
    src = tmp_path / "src"
    make_bad(src)
    r = subprocess.run([sys.executable, "-m", "deploy.export", "--checkpoint", str(src), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], r.stderr
