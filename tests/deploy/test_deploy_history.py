"""A policy trained on stacked UAV frames exports with its frame ages, and the flight bridge
flies it on the same stack the env builds, tick by tick."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

pytest.importorskip("onnxruntime")

from deploy.manifest import ManifestError, history_steps, load_manifest  # noqa: E402
from deploy.runtime import OnnxPolicy  # noqa: E402
from minesar.eval import evaluate, observed_as_trained  # noqa: E402
from minesar.sim.env_config import EnvConfig  # noqa: E402
from minesar.sim.spec import OBS_DIM  # noqa: E402
from tests.conftest import STACKED_AGES  # noqa: E402
from tests.deploy.test_deploy_flight import fly  # noqa: E402

D = OBS_DIM["uav"]
K = len(STACKED_AGES)


def test_the_manifest_states_the_frame_ages_and_refuses_ones_that_do_not_fit(stacked_policy, tmp_path):
    m = load_manifest(stacked_policy / "exported")
    assert history_steps(m) == STACKED_AGES and history_steps(m, "ugv") == (0,)
    assert m["agents"]["uav"]["model"]["input"]["shape"] == ["N", K * D]
    OnnxPolicy(stacked_policy / "exported" / "uav.onnx", "uav", frames=K)
    with pytest.raises(ValueError, match=f"want 'obs' \\[N, {D}\\]"):
        OnnxPolicy(stacked_policy / "exported" / "uav.onnx", "uav")
    for ages, needle in (([0, 5], "observation is 68 wide"), ([0, 5, 5], "increase")):
        bad = tmp_path / str(len(ages)) / "x"
        shutil.copytree(stacked_policy / "exported", bad)
        doc = json.loads((bad / "manifest.json").read_text())
        doc["agents"]["uav"]["history_steps"] = ages
        (bad / "manifest.json").write_text(json.dumps(doc))
        with pytest.raises(ManifestError, match=needle):
            load_manifest(bad)


def test_evaluation_elsewhere_keeps_the_policys_frames(stacked_policy):
    src = stacked_policy / "src"
    env = observed_as_trained(EnvConfig.from_dict({"layout": "complex"}), src)
    assert env.layout == "complex" and env.uav_history_steps == list(STACKED_AGES)
    res = evaluate(src, layout="complex", episodes=2, workers=1)
    assert res["episodes"] == 2 and res["env"]["uav_history_steps"] == list(STACKED_AGES)


def test_the_bridge_stacks_the_frames_the_env_would_tick_by_tick(stacked_policy):
    """Frame 0 of the bridge's stacked observation is the env's own observation of that tick (to
    the wire's rounding, as in test_deploy_flight), and every older frame is the bridge's frame 0
    of the tick that many steps back (the episode's first before it has that many)."""
    env_obs: dict[int, np.ndarray] = {}
    bridge_obs: dict[int, np.ndarray] = {}

    def setup(sitl, bridge):
        tel = sitl.telemetry["uav"]

        def frames(env, t_ms, _frames=tel.frames):
            if sitl.state == "running" and "uav" in env.agents:
                env_obs[t_ms] = np.array(env._observe("uav"))
            return _frames(env, t_ms)
        tel.frames = frames
        tick = {"t": None}
        send = bridge._send_uav

        def wrapped(t, t_recv):
            tick["t"] = t
            send(t, t_recv)
        bridge._send_uav = wrapped
        pol = bridge.policies["uav"]

        def act(obs, _act=pol.act):
            if bridge.running:
                bridge_obs[tick["t"]] = np.array(obs)
            return _act(obs)
        pol.act = act

    _, out, sitl = fly(stacked_policy / "exported", episodes=1, setup=setup)
    assert out["episodes"] == 1
    ticks = sorted(bridge_obs)
    assert len(ticks) >= 50
    stacks = np.stack([bridge_obs[t] for t in ticks]).reshape(len(ticks), K, D)
    for i in range(len(ticks)):
        for k, age in enumerate(STACKED_AGES):
            assert np.array_equal(stacks[i, k], stacks[max(0, i - age), 0]), (i, age)
    L = sitl.env.layout
    common = sorted(set(ticks) & set(env_obs))
    assert len(common) >= 0.9 * len(ticks)
    for t in common:   # frame 0 against the env, the beams to the wire's half centimetre
        got, want = bridge_obs[t][:D], env_obs[t]
        assert np.max(np.abs(got[:9] - want[:9])) <= 0.005 / L.uav_forward_range + 1e-6
        assert np.max(np.abs(got[9:16] - want[9:16])) <= 0.005 / L.uav_down_range + 1e-6
        assert np.array_equal(got[16:30], want[16:30]), t   # victim flags, position, attitude
