"""deploy.export's rules, each pinned by a fast test (the mutation selection of scripts/mutation.sh):
the parity verdict and its sentences, parity measured on hand-made ONNX graphs, the source's
provenance, the manifest's fields, the graph contract (opset, names, dynamic batch, one file),
the parity gate (no manifest written), verify's refusals and the CLI's errors. The cheap tests come
first: mutmut runs a file in order and stops at the first failure."""
from __future__ import annotations

import copy
import datetime as dt
import hashlib
import json
import shutil
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

ort = pytest.importorskip("onnxruntime")
onnx = pytest.importorskip("onnx")

import deploy.export as ex  # noqa: E402
from deploy.manifest import (AUTOPILOT_COMPONENT, SCHEMA, SCHEMA_VERSION, UAV_SYSTEM_ID, UGV_SYSTEM_ID,  # noqa: E402
                             ManifestError, action_mapping, load_manifest, observation_fields, sha256_file)
from minesar.sim.spec import OBS_DIM  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "models" / "mine-v1"
PARITY_N = 24   # observations per agent in these tests (the shipped default, 10,000, is test_deploy_export's)


# ---------------------------------------------------------------- parity verdict (no graphs)

def _uav(diff: float, n: int = 10) -> dict:
    return {"observations": n, "max_abs_diff": diff, "tolerance": ex.UAV_TOLERANCE, "dtype": "float32"}


def test_parity_tolerance_is_inclusive_and_sentences_are_exact() -> None:
    assert ex.UAV_TOLERANCE == 1e-5
    assert ex.parity_ok({"uav": _uav(1e-5)}) == []                # exactly at the tolerance passes
    assert ex.parity_ok({"uav": _uav(0.0), "ugv": {"observations": 9, "mismatches": 0}}) == []
    assert ex.parity_ok({"uav": _uav(1.5e-5)}) == ["uav: max |onnx - torch| = 1.5e-05 > 1e-05"]
    assert ex.parity_ok({"ugv": {"observations": 9, "mismatches": 1}}) == ["ugv: 1 of 9 actions differ"]
    assert ex.parity_ok({"uav": _uav(0.25, 7), "ugv": {"observations": 7, "mismatches": 7}}) == [
        "uav: max |onnx - torch| = 0.25 > 1e-05", "ugv: 7 of 7 actions differ"]


def test_parity_refuses_nan() -> None:
    """A NaN difference (a graph that outputs NaN) is no pass: the check is ``not diff <= tol``."""
    assert ex.parity_ok({"uav": _uav(float("nan"))}) == ["uav: max |onnx - torch| = nan > 1e-05"]


# ---------------------------------------------------------------- provenance of the source

def test_source_info_of_a_model_folder(tmp_path) -> None:
    (tmp_path / "config.yaml").write_bytes(b"seed: 3\n")
    (tmp_path / "model.json").write_text(json.dumps({"layout": "complex", "run_id": "r7", "name": "x", "stage": 2}))
    (tmp_path / "metrics.jsonl").write_text(json.dumps({"layout": "original"}) + "\n")   # model.json wins
    assert ex._source_info(tmp_path) == {"layout": "complex", "run_id": "r7",
                                         "config_sha256": hashlib.sha256(b"seed: 3\n").hexdigest()}


def test_source_info_of_a_run_folder_and_its_checkpoint(tmp_path) -> None:
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "metrics.jsonl").write_text(json.dumps({"layout": "complex", "step": 0}) + "\n"
                                       + json.dumps({"layout": "original"}) + "\n")
    ckpt = run / "checkpoints" / "latest.pt"
    ckpt.write_bytes(b"")
    want = {"layout": "complex", "config_sha256": None}
    assert ex._source_info(run) == want
    assert ex._source_info(ckpt) == want          # a checkpoint file: the run folder two levels up


@pytest.mark.parametrize("first_line", ["{not json", json.dumps({"step": 0})])
def test_source_info_defaults_to_the_original_layout(tmp_path, first_line) -> None:
    (tmp_path / "metrics.jsonl").write_text(first_line + "\n")
    assert ex._source_info(tmp_path) == {"layout": "original", "config_sha256": None}
    assert ex._source_info(tmp_path / "empty") == {"layout": "original", "config_sha256": None}


def test_version_of_installed_and_missing_distributions() -> None:
    assert ex._version("numpy") == metadata.version("numpy") == np.__version__
    assert ex._version("no-such-distribution-minesar") is None


# ---------------------------------------------------------------- CLI errors and options

def _main(capsys, *argv: str) -> tuple[int, str, str]:
    rc = ex.main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_cli_refuses_bad_options(capsys, tmp_path) -> None:
    assert _main(capsys, "--checkpoint", str(MODEL), "--out", str(tmp_path), "--parity-observations", "0") == (
        2, "", "error: --parity-observations must be >= 1\n")
    assert _main(capsys, "--checkpoint", str(MODEL)) == (2, "", "error: --out DIR is required with --checkpoint\n")
    rc, out, err = _main(capsys, "--checkpoint", str(tmp_path / "nope"), "--out", str(tmp_path / "o"))
    assert rc == 2 and out == "" and err.startswith("error: ") and "not found" in err and err.count("\n") == 1
    rc, out, err = _main(capsys, "--verify", str(tmp_path))
    assert (rc, out) == (2, "") and err == f"error: {tmp_path}: no manifest.json (export with python -m deploy.export)\n"
    assert not (tmp_path / "o").exists()
    for argv in ([], ["--checkpoint", "a", "--verify", "b"]):
        with pytest.raises(SystemExit) as e:
            ex.main(argv)
        assert e.value.code == 2


def test_cli_help_states_usage_and_every_option(capsys, monkeypatch) -> None:
    monkeypatch.setenv("COLUMNS", "250")   # no wrapping of the usage line
    with pytest.raises(SystemExit) as e:
        ex.main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: python -m deploy.export [-h] (--checkpoint CHECKPOINT | --verify DIR) [--out OUT]")
    assert ex.__doc__.strip() in out    # the module docstring, its line breaks kept
    flat = " ".join(out.split())        # an option's help may start on the line after it
    for opt, text in (("--checkpoint CHECKPOINT", "run folder, models/NAME policy folder, or learner checkpoint .pt"),
                      ("--verify DIR", "re-check an exported folder's hashes and parity"),
                      ("--out OUT", "folder to write uav.onnx, ugv.onnx, manifest.json into"),
                      ("--layout LAYOUT", "layout whose sensor geometry the manifest states (default: the one trained on)"),
                      ("--parity-observations PARITY_OBSERVATIONS",
                       "recorded observations per agent for the parity check (default: 10000)")):
        assert f"{opt} {text}" in flat, (opt, out)


def test_cli_passes_its_options_on_and_reports(capsys, monkeypatch, tmp_path) -> None:
    calls = []

    def fake_export(source, out, layout, n):
        calls.append((source, out, layout, n))
        return {"control_hz": 10.0, "parity": {"uav": {"max_abs_diff": 0.0}, "ugv": {"mismatches": 0}}}

    monkeypatch.setattr(ex, "export", fake_export)
    rc, out, err = _main(capsys, "--checkpoint", "src", "--out", "dst", "--layout", "complex",
                         "--parity-observations", "77")
    assert (rc, err) == (0, "") and calls == [("src", "dst", "complex", 77)]
    assert out.splitlines() == ['uav: dst/uav.onnx  parity {"max_abs_diff": 0.0}',
                                'ugv: dst/ugv.onnx  parity {"mismatches": 0}',
                                f"wrote dst/manifest.json (schema {SCHEMA} v{SCHEMA_VERSION}, control 10.0 Hz)"]
    rc, out, err = _main(capsys, "--checkpoint", "src", "--out", "dst")
    assert rc == 0 and calls[-1] == ("src", "dst", None, ex.PARITY_OBSERVATIONS) and ex.PARITY_OBSERVATIONS == 10_000
    assert _main(capsys, "--checkpoint", "src", "--out", "dst", "--parity-observations", "1")[0] == 0  # the least
    assert calls[-1] == ("src", "dst", None, 1)

    def failing_export(*a):
        raise ManifestError("export parity failed: uav: bad")

    monkeypatch.setattr(ex, "export", failing_export)
    assert _main(capsys, "--checkpoint", "src", "--out", "dst") == (2, "", "error: export parity failed: uav: bad\n")


def test_cli_verify_reports_parity(capsys, monkeypatch) -> None:
    calls = []

    def fake_verify(d, n):
        calls.append((d, n))
        return {"uav": {"max_abs_diff": 1e-7}}

    monkeypatch.setattr(ex, "verify", fake_verify)
    assert _main(capsys, "--verify", "dir", "--parity-observations", "5") == (
        0, 'uav: {"max_abs_diff": 1e-07}\ndir: hashes match, parity holds\n', "")
    assert calls == [("dir", 5)]


# ---------------------------------------------------------------- check_parity on hand-made graphs

def _graph(path: Path, agent: str, dim: int, offset: float = 0.0) -> None:
    """UAV: action = obs[:, :4] + offset (float32 [N, 4]); UGV: action = argmax(obs) (int64 [N])."""
    from onnx import TensorProto, helper
    obs = helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["N", dim])
    if agent == "uav":
        inits = [helper.make_tensor("starts", TensorProto.INT64, [1], [0]),
                 helper.make_tensor("ends", TensorProto.INT64, [1], [4]),
                 helper.make_tensor("axes", TensorProto.INT64, [1], [1]),
                 helper.make_tensor("off", TensorProto.FLOAT, [], [offset])]
        nodes = [helper.make_node("Slice", ["obs", "starts", "ends", "axes"], ["head"]),
                 helper.make_node("Add", ["head", "off"], ["action"])]
        act = helper.make_tensor_value_info("action", TensorProto.FLOAT, ["N", 4])
    else:
        inits = []
        nodes = [helper.make_node("ArgMax", ["obs"], ["action"], axis=1, keepdims=0)]
        act = helper.make_tensor_value_info("action", TensorProto.INT64, ["N"])
    model = helper.make_model(helper.make_graph(nodes, "g", [obs], [act], inits),
                              opset_imports=[helper.make_opsetid("", ex.OPSET)])
    model.ir_version = 8
    onnx.save(model, str(path))


class _FakePolicy:
    """What check_parity needs of a policy: deterministic actions (the flag is checked)."""

    def __init__(self, agent: str, shift_first: int = 0) -> None:
        self.agent, self.shift_first, self.calls = agent, shift_first, []

    def act(self, x: np.ndarray, deterministic: bool = False) -> np.ndarray:
        assert deterministic is True
        self.calls.append(x)
        if self.agent == "uav":
            return x[:, :4].copy()
        a = np.argmax(x, axis=1)
        a[: self.shift_first] += 1
        return a


def test_check_parity_measures_each_agent(tmp_path) -> None:
    _graph(tmp_path / "uav.onnx", "uav", 6, offset=0.5)
    _graph(tmp_path / "ugv.onnx", "ugv", 5)
    rng = np.random.default_rng(0)
    obs = {"uav": rng.normal(size=(11, 6)).astype(np.float32), "ugv": rng.normal(size=(13, 5)).astype(np.float32)}
    pols = {"uav": _FakePolicy("uav"), "ugv": _FakePolicy("ugv", shift_first=3)}
    got = ex.check_parity(pols, tmp_path, obs)
    assert got == {"uav": {"observations": 11, "max_abs_diff": pytest.approx(0.5, abs=1e-6), "tolerance": 1e-5,
                           "dtype": "float32"},
                   "ugv": {"observations": 13, "mismatches": 3, "dtype": "int64"}}
    assert isinstance(got["uav"]["max_abs_diff"], float) and type(got["ugv"]["mismatches"]) is int
    assert pols["uav"].calls[0] is obs["uav"] and pols["ugv"].calls[0] is obs["ugv"]
    assert ex.parity_ok(got) == ["uav: max |onnx - torch| = 0.5 > 1e-05", "ugv: 3 of 13 actions differ"]
    _graph(tmp_path / "uav.onnx", "uav", 6, offset=-2e-6)   # a negative difference counts by its size
    _graph(tmp_path / "ugv.onnx", "ugv", 5)
    got = ex.check_parity({"uav": _FakePolicy("uav"), "ugv": _FakePolicy("ugv")}, tmp_path, obs)
    assert got["uav"]["max_abs_diff"] == pytest.approx(2e-6, abs=3e-7) and got["ugv"]["mismatches"] == 0


# ---------------------------------------------------------------- recorded observations (real env)

@pytest.fixture(scope="module")
def policies():
    from minesar.eval import load_agents
    return load_agents(MODEL)[0]


def test_record_observations_starts_from_seeded_resets_and_repeats(policies) -> None:
    from minesar.sim import make_env
    got = ex.record_observations(policies, "original", n=6, seed=40, envs=3)
    assert set(got) == {"uav", "ugv"}
    for a in got:
        assert got[a].shape == (6, OBS_DIM[a]) and got[a].dtype == np.float32
        for i in range(3):   # the first step of env i is its reset with seed + i, stage 2 (both agents)
            np.testing.assert_array_equal(got[a][i], make_env("original", stage=2).reset(seed=40 + i)[0][a])
    again = ex.record_observations(policies, "original", n=6, seed=40, envs=3)
    for a in got:   # torch's stochastic actions are seeded too
        np.testing.assert_array_equal(got[a], again[a])
    other = ex.record_observations(policies, "original", n=6, seed=41, envs=3)
    assert not np.array_equal(other["uav"], got["uav"])


def test_record_observations_of_a_uav_only_source_uses_stage_one(policies) -> None:
    from minesar.sim import make_env
    got = ex.record_observations({"uav": policies["uav"]}, "complex", n=4, seed=5, envs=2)
    assert set(got) == {"uav"} and got["uav"].shape == (4, OBS_DIM["uav"])
    np.testing.assert_array_equal(got["uav"][1], make_env("complex", stage=1).reset(seed=6)[0]["uav"])


def test_record_observations_keeps_going_across_episode_ends() -> None:
    """A policy that dives ends every episode in a few steps; the recorder resets with fresh seeds
    (seed + envs, seed + envs + 1, ...) and returns exactly the env's observations, in order, up to n."""
    from minesar.sim import make_env
    dive = np.array([1.0, 0.0, -1.0, 0.0], np.float32)

    class Dive:
        def seed(self, seed):
            pass

        def act(self, obs, deterministic=False):
            assert deterministic is False      # recorded on the stochastic path
            return dive

    want, lengths = [], []
    for seed in (3, 4, 5):                     # envs=1: seed 3, then the resets take 4 and 5
        env = make_env("original", stage=1)
        o = env.reset(seed=seed)[0]["uav"]
        start = len(want)
        while env.agents:
            want.append(o)
            o = env.step({"uav": dive})[0].get("uav", o)
        lengths.append(len(want) - start)
    assert all(n < 200 for n in lengths)
    n = lengths[0] + lengths[1] + 2            # into the third episode
    got = ex.record_observations({"uav": Dive()}, "original", n=n, seed=3, envs=1)["uav"]
    assert got.shape == (n, OBS_DIM["uav"])
    np.testing.assert_array_equal(got, np.stack(want[:n]))


def test_record_observations_defaults(policies) -> None:
    """Seed 12345 and 16 envs: the first 16 observations are the resets of seeds 12345..12360."""
    from minesar.sim import make_env
    got = ex.record_observations({"uav": policies["uav"]}, "original", n=17)["uav"]
    for i in (0, 15):
        np.testing.assert_array_equal(got[i], make_env("original", stage=1).reset(seed=12345 + i)[0]["uav"])
    assert not np.array_equal(got[16], make_env("original", stage=1).reset(seed=12361)[0]["uav"])  # env 0's 2nd step


# ---------------------------------------------------------------- the manifest's fields

def test_build_manifest_fields(policies, tmp_path) -> None:
    from minesar.mavlink.observation import SensorGeometry
    from minesar.sim import make_env
    for a in policies:
        (tmp_path / f"{a}.onnx").write_bytes(f"graph of {a}".encode())
    parity = {"uav": _uav(1e-7), "ugv": {"observations": 10, "mismatches": 0, "dtype": "int64"}}
    before = dt.datetime.now(dt.timezone.utc).replace(microsecond=0)
    m = ex.build_manifest(policies, "complex", MODEL, parity, tmp_path)
    after = dt.datetime.now(dt.timezone.utc)
    env = make_env("complex")
    geom = SensorGeometry.from_layout(env.layout)
    assert m["schema"] == SCHEMA and m["schema_version"] == SCHEMA_VERSION and m["layout"] == "complex"
    assert m["control_hz"] == env.layout.control_hz and type(m["control_hz"]) is float
    assert m["parity"] is parity
    assert m["sensors"] == {"uav_forward_range": geom.uav_forward_range, "uav_down_range": geom.uav_down_range,
                            "down_beam_tilt_deg": geom.down_beam_tilt_deg, "ugv_lidar_range": geom.ugv_lidar_range,
                            "ugv_lidar_height": env.layout.ugv_lidar_height, **env.manifest()["sensors"]}
    assert m["vehicle"] == {"uav_params": env.manifest()["uav_params"],
                            "ugv_params": {"turn_rate": env.ugv_params.turn_rate, "radius": env.ugv_params.radius,
                                           "speed_scale": env.ugv_params.speed_scale}}
    assert m["timing"]["setpoint_rate_hz"] == env.layout.control_hz and m["timing"]["telemetry_stale_s"] == 0.5
    assert "OFFBOARD" in m["timing"]["note"]
    for a, pol in policies.items():
        spec = m["agents"][a]
        assert spec["model"] == {"file": f"{a}.onnx", "sha256": hashlib.sha256(f"graph of {a}".encode()).hexdigest(),
                                 "opset": 18, "input": {"name": "obs", "dtype": "float32", "shape": ["N", OBS_DIM[a]]},
                                 "contains": "observation normaliser (float64) + trunk + deterministic head"}
        assert spec["mavlink"] == {"system_id": {"uav": UAV_SYSTEM_ID, "ugv": UGV_SYSTEM_ID}[a],
                                   "component_id": AUTOPILOT_COMPONENT}
        assert spec["observation"] == observation_fields(a, geom)
        assert spec["action"] == action_mapping(a, env.command_scales, env.ugv_params.turn_rate,
                                                env.ugv_params.speed_scale)
        assert (spec["policy_version"], spec["stage"]) == (pol.policy_version, pol.stage) == (422, 2)
    assert UAV_SYSTEM_ID != UGV_SYSTEM_ID
    p = m["provenance"]
    stamp = dt.datetime.fromisoformat(p.pop("exported_utc"))
    assert before <= stamp <= after and stamp.utcoffset() == dt.timedelta(0)
    assert p == {"source": str(MODEL), "run_id": "ship-v1", "env_steps": 2223928, "policy_version": 422, "stage": 2,
                 "trained_layout": "original",
                 "config_sha256": hashlib.sha256((MODEL / "config.yaml").read_bytes()).hexdigest(),
                 "project_version": metadata.version("minesar"), "torch_version": metadata.version("torch"),
                 "onnx_version": metadata.version("onnx"), "onnxruntime_version": metadata.version("onnxruntime")}
    # written out, it is a manifest load_manifest accepts (hashes included)
    (tmp_path / "manifest.json").write_text(json.dumps(m))
    assert load_manifest(tmp_path)["layout"] == "complex"


def test_build_manifest_run_id_falls_back_to_the_source(policies, tmp_path) -> None:
    uav = copy.deepcopy(policies["uav"])
    uav.metadata = {}
    (tmp_path / "uav.onnx").write_bytes(b"g")
    p = ex.build_manifest({"uav": uav}, "original", MODEL, {}, tmp_path)["provenance"]
    assert (p["run_id"], p["env_steps"]) == ("ship-v1", None)   # model.json's run_id
    uav.metadata = {"run": "the-policys-own-run", "env_steps": 5}
    p = ex.build_manifest({"uav": uav}, "original", MODEL, {}, tmp_path)["provenance"]
    assert (p["run_id"], p["env_steps"]) == ("the-policys-own-run", 5)   # the policy's metadata first


def test_the_parity_gate_refuses_graphs_that_disagree_and_writes_no_manifest(tmp_path, monkeypatch) -> None:
    """Graphs that are not the policies (obs[:, :4] for the UAV, argmax of the raw observation for
    the UGV) fail parity: export raises with both reasons, and the folder gets no manifest."""
    monkeypatch.setattr(ex, "export_onnx", lambda pol, path: _graph(path, pol.agent, OBS_DIM[pol.agent]))
    out = tmp_path / "off"
    with pytest.raises(ManifestError) as e:
        ex.export(MODEL, out, parity_observations=PARITY_N)
    msg = str(e.value)
    assert msg.startswith("export parity failed: uav: max |onnx - torch| = ") and msg.count("; ") == 1
    assert msg.endswith(f"; ugv: {int(msg.split('; ugv: ')[1].split()[0])} of {PARITY_N} actions differ")
    assert int(msg.split("; ugv: ")[1].split()[0]) > 0
    assert sorted(p.name for p in out.iterdir()) == ["uav.onnx", "ugv.onnx"]      # no manifest.json, no .tmp


# ---------------------------------------------------------------- real export: graph contract and manifest

@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    import torch
    out = tmp_path_factory.mktemp("rules") / "a" / "b"   # parents are created
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        manifest = ex.export(MODEL, out, parity_observations=PARITY_N)
        used = torch.get_num_threads()
    finally:
        torch.set_num_threads(threads)
    return out, manifest, used


def test_export_writes_one_file_per_graph_and_a_loadable_manifest(exported, policies) -> None:
    """Every check of the exported graphs is made from this one test: mutmut credits the module
    fixture's export to the first test that uses it and runs only that test on an export mutant."""
    out, m, threads = exported
    _check_graph_contract_matches_the_manifest(exported, policies)
    _check_graphs_agree_with_torch_for_any_batch_and_extreme_inputs(exported, policies)
    _check_graph_clips_the_normalised_observation_like_the_policy(exported, policies)
    assert threads == 1                                           # export runs on one thread
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "uav.onnx", "ugv.onnx"]  # no .data, no .tmp
    assert json.loads((out / "manifest.json").read_text()) == m == load_manifest(out)
    assert m["layout"] == "original" and m["provenance"]["trained_layout"] == "original"
    for a in ("uav", "ugv"):
        assert m["parity"][a]["observations"] == PARITY_N
    assert m["parity"]["uav"]["max_abs_diff"] <= 1e-5 and m["parity"]["ugv"]["mismatches"] == 0


def _check_graph_contract_matches_the_manifest(exported, policies) -> None:
    out, m, _ = exported
    for a, dtype in (("uav", onnx.TensorProto.FLOAT), ("ugv", onnx.TensorProto.INT64)):
        g = onnx.load(str(out / f"{a}.onnx"))
        assert {o.domain: o.version for o in g.opset_import}[""] == ex.OPSET == m["agents"][a]["model"]["opset"]
        (inp,), (outp,) = g.graph.input, g.graph.output
        dims = inp.type.tensor_type.shape.dim
        spec = m["agents"][a]["model"]["input"]
        assert inp.name == spec["name"] == "obs" and outp.name == "action"
        assert inp.type.tensor_type.elem_type == onnx.TensorProto.FLOAT and outp.type.tensor_type.elem_type == dtype
        assert [dims[0].dim_param, dims[1].dim_value] == spec["shape"] == ["N", OBS_DIM[a]]
        assert not g.graph.initializer or all(not t.external_data for t in g.graph.initializer)


def _check_graphs_agree_with_torch_for_any_batch_and_extreme_inputs(exported, policies) -> None:
    """Batch 1 and 5, and inputs far outside the normaliser's range (its +-clip and the UAV's
    [-1, 1] clamp both act): the graph gives the torch policy's deterministic actions."""
    out, _, _ = exported
    rng = np.random.default_rng(1)
    for a, pol in policies.items():
        sess = ort.InferenceSession(str(out / f"{a}.onnx"), providers=["CPUExecutionProvider"])
        d = OBS_DIM[a]
        mean = pol.normalizer.mean.astype(np.float32)
        for x in (rng.normal(size=(1, d)), rng.normal(size=(5, d)) * 1e3, np.full((2, d), -1e4), np.full((2, d), 1e4),
                  mean[None, :] + rng.normal(size=(64, d)) * np.sqrt(pol.normalizer.var)[None, :]):
            x = x.astype(np.float32)
            (y,) = sess.run(["action"], {"obs": x})
            want = pol.act(x, deterministic=True)
            assert y.shape == want.shape
            if a == "uav":
                assert y.dtype == np.float32 and np.max(np.abs(y - want)) <= 1e-5 and np.all(np.abs(y) <= 1.0)
            else:
                assert y.dtype == np.int64
                np.testing.assert_array_equal(y, want)


def _check_graph_clips_the_normalised_observation_like_the_policy(exported, policies) -> None:
    """One feature at a time 50 standard deviations out, either side: the graph clips z at +-5 as the
    policy does (unclipped, the UAV's actions would differ: checked, so the test can fail)."""
    import torch
    out, _, _ = exported
    pol = policies["uav"]
    d = OBS_DIM["uav"]
    mean, std = pol.normalizer.mean, np.sqrt(pol.normalizer.var + 1e-8)
    x = np.repeat(mean[None, :], 2 * d, axis=0)
    for j in range(d):
        x[2 * j, j] += 50 * std[j]
        x[2 * j + 1, j] -= 50 * std[j]
    x = x.astype(np.float32)
    sess = ort.InferenceSession(str(out / "uav.onnx"), providers=["CPUExecutionProvider"])
    (y,) = sess.run(["action"], {"obs": x})
    want = pol.act(x, deterministic=True)
    assert np.max(np.abs(y - want)) <= 1e-5
    with torch.no_grad():
        z = torch.tensor((x.astype(np.float64) - mean) / std, dtype=torch.float32)
        unclipped = pol.model.policy_head(pol.model.trunk(z)).clamp(-1.0, 1.0).numpy()
    for rows in (slice(0, None, 2), slice(1, None, 2)):   # each side of the clip matters
        assert np.max(np.abs(unclipped[rows] - want[rows])) > 1e-3


def test_graph_normalises_a_near_constant_feature_like_the_policy(policies, tmp_path) -> None:
    """var ~ 0 (a feature that hardly varies): the graph divides by sqrt(var + 1e-8) in float64, as
    RunningMeanStd does, and clips at +-clip; off by the EPS sign or a clip bound, the actions differ."""
    pol = copy.deepcopy(policies["ugv"])
    pol.normalizer.var = pol.normalizer.var.copy()
    pol.normalizer.var[:3] = 1e-8
    ex.export_onnx(pol, tmp_path / "ugv.onnx")
    sess = ort.InferenceSession(str(tmp_path / "ugv.onnx"), providers=["CPUExecutionProvider"])
    mean = pol.normalizer.mean
    x = np.repeat(mean[None, :], 40, axis=0)
    x[:, :3] += np.linspace(-3e-4, 3e-4, 40)[:, None] * np.array([1.0, -1.0, 0.5])   # z in about [-2.1, 2.1]
    x[::5, 3:] += 1e3                                                                    # clipped at +5
    x[1::5, 3:] -= 1e3                                                                   # and at -5
    x = x.astype(np.float32)
    (y,) = sess.run(["action"], {"obs": x})
    want = pol.act(x, deterministic=True)
    np.testing.assert_array_equal(y, want)
    assert len(set(want.tolist())) > 1



def _spy_recordings(monkeypatch) -> list:
    """(agents, layout, n) of every record_observations call from now on."""
    recorded = []
    real = ex.record_observations

    def spy(policies, layout, n, *a, **k):
        recorded.append((sorted(policies), layout, n))
        return real(policies, layout, n, *a, **k)

    monkeypatch.setattr(ex, "record_observations", spy)
    return recorded


def test_export_of_a_uav_only_source_into_an_existing_folder(tmp_path, monkeypatch) -> None:
    """No ugv.pt: one graph, one agent; the layout is the source's (model.json says complex)."""
    src = tmp_path / "src"
    src.mkdir()
    shutil.copy(MODEL / "uav.pt", src / "uav.pt")
    (src / "model.json").write_text(json.dumps({"layout": "complex", "run_id": "solo"}))
    out = tmp_path / "out"
    out.mkdir()
    recorded = _spy_recordings(monkeypatch)
    m = ex.export(src, out, parity_observations=8)
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "uav.onnx"]
    assert set(m["agents"]) == set(m["parity"]) == {"uav"} and m["layout"] == "complex"
    assert m["parity"]["uav"]["observations"] == 8
    # the layout argument wins over the source's
    assert ex.export(src, out, layout="original", parity_observations=8)["layout"] == "original"
    assert recorded == [(["uav"], "complex", 8), (["uav"], "original", 8)]   # parity on the manifest's layout


# ---------------------------------------------------------------- verify

def _copy(out: Path, dst: Path) -> Path:
    shutil.copytree(out, dst)
    return dst


def test_verify_checks_parity_of_the_agents_in_the_manifest(exported, tmp_path, monkeypatch) -> None:
    out, _, _ = exported
    parity = ex.verify(out, parity_observations=7)
    assert set(parity) == {"uav", "ugv"} and all(r["observations"] == 7 for r in parity.values())
    assert ex.parity_ok(parity) == []
    solo = _copy(out, tmp_path / "solo")                 # a manifest that names the UAV only, layout complex
    m = json.loads((solo / "manifest.json").read_text())
    del m["agents"]["ugv"], m["parity"]["ugv"]
    m["layout"] = "complex"
    (solo / "ugv.onnx").unlink()
    (solo / "manifest.json").write_text(json.dumps(m))
    recorded = _spy_recordings(monkeypatch)
    assert set(ex.verify(solo, parity_observations=3)) == {"uav"}
    assert recorded == [(["uav"], "complex", 3)]         # the manifest's agents and layout


def test_verify_runs_on_one_thread_and_checks_hashes(exported, tmp_path) -> None:
    import torch
    out, _, _ = exported
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        ex.verify(out, parity_observations=2)
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(threads)
    same = _copy(out, tmp_path / "same")   # the same graph, other bytes: parity holds, the hash does not
    g = onnx.load(str(same / "uav.onnx"))
    g.doc_string = "edited after export"
    onnx.save(g, str(same / "uav.onnx"))
    with pytest.raises(ManifestError, match="uav.onnx: sha256 does not match the manifest"):
        ex.verify(same, parity_observations=2)


def test_verify_refuses_graphs_that_disagree(exported, tmp_path) -> None:
    out, _, _ = exported
    bad = _copy(out, tmp_path / "bad")
    m = json.loads((bad / "manifest.json").read_text())
    for a in ("uav", "ugv"):    # obs[:, :4] and argmax(obs): not the policies
        _graph(bad / f"{a}.onnx", a, OBS_DIM[a])
        m["agents"][a]["model"]["sha256"] = sha256_file(bad / f"{a}.onnx")
    (bad / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ManifestError, match=r"bad: parity failed: uav: max \|onnx - torch\| = \S+ > 1e-05; "
                                            r"ugv: [1-5] of 5 actions differ$"):
        ex.verify(bad, parity_observations=5)


def test_verify_refuses_a_manifest_whose_source_is_gone(exported, tmp_path) -> None:
    out, _, _ = exported
    gone = _copy(out, tmp_path / "gone")
    m = json.loads((gone / "manifest.json").read_text())
    m["provenance"]["source"] = str(tmp_path / "moved")
    (gone / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ManifestError) as e:
        ex.verify(gone, parity_observations=5)
    assert str(e.value) == (f"{gone}: source {tmp_path / 'moved'} named in the manifest is not here; "
                            "hashes are fine, parity not checked")
