import os
import sys

os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def exported_policy(tmp_path_factory):
    """models/mine-v1 exported once per test session (ONNX + manifest), for the deploy tests."""
    pytest.importorskip("onnxruntime")
    from pathlib import Path

    from deploy.export import export
    out = tmp_path_factory.mktemp("exported-mine-v1")
    export(Path(__file__).resolve().parents[1] / "models" / "mine-v1", out, parity_observations=500)
    return out


STACKED_AGES = (0, 5, 15)


def widen_to_history(policy_dir, out, ages=STACKED_AGES):
    """``policy_dir``'s policies with the UAV's made to take ``ages`` stacked frames: its first
    layers get zero weights for every older frame, so it acts exactly as the one-frame policy
    does and flies long episodes, while everything downstream handles the stacked width."""
    import shutil

    import numpy as np
    import yaml

    from minesar.nn.policy import load_policy, make_policy_state, save_policy_state
    from minesar.nn.networks import ActorCritic
    from minesar.nn.normalizer import RunningMeanStd
    import torch
    out.mkdir(parents=True, exist_ok=True)
    pol = load_policy(policy_dir / "uav.pt", "uav")
    k = len(ages)
    d = pol.model.obs_dim
    kw = dict(pol.model.net_kwargs)
    wide = ActorCritic(d * k, pol.model.action_spec, int(kw["hidden"]), int(kw["layers"]))
    sd = {n: t.clone() for n, t in pol.model.state_dict().items()}
    for n, t in wide.state_dict().items():
        if t.shape != sd[n].shape:   # a layer that sees the input: the old block, zeros for the past
            grown = torch.zeros_like(t)
            grown[tuple(slice(0, m) for m in sd[n].shape)] = sd[n]
            sd[n] = grown
    wide.load_state_dict(sd)
    norm = RunningMeanStd(d * k)
    st = pol.normalizer.state_dict()
    norm.load_state_dict({**st, "mean": np.tile(st["mean"], k), "var": np.tile(st["var"], k)})
    save_policy_state(out / "uav.pt", make_policy_state("uav", wide, norm, pol.policy_version, pol.stage))
    shutil.copy(policy_dir / "ugv.pt", out / "ugv.pt")
    (out / "config.yaml").write_text(yaml.safe_dump({"env": {"layout": "original", "uav_history_steps": list(ages)}}))
    return out


@pytest.fixture(scope="session")
def stacked_policy(tmp_path_factory):
    """models/mine-v1 widened to three stacked UAV frames (`widen_to_history`), exported."""
    pytest.importorskip("onnxruntime")
    from pathlib import Path

    from deploy.export import export
    root = tmp_path_factory.mktemp("stacked-mine-v1")
    src = widen_to_history(Path(__file__).resolve().parents[1] / "models" / "mine-v1", root / "src")
    export(src, root / "exported", parity_observations=500)
    return root
