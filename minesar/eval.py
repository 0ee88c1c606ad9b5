"""Evaluate trained policies: deterministic episodes in parallel, success with a 95% interval.

    python -m minesar.eval --checkpoint runs/NAME/checkpoints/latest.pt --layout original \
        --episodes 1000 --workers 2 --seed 0 [--json OUT]

--checkpoint takes a learner checkpoint (.pt), a run folder (its latest checkpoint) or a
folder with uav.pt/ugv.pt policy files (a run's policies/, or a snapshot its periodic evaluation
kept in evals/vNNNNNN: both read the run's config). Without --layout or a --randomize-* flag the
episodes run in the env the run recorded (its config's env: section); with one, in the env the
flags describe (a --layout alone is that layout, fixed; the observation, history included, stays
the run's). Success is the paper's Table III measure: the UGV
reaches the victim (planar distance < theta_1); for a stage-1 checkpoint, the UAV's arrival.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path
from typing import Any, Callable, NamedTuple

import numpy as np

from minesar.nn.policy import Policy, load_policy
from minesar.nn.serialize import from_safe, safe_torch_load
from minesar.sim.env_config import EnvConfig
from minesar.sim.spec import AGENTS
from minesar.stats import wilson_interval  # noqa: F401  (re-exported: minesar.eval.wilson_interval)


def _one_line(text: str) -> str:
    lines = str(text).strip().splitlines()
    return lines[0][:300] if lines else ""


def _read_checkpoint(p: Path) -> dict[str, Any]:
    """A learner checkpoint's dict; one-line ``ValueError`` for a damaged or foreign file."""
    try:
        raw = from_safe(safe_torch_load(p))
    except Exception as e:  # truncated zip, corrupt pickle, not a torch file
        raise ValueError(f"{p}: not a readable checkpoint ({type(e).__name__}: {_one_line(str(e))[:160]})") from None
    if not isinstance(raw, dict) or "policies" not in raw:
        raise ValueError(f"{p}: not a MineSAR learner checkpoint (no 'policies')")
    return raw


def resolve_checkpoint(path: str | Path) -> Path:
    """The file or policy folder to evaluate. A run folder means its ``checkpoints/latest.pt``;
    when that is damaged, the newest readable ``ckpt-*.pt`` beside it, with a warning on stderr
    naming both; when none is readable, a one-line ``ValueError``."""
    p = Path(path)
    ck_dir = p / "checkpoints"
    if not (p.is_dir() and ck_dir.is_dir()):
        return p
    candidates = [ck_dir / "latest.pt"] if (ck_dir / "latest.pt").is_file() else []
    candidates += sorted(ck_dir.glob("ckpt-*.pt"))[::-1]
    if not candidates:
        return p
    problems: list[str] = []
    for c in candidates:
        try:
            raw = _read_checkpoint(c)
        except ValueError as e:
            problems.append(_one_line(str(e)))
            continue
        if problems:
            steps = raw.get("counters", {}).get("env_steps", "?") if isinstance(raw.get("counters"), dict) else "?"
            print(f"warning: {problems[0]}; evaluating {c} instead (env step {steps})", file=sys.stderr)
        return c
    raise ValueError(f"{p}: no readable checkpoint: {'; '.join(problems)}")


def load_agents(path: str | Path) -> tuple[dict[str, Policy], int]:
    """Policies and the stage they were trained to, from a checkpoint, run folder or policy folder."""
    p = resolve_checkpoint(path)
    if p.is_dir():
        try:
            pols = {a: load_policy(p / f"{a}.pt", a) for a in AGENTS if (p / f"{a}.pt").is_file()}
        except ValueError as e:
            raise ValueError(_one_line(str(e))) from None
        if "uav" not in pols:
            raise FileNotFoundError(f"{p}: no uav.pt policy file")
        return pols, max(pol.stage for pol in pols.values())
    if not p.is_file():
        raise FileNotFoundError(f"checkpoint not found: {p}")
    raw = _read_checkpoint(p)
    try:
        pols = {a: Policy.from_state(st, a, source=str(p)) for a, st in raw["policies"].items()}
    except (ValueError, KeyError, TypeError, RuntimeError) as e:
        raise ValueError(f"{p}: policies do not load ({_one_line(str(e))})") from None
    return pols, int(raw["stage"]["stage"]) if isinstance(raw.get("stage"), dict) and "stage" in raw["stage"] else max(
        pol.stage for pol in pols.values())


def run_policy_episode(env, policies: dict[str, Policy], seed: int, options: dict | None = None,
                       deterministic: bool = True) -> dict[str, Any]:
    obs, _ = env.reset(seed=seed, options=options)
    while env.agents:
        acts = {a: policies[a].act(obs[a], deterministic) for a in env.agents}
        acts = {a: (v if a == "uav" else int(v)) for a, v in acts.items()}
        obs, *_ = env.step(acts)
    return {"success": env.task_success, "returns": dict(env.returns)}


def run_episodes(policies: dict[str, Policy], env: EnvConfig, stage: int, seeds: list[int],
                 lockstep: int = 16) -> list[dict[str, Any]]:
    """The evaluation loop every path uses (this CLI, the learner's periodic evaluation, the
    baselines): deterministic episodes of ``env``, one per seed, ``lockstep`` envs at a time
    with one batched forward pass per agent and step. One dict per episode (`summarize`)."""
    # a baseline's act function has no model and no width to check
    env.check_obs_widths({a: getattr(getattr(p, "model", None), "obs_dim", None) for a, p in policies.items()},
                         hint="evaluate in the env the run recorded")
    base = env.load_layout()
    envs = [env.make_env(stage=stage, layout=base) for _ in range(min(lockstep, len(seeds)))]
    queue = list(seeds)
    obs: list[dict] = [e.reset(seed=queue.pop(0))[0] for e in envs]
    out: list[dict[str, Any]] = []
    active = list(range(len(envs)))
    while active:
        actions: dict[int, dict[str, Any]] = {i: {} for i in active}
        for agent in AGENTS:
            idx = [i for i in active if agent in envs[i].agents]
            if not idx:
                continue
            acts = policies[agent].act(np.stack([obs[i][agent] for i in idx]), deterministic=True)
            for k, i in enumerate(idx):
                actions[i][agent] = acts[k] if agent == "uav" else int(acts[k])
        still = []
        for i in active:
            e = envs[i]
            o, *_ = e.step(actions[i])
            obs[i] = {**obs[i], **o}
            if e.agents:
                still.append(i)
                continue
            oc = e.outcome
            out.append({"success": e.task_success, "uav_arrived": oc["uav"]["arrived"],
                        "collided": oc["uav"]["collided"] or oc["ugv"]["collided"],
                        "timeout": oc["uav"]["timeout"] or oc["ugv"]["timeout"],
                        "time_s": e.t * e.dt, "uav_return": e.returns["uav"], "ugv_return": e.returns["ugv"]})
            if queue:
                obs[i], _ = e.reset(seed=queue.pop(0))
                still.append(i)
        active = still
    return out


class FunctionPolicy:
    """A baseline's batched ``act(obs) -> actions`` (SB3's SAC or PPO) where the harness takes a
    `Policy`, so every method is evaluated by the same loop. Its actions are its own choice:
    ``deterministic`` is the caller's to honour when it builds ``act``."""

    def __init__(self, act: Callable[[np.ndarray], np.ndarray]) -> None:
        self._act = act

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:  # noqa: ARG002
        return self._act(obs)


def summarize(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Rates with the success's 95 % Wilson interval, from `run_episodes`' dicts."""
    n = len(results)
    if n == 0:
        raise ValueError("summarize: no episodes")
    k = sum(r["success"] for r in results)
    lo, hi = wilson_interval(k, n)
    return {"episodes": n, "success_rate": k / n, "ci95": [lo, hi],
            "uav_arrival_rate": sum(r["uav_arrived"] for r in results) / n,
            "collision_rate": sum(r["collided"] for r in results) / n,
            "timeout_rate": sum(r["timeout"] for r in results) / n,
            "mean_episode_s": float(np.mean([r["time_s"] for r in results])),
            "mean_uav_return": float(np.mean([r["uav_return"] for r in results]))}


class EvalJob(NamedTuple):
    """One worker's share of an evaluation (picklable for the spawn pool)."""

    path: str
    env: EnvConfig
    stage: int
    seeds: list[int]
    lockstep: int = 16


def _episodes(job: EvalJob) -> list[dict[str, Any]]:
    import torch
    torch.set_num_threads(1)
    policies, _ = load_agents(job.path)
    return run_episodes(policies, job.env, job.stage, job.seeds, job.lockstep)


def recorded_env(path: str | Path) -> EnvConfig | None:
    """The env a checkpoint, run folder or policy folder was trained in: the config's ``env``
    (this version on), else the flags older runs recorded; None when nothing is recorded."""
    p = Path(path)
    config: Any = None
    if p.is_file():
        try:
            config = _read_checkpoint(p).get("config")
        except ValueError:
            return None
        if not isinstance(config, dict):
            return None
    else:
        # a policy folder: its run's config sits beside it (policies/), or two up for the snapshots the
        # periodic evaluation keeps (evals/vNNNNNN)
        folders = [p, p.parent] + ([p.parent.parent] if p.parent.name == "evals" else [])
        for folder in folders:
            if (folder / "config.yaml").is_file():
                import yaml
                try:
                    config = yaml.safe_load((folder / "config.yaml").read_text())
                except yaml.YAMLError:
                    return None
                break
    if not isinstance(config, dict):
        return None
    if isinstance(config.get("env"), dict):
        return EnvConfig.from_dict(config["env"], where=f"{p}: env")
    legacy = (config.get("provenance") or {}).get("env") if isinstance(config.get("provenance"), dict) else None
    if not isinstance(legacy, dict) or not isinstance(legacy.get("layout"), str):
        return None
    randomize = next((r for r in ("obstacles", "layout", "mine") if legacy.get(f"randomize_{r}")), "none")
    vehicle = legacy.get("vehicle_randomization")
    return EnvConfig.from_dict({"layout": legacy["layout"], "randomize": randomize,
                                "randomize_vehicle": bool(vehicle),
                                "vehicle_ranges": vehicle if isinstance(vehicle, dict) else {}},
                               where=f"{p}: provenance.env")


def observed_as_trained(env: EnvConfig, checkpoint: str | Path) -> EnvConfig:
    """``env``'s world, observed as the checkpoint's run observed it: the env (a flag's layout, a
    benchmark's) chooses the world, and what the UAV observes (its stacked frames,
    ``uav_history_steps``) is its policy's, so a stacked policy evaluates anywhere."""
    rec = recorded_env(checkpoint)
    if rec is None or rec.uav_history_steps == env.uav_history_steps:
        return env
    return env.replace(uav_history_steps=list(rec.uav_history_steps))


def legacy_env(layout: str = "original", randomize_layout: bool = False, vehicle_scale: float | None = None,
               vehicle: dict | None = None, randomize_mine: bool | dict = False) -> EnvConfig:
    """The `EnvConfig` of `evaluate`'s older keyword arguments."""
    if vehicle is not None and vehicle_scale is not None:
        raise ValueError("evaluate: give vehicle_scale or vehicle, not both")
    from minesar.sim.vehicle_noise import VehicleRandomization
    if vehicle is not None:
        vehicle = VehicleRandomization.from_dict(vehicle).to_dict()  # refuse a bad one before any worker starts
    elif vehicle_scale is not None:
        vehicle = VehicleRandomization().scaled(vehicle_scale).to_dict()
    if randomize_layout and randomize_mine:
        raise ValueError("evaluate: randomize_layout and randomize_mine: choose one")
    randomize = "layout" if randomize_layout else ("mine" if randomize_mine else "none")
    ranges = dict(randomize_mine) if isinstance(randomize_mine, dict) else {}
    return EnvConfig.from_dict({"layout": layout, "randomize": randomize, "ranges": ranges,
                                "randomize_vehicle": vehicle is not None, "vehicle_ranges": vehicle or {}})


def evaluate(checkpoint: str | Path, layout: str = "original", episodes: int = 1000, workers: int = 2,
             seed: int = 0, stage: int | None = None, randomize_layout: bool = False,
             vehicle_scale: float | None = None, vehicle: dict | None = None,
             randomize_mine: bool | dict = False, env: EnvConfig | None = None) -> dict[str, Any]:
    """Deterministic episodes with seeds ``seed .. seed + episodes - 1`` in ``env`` (default:
    the env the other keywords describe: ``layout`` fixed, or randomised). ``vehicle_scale``:
    None, the nominal vehicle; k, every episode draws a vehicle from the training ranges of
    `VehicleRandomization` widened k times (1: what --randomize-vehicle trains on).
    ``vehicle``: any `VehicleRandomization` as a dict instead (experiments.dr_falloff varies one range)."""
    if env is None:
        env = legacy_env(layout, randomize_layout, vehicle_scale, vehicle, randomize_mine)
    checkpoint = resolve_checkpoint(checkpoint)  # once: the workers read the same file
    env = observed_as_trained(env, checkpoint)
    policies, trained_stage = load_agents(checkpoint)
    stage = stage or trained_stage
    if stage == 2 and "ugv" not in policies:
        raise ValueError(f"{checkpoint}: stage 2 evaluation needs a UGV policy")
    seeds = [seed + i for i in range(episodes)]
    chunks = [seeds[i::workers] for i in range(workers) if seeds[i::workers]]
    t = time.perf_counter()
    jobs = [EvalJob(str(checkpoint), env, stage, c) for c in chunks]
    if workers > 1:
        with mp.get_context("spawn").Pool(len(jobs)) as pool:
            results = [r for part in pool.map(_episodes, jobs) for r in part]
    else:
        results = [r for job in jobs for r in _episodes(job)]
    vehicle_dict = env.vehicle().to_dict() if env.randomize_vehicle else None
    return {
        "checkpoint": str(checkpoint),
        "layout": {"layout": "random", "mine": "mine"}.get(env.randomize, env.layout),
        "mine_ranges": dict(env.ranges) if env.randomize == "mine" and env.ranges else None,
        "env": env.to_dict(), "stage": stage, "seed": seed, "vehicle_scale": vehicle_scale,
        "vehicle_randomization": vehicle_dict,
        **summarize(results),
        "wall_s": time.perf_counter() - t,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m minesar.eval", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True, help="learner checkpoint, run folder, or policy folder")
    ap.add_argument("--layout", default=None,
                    help="a builtin (original, complex, hard, hard-complex) or a layout YAML file, fixed unless a "
                         "--randomize-* flag says otherwise (default: the env the run recorded, as it trained)")
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0, help="episode i uses seed SEED+i")
    ap.add_argument("--stage", type=int, choices=(1, 2), default=None,
                    help="evaluate as this stage (default: the checkpoint's)")
    ap.add_argument("--randomize-layout", action="store_true",
                    help="a new random layout every episode (seeded by the episode seed)")
    ap.add_argument("--randomize-mine", action="store_true",
                    help="a new mine every episode (minesar.sim.layout.random_mine: every geometric field varies)")
    ap.add_argument("--randomize-vehicle", type=float, default=None, metavar="SCALE",
                    help="every episode draws a vehicle (lidar noise/dropouts, mass, rate lag, latency) from the "
                         "training ranges widened SCALE times (1: what learner --randomize-vehicle trains on)")
    ap.add_argument("--json", default=None, help="also write the result as one JSON object")
    args = ap.parse_args(argv)
    if args.episodes < 1 or args.workers < 1:
        print("error: --episodes and --workers must be >= 1", file=sys.stderr)
        return 2
    if args.randomize_vehicle is not None and not args.randomize_vehicle >= 0:
        print(f"error: --randomize-vehicle: SCALE must be >= 0, got {args.randomize_vehicle}", file=sys.stderr)
        return 2
    try:
        told = args.layout is not None or args.randomize_layout or args.randomize_mine \
            or args.randomize_vehicle is not None
        env = None
        if not told:
            env = recorded_env(resolve_checkpoint(args.checkpoint))
            print(f"env: {env.describe() if env else 'original, fixed (the run recorded none)'} "
                  f"({'recorded by the run' if env else 'default'}; --layout L evaluates elsewhere)")
        if env is None:
            env = legacy_env(args.layout or "original", args.randomize_layout, args.randomize_vehicle,
                             randomize_mine=args.randomize_mine)
        res = evaluate(args.checkpoint, episodes=args.episodes, workers=args.workers, seed=args.seed,
                       stage=args.stage, env=env)
        res["vehicle_scale"] = args.randomize_vehicle
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
    lo, hi = res["ci95"]
    what = "UGV reached the victim" if res["stage"] == 2 else "UAV reached the victim (stage-1 task)"
    print(f"layout {res['layout']}, {res['episodes']} episodes, stage {res['stage']}")
    print(f"success rate     {res['success_rate']:.1%}  (95% CI {lo:.1%} .. {hi:.1%})  [{what}]")
    print(f"UAV arrival rate {res['uav_arrival_rate']:.1%}")
    print(f"collision rate   {res['collision_rate']:.1%}")
    print(f"timeout rate     {res['timeout_rate']:.1%}")
    print(f"mean episode     {res['mean_episode_s']:.1f} s   ({res['wall_s']:.0f} s wall)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
