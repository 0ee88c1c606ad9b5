"""Export trained policies to ONNX with a MAVLink manifest.

    python -m deploy.export --checkpoint runs/NAME|models/NAME --out DIR [--layout L]
    python -m deploy.export --verify DIR

Writes DIR/uav.onnx, DIR/ugv.onnx (when the source has a UGV policy) and DIR/manifest.json.
Each graph holds the observation normaliser and the deterministic head: input ``obs``
float32 [N, obs_dim]; output ``action``: UAV float32 [N, 4] in [-1, 1] (the Gaussian mean,
clipped), UGV int64 [N] (argmax of the logits, the Table I index). Export checks parity with
onnxruntime against the torch policy on recorded observations (UAV max |diff| <= 1e-5, UGV
identical indices) and refuses to write a manifest that fails; --verify re-checks the
hashes and the parity of an exported folder against the source it names.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import json
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from deploy.manifest import (AUTOPILOT_COMPONENT, SCHEMA, SCHEMA_VERSION, UAV_SYSTEM_ID, UGV_SYSTEM_ID,
                             ManifestError, action_mapping, history_steps, load_manifest, observation_fields,
                             sha256_file)
from minesar.sim.history import ONE_FRAME

UAV_TOLERANCE = 1e-5
OPSET = 18
PARITY_OBSERVATIONS = 10_000


def _exportable(policy: Any):
    """The policy as one module: float64 normalisation exactly as RunningMeanStd does it, the
    trunk, and the deterministic head (mirror-averaged for a mirror-equivariant network)."""
    import torch
    from torch import nn

    from minesar.nn.normalizer import EPS

    class Exportable(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.model = policy.model  # its policy_output: the mirror-averaged head of a mirrored network
            norm = policy.normalizer
            self.register_buffer("mean", torch.tensor(norm.mean, dtype=torch.float64))
            self.register_buffer("std", torch.tensor(np.sqrt(norm.var + EPS), dtype=torch.float64))
            self.clip = float(norm.clip)
            self.continuous = policy.action_spec.is_continuous

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            z = ((obs.to(torch.float64) - self.mean) / self.std).clamp(-self.clip, self.clip).to(torch.float32)
            out = self.model.policy_output(z)
            return out.clamp(-1.0, 1.0) if self.continuous else out.argmax(-1)

    return Exportable().eval()


def export_onnx(policy: Any, path: Path) -> None:
    """torch.export-based exporter (torch's default since 2.9), one self-contained file."""
    import logging
    import warnings

    import torch
    logging.getLogger("torch.onnx._internal.exporter._registration").setLevel(logging.ERROR)  # torchvision ops
    module = _exportable(policy)
    dummy = torch.zeros(2, policy.model.obs_dim, dtype=torch.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        torch.onnx.export(module, (dummy,), str(path), input_names=["obs"], output_names=["action"],
                          dynamic_shapes={"obs": {0: torch.export.Dim("N", min=1, max=1 << 20)}},
                          opset_version=OPSET, dynamo=True, external_data=False, verbose=False)


def record_observations(policies: dict[str, Any], layout: str, n: int = PARITY_OBSERVATIONS, seed: int = 12345,
                        envs: int = 16, uav_history_steps: tuple[int, ...] = ONE_FRAME) -> dict[str, np.ndarray]:
    """``n`` observations per agent from stage-2 episodes driven by the policies' stochastic
    actions (wider coverage than the deterministic path, still on the policies' distribution).
    Repeatable for one ``seed``: each policy's sampler is seeded (single observations take the
    numpy path, which draws from ``policy.rng``, not torch's generator)."""
    import torch

    from minesar.sim import make_env
    torch.manual_seed(seed)
    for k, agent in enumerate(sorted(policies)):
        policies[agent].seed(seed + k)
    stage = 2 if "ugv" in policies else 1
    pool = [make_env(layout, stage=stage, uav_history_steps=uav_history_steps) for _ in range(envs)]
    obs = [e.reset(seed=seed + i)[0] for i, e in enumerate(pool)]
    got: dict[str, list[np.ndarray]] = {a: [] for a in policies}
    next_seed = seed + envs
    while min(len(v) for v in got.values()) < n:
        for i, env in enumerate(pool):
            acts = {}
            for a in env.agents:
                got[a].append(obs[i][a])
                act = policies[a].act(obs[i][a], deterministic=False)
                acts[a] = act if a == "uav" else int(act)
            o, *_ = env.step(acts)
            obs[i] = {**obs[i], **o}
            if not env.agents:
                obs[i] = env.reset(seed=next_seed)[0]
                next_seed += 1
    return {a: np.stack(v[:n]).astype(np.float32) for a, v in got.items()}


def check_parity(policies: dict[str, Any], directory: Path, observations: dict[str, np.ndarray]) -> dict[str, Any]:
    """onnxruntime against the torch policy on the same observations."""
    import onnxruntime as ort
    out: dict[str, Any] = {}
    for agent, pol in policies.items():
        x = observations[agent]
        sess = ort.InferenceSession(str(directory / f"{agent}.onnx"), providers=["CPUExecutionProvider"])
        got = sess.run(["action"], {"obs": x})[0]
        want = pol.act(x, deterministic=True)
        if agent == "uav":
            out[agent] = {"observations": len(x), "max_abs_diff": float(np.max(np.abs(got - want))),
                          "tolerance": UAV_TOLERANCE, "dtype": str(got.dtype)}
        else:
            out[agent] = {"observations": len(x), "mismatches": int(np.sum(got != want)), "dtype": str(got.dtype)}
    return out


def parity_ok(parity: dict[str, Any]) -> list[str]:
    """What fails, as sentences (empty when the export is faithful)."""
    bad = []
    for agent, r in parity.items():
        if "max_abs_diff" in r and not r["max_abs_diff"] <= UAV_TOLERANCE:
            bad.append(f"{agent}: max |onnx - torch| = {r['max_abs_diff']:.3g} > {UAV_TOLERANCE}")
        if r.get("mismatches"):
            bad.append(f"{agent}: {r['mismatches']} of {r['observations']} actions differ")
    return bad


def _source_info(source: Path) -> dict[str, Any]:
    """Run id, training layout and config hash of a run folder, model folder or checkpoint file."""
    folder = source if source.is_dir() else source.parent.parent
    info: dict[str, Any] = {"layout": "original", "config_sha256": None}
    cfg = folder / "config.yaml"
    if cfg.is_file():
        info["config_sha256"] = hashlib.sha256(cfg.read_bytes()).hexdigest()
    model_json = folder / "model.json"
    metrics = folder / "metrics.jsonl"
    if model_json.is_file():
        info.update({k: v for k, v in json.loads(model_json.read_text()).items() if k in ("layout", "run_id")})
    elif metrics.is_file():
        with open(metrics) as f:
            first = f.readline()
        try:
            info["layout"] = json.loads(first).get("layout", "original")
        except json.JSONDecodeError:
            pass
    return info


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def build_manifest(policies: dict[str, Any], layout: str, source: Path, parity: dict[str, Any],
                   directory: Path, uav_history_steps: tuple[int, ...] = ONE_FRAME) -> dict[str, Any]:
    from minesar.mavlink.observation import SensorGeometry
    from minesar.sim import make_env
    env = make_env(layout)
    envm = env.manifest()
    geom = SensorGeometry.from_layout(env.layout)
    info = _source_info(source)
    uav = policies["uav"]
    agents: dict[str, Any] = {}
    for agent, pol in policies.items():
        f = directory / f"{agent}.onnx"
        agents[agent] = {
            "model": {"file": f.name, "sha256": sha256_file(f), "opset": OPSET,
                      "input": {"name": "obs", "dtype": "float32", "shape": ["N", int(pol.model.obs_dim)]},
                      "contains": "observation normaliser (float64) + trunk + deterministic head"},
            "mavlink": {"system_id": UAV_SYSTEM_ID if agent == "uav" else UGV_SYSTEM_ID,
                        "component_id": AUTOPILOT_COMPONENT},
            "observation": observation_fields(agent, geom),
            "action": action_mapping(agent, env.command_scales, env.ugv_params.turn_rate, env.ugv_params.speed_scale),
            "policy_version": pol.policy_version, "stage": pol.stage,
        }
    if tuple(uav_history_steps) != ONE_FRAME:   # the frames the UAV model takes, stacked newest first
        agents["uav"]["history_steps"] = list(uav_history_steps)
    return {
        "schema": SCHEMA, "schema_version": SCHEMA_VERSION,
        "control_hz": float(envm["control_hz"]),
        "layout": env.layout.name,
        "sensors": {"uav_forward_range": geom.uav_forward_range, "uav_down_range": geom.uav_down_range,
                    "down_beam_tilt_deg": geom.down_beam_tilt_deg, "ugv_lidar_range": geom.ugv_lidar_range,
                    "ugv_lidar_height": env.layout.ugv_lidar_height, **envm["sensors"]},
        "vehicle": {"uav_params": envm["uav_params"],
                    "ugv_params": {"turn_rate": env.ugv_params.turn_rate, "radius": env.ugv_params.radius,
                                   "speed_scale": env.ugv_params.speed_scale}},
        "timing": {"setpoint_rate_hz": float(envm["control_hz"]), "telemetry_stale_s": 0.5,
                   "note": "one setpoint per telemetry tick; PX4 needs > 2 Hz before and during OFFBOARD"},
        "agents": agents,
        "provenance": {
            "source": str(source), "run_id": uav.metadata.get("run", info.get("run_id")),
            "env_steps": uav.metadata.get("env_steps"), "policy_version": uav.policy_version, "stage": uav.stage,
            "trained_layout": info["layout"], "config_sha256": info["config_sha256"],
            "project_version": _version("minesar"), "torch_version": _version("torch"),
            "onnx_version": _version("onnx"), "onnxruntime_version": _version("onnxruntime"),
            "exported_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        },
        "parity": parity,
    }


def _history_of(source: Path) -> tuple[int, ...]:
    """The UAV's frame ages the source run observed (its recorded env); (0,) when it records none."""
    from minesar.eval import recorded_env
    env = recorded_env(source)
    return tuple(env.uav_history_steps) if env is not None else ONE_FRAME


def export(source: str | Path, out: str | Path, layout: str | None = None,
           parity_observations: int = PARITY_OBSERVATIONS) -> dict[str, Any]:
    """Export ``source`` into ``out``; returns the manifest. Raises ManifestError on failed parity."""
    import torch
    torch.set_num_threads(1)
    from minesar.eval import load_agents
    src = Path(source)
    policies, _ = load_agents(src)
    layout = layout or _source_info(src)["layout"]
    history = _history_of(src)
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    for agent, pol in policies.items():
        export_onnx(pol, d / f"{agent}.onnx")
    parity = check_parity(policies, d, record_observations(policies, layout, parity_observations,
                                                           uav_history_steps=history))
    bad = parity_ok(parity)
    if bad:
        raise ManifestError(f"export parity failed: {'; '.join(bad)}")
    manifest = build_manifest(policies, layout, src, parity, d, uav_history_steps=history)
    tmp = d / "manifest.json.tmp"
    tmp.write_text(json.dumps(manifest, indent=2))
    tmp.replace(d / "manifest.json")
    return manifest


def verify(directory: str | Path, parity_observations: int = PARITY_OBSERVATIONS) -> dict[str, Any]:
    """Hashes and observation layout (``load_manifest``), then parity against the named source."""
    import torch
    torch.set_num_threads(1)
    from minesar.eval import load_agents
    d = Path(directory)
    m = load_manifest(d, check_hashes=True)
    src = Path(m["provenance"]["source"])
    if not src.exists():
        raise ManifestError(f"{d}: source {src} named in the manifest is not here; hashes are fine, parity not checked")
    policies, _ = load_agents(src)
    policies = {a: p for a, p in policies.items() if a in m["agents"]}
    parity = check_parity(policies, d, record_observations(policies, m["layout"], parity_observations,
                                                           uav_history_steps=history_steps(m)))
    bad = parity_ok(parity)
    if bad:
        raise ManifestError(f"{d}: parity failed: {'; '.join(bad)}")
    return parity


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.export", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--checkpoint", help="run folder, models/NAME policy folder, or learner checkpoint .pt")
    g.add_argument("--verify", metavar="DIR", help="re-check an exported folder's hashes and parity")
    ap.add_argument("--out", help="folder to write uav.onnx, ugv.onnx, manifest.json into")
    ap.add_argument("--layout", default=None,
                    help="layout whose sensor geometry the manifest states (default: the one trained on)")
    ap.add_argument("--parity-observations", type=int, default=PARITY_OBSERVATIONS,
                    help="recorded observations per agent for the parity check (default: %(default)s)")
    args = ap.parse_args(argv)
    if args.parity_observations < 1:
        print("error: --parity-observations must be >= 1", file=sys.stderr)
        return 2
    try:
        if args.verify:
            parity = verify(args.verify, args.parity_observations)
            for agent, r in parity.items():
                print(f"{agent}: {json.dumps(r)}")
            print(f"{args.verify}: hashes match, parity holds")
            return 0
        if not args.out:
            print("error: --out DIR is required with --checkpoint", file=sys.stderr)
            return 2
        m = export(args.checkpoint, args.out, args.layout, args.parity_observations)
    except (FileNotFoundError, ValueError) as e:  # ManifestError is a ValueError
        print(f"error: {e}", file=sys.stderr)
        return 2
    for agent, r in m["parity"].items():
        print(f"{agent}: {args.out}/{agent}.onnx  parity {json.dumps(r)}")
    print(f"wrote {args.out}/manifest.json (schema {SCHEMA} v{SCHEMA_VERSION}, control {m['control_hz']} Hz)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
