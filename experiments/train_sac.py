"""SAC on the stage-1 UAV task: the paper's third row of Table III (SAC, UAV only, stage 1).

    .venv/bin/python -m experiments.train_sac --layout original --seed 0 --max-minutes 6 --run-id sac-original-s0
    .venv/bin/python -m experiments.train_sac --eval-only --run-id sac-original-s0 --layout complex \\
        --episodes 1000 --workers 2 --eval-seed 0 --json docs/results/table3/sac-original-s0.complex.stage1.json

Which implementation and why: Stable-Baselines3's ``SAC`` (twin Q critics, target networks,
automatic entropy temperature, tanh-squashed Gaussian policy). It is well kept and widely
used, so a SAC row cannot be blamed on a home-grown bug, and it consumes the same Gymnasium
wrapper of the task that ``experiments.bench_vs_sb3`` already trains SB3 PPO on
(``minesar.sim.gym_uav.UAVSearchEnv``, id ``MineSAR/UAVSearch-v0``): ``MineEnv(stage=1)``,
the same observation, action box, MAVLink command path, reward in paper units and episode
ends that MineSAR's PPO2-ICM trains on. The paper gives no SAC hyperparameters, so SB3's
defaults stand, except where the paper's own choices carry over:
2 x 256 hidden layers (the paper's trunk), the reward multiplied by ``reward_scale`` 0.001
before learning (configs/paper.yaml; rewards are O(10^4) and SAC's entropy temperature is
tuned against reward magnitude), observations normalised by running statistics
(``VecNormalize``, clip 5, MineSAR's clip), gamma 0.99. One gradient step per env step
(standard SAC; ``--train-freq``/``--gradient-steps`` change the ratio). On this 2-core machine
that is ~50-100 env steps/s against PPO2's ~3000: at equal wall clock SAC sees ~40x fewer env
steps (the paper: "five times slower than PPO2 for the same number of steps").

Outputs in ``RUNS_DIR/RUN_ID/``: ``metrics.jsonl`` (one row per 4096 env steps, MineSAR's
PPO update size, with the keys ``experiments.plot_curves`` and ``experiments.plot_table3`` read:
``env_steps``, ``wall_s``, ``stage`` (1), ``uav/episodes``, ``uav/mean_return`` (paper units),
``uav/arrival_rate``, ``uav/collision_rate``, ``uav/timeout_rate``), ``sac.zip`` (the SB3
model), ``vecnormalize.pkl`` (observation statistics) and ``config.json`` (arguments,
hyperparameters, versions). ``--eval-only`` evaluates a saved run: ``--episodes``
deterministic episodes with seeds EVAL_SEED+i (as ``python -m minesar.eval``), result written
as the same JSON object ``minesar.eval --json`` writes (success = UAV arrival, stage 1).

Needs the optional extra ``bench``: ``pip install -e '.[bench]'`` (scripts/setup_env.sh
installs it).
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from minesar.metrics import append_row


ROOT = Path(__file__).resolve().parents[1]

WINDOW = 4096          # env steps per metrics row (configs/paper.yaml buffer_size: one PPO update)
REWARD_SCALE = 0.001   # configs/paper.yaml reward_scale
MODEL_FILE, NORM_FILE = "sac.zip", "vecnormalize.pkl"


def require_sb3() -> None:
    """Exit with a clear message when the optional extra is missing (not a traceback)."""
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        print("error: experiments.train_sac needs stable-baselines3, the optional extra 'bench': "
              "pip install -e '.[bench]' (or run scripts/setup_env.sh)", file=sys.stderr)
        raise SystemExit(2)


def _make_env(layout: str, seed: int):
    def f():
        import gymnasium
        from minesar.sim.gym_uav import UAVSearchEnv

        class ScaleReward(gymnasium.RewardWrapper):
            """Learning sees reward * REWARD_SCALE; metrics read the paper-unit return from info."""

            def reward(self, r: float) -> float:
                return float(r) * REWARD_SCALE

        return ScaleReward(UAVSearchEnv(layout, seed=seed))
    return f


# ------------------------------------------------------------------------------------------ training
def train(args: argparse.Namespace) -> int:
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
    from minesar.provenance import versions

    torch.set_num_threads(args.torch_threads)
    run = Path(args.runs_dir) / args.run_id
    if (run / MODEL_FILE).exists() and not args.force:
        print(f"error: {run}/{MODEL_FILE} exists (a finished run); choose another --run-id or pass --force",
              file=sys.stderr)
        return 2
    run.mkdir(parents=True, exist_ok=True)
    hp = {"learning_rate": 3e-4, "buffer_size": args.buffer_size, "batch_size": 256, "learning_starts": 1000,
          "tau": 0.005, "gamma": 0.99, "train_freq": args.train_freq, "gradient_steps": args.gradient_steps, "ent_coef": "auto",
          "net_arch": [256, 256], "reward_scale": REWARD_SCALE, "obs_norm_clip": 5.0, "envs": args.envs}
    (run / "config.json").write_text(json.dumps({
        "algo": "sac", "implementation": "stable-baselines3 SAC", "layout": args.layout, "seed": args.seed,
        "max_minutes": args.max_minutes, "max_steps": args.max_steps, "hyperparameters": hp,
        "versions": {**versions(), "stable_baselines3": __import__("stable_baselines3").__version__},
        "command": sys.argv}, indent=2))
    t0 = time.monotonic()
    venv = DummyVecEnv([_make_env(args.layout, args.seed + i) for i in range(args.envs)])
    venv.seed(args.seed)
    venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=5.0, gamma=hp["gamma"])
    model = SAC("MlpPolicy", venv, learning_rate=hp["learning_rate"], buffer_size=hp["buffer_size"],
                batch_size=hp["batch_size"], learning_starts=hp["learning_starts"], tau=hp["tau"],
                gamma=hp["gamma"], train_freq=hp["train_freq"], gradient_steps=hp["gradient_steps"],
                ent_coef=hp["ent_coef"], policy_kwargs={"net_arch": hp["net_arch"]}, seed=args.seed,
                device="cpu", verbose=0)
    budget_s = args.max_minutes * 60 if args.max_minutes else float("inf")
    max_steps = args.max_steps or 10**12
    metrics = run / "metrics.jsonl"
    metrics.unlink(missing_ok=True)  # a new run, as the learner's: rows are appended

    class Recorder(BaseCallback):
        """One metrics row per WINDOW env steps; stops at the wall-clock or step budget."""

        def __init__(self) -> None:
            super().__init__()
            self.rows = 0
            self.next_row = WINDOW
            self.reset_window()

        def reset_window(self) -> None:
            self.ret: list[float] = []
            self.arr = self.col = self.tout = 0

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"]):
                if done:
                    self.ret.append(float(info["episode_return"]))
                    self.arr += bool(info["arrived"])
                    self.col += bool(info["collided"])
                    self.tout += bool(info["timeout"])
            n = self.num_timesteps
            stop = time.monotonic() - t0 >= budget_s or n >= max_steps
            if n >= self.next_row or stop:
                self.write(n)
                self.next_row += WINDOW
            return not stop

        def write(self, n: int) -> None:
            k = len(self.ret)
            ent = float(torch.exp(model.log_ent_coef.detach()).item()) if getattr(model, "log_ent_coef", None) is not None else None
            row: dict[str, Any] = {
                "update": self.rows + 1, "env_steps": int(n), "uav_steps": int(n), "ugv_steps": 0,
                "wall_s": round(time.monotonic() - t0, 3), "stage": 1, "layout": args.layout, "envs": args.envs,
                "algo": "sac", "seed": args.seed, "sac/ent_coef": ent,
                "uav/episodes": k, "uav/mean_return": float(np.mean(self.ret)) if k else None,
                "uav/arrival_rate": self.arr / k if k else None, "uav/collision_rate": self.col / k if k else None,
                "uav/timeout_rate": self.tout / k if k else None, "uav/success_rate": self.arr / k if k else None,
                "ugv/episodes": 0, "ugv/mean_return": None, "ugv/arrival_rate": None,
            }
            append_row(metrics, row)
            self.rows += 1
            if not args.quiet:
                ar = "-" if row["uav/arrival_rate"] is None else f"{row['uav/arrival_rate']:.0%}"
                mr = "-" if row["uav/mean_return"] is None else f"{row['uav/mean_return']:.0f}"
                print(f"sac {args.run_id}: {n} steps, {row['wall_s']:.0f} s, {k} episodes, return {mr}, "
                      f"arrival {ar}", flush=True)
            self.reset_window()

    try:
        model.learn(total_timesteps=max_steps, callback=Recorder())
    except KeyboardInterrupt:
        print("interrupted: saving the model", file=sys.stderr)
    model.save(run / MODEL_FILE)
    venv.save(str(run / NORM_FILE))
    venv.close()
    print(f"run {args.run_id}: {model.num_timesteps} env steps in {time.monotonic() - t0:.0f} s; "
          f"model in {run / MODEL_FILE}, metrics in {run / 'metrics.jsonl'}")
    return 0


# ------------------------------------------------------------------------------------------ evaluation
def _load_actor(run: Path):
    """A batched deterministic act(obs) from a saved run: normalise with the training statistics,
    take the tanh of the policy mean (SB3's deterministic SAC action)."""
    import pickle
    import torch
    from stable_baselines3 import SAC
    torch.set_num_threads(1)
    model = SAC.load(run / MODEL_FILE, device="cpu")
    with open(run / NORM_FILE, "rb") as fh:
        norm = pickle.load(fh)
    rms, eps, clip = norm.obs_rms, norm.epsilon, norm.clip_obs

    def act(obs: np.ndarray) -> np.ndarray:
        z = np.clip((obs - rms.mean) / np.sqrt(rms.var + eps), -clip, clip).astype(np.float32)
        a, _ = model.predict(z, deterministic=True)
        return np.clip(a, -1.0, 1.0)
    return act


def _eval_chunk(job: tuple[str, str, list[int], int]) -> list[dict[str, Any]]:
    """One worker's episodes, through the harness every method uses (`minesar.eval.run_episodes`)."""
    run, layout, seeds, lockstep = job
    from minesar.eval import FunctionPolicy, run_episodes
    from minesar.sim.env_config import EnvConfig
    return run_episodes({"uav": FunctionPolicy(_load_actor(Path(run)))}, EnvConfig(layout=layout).validate(), 1,
                        seeds, lockstep)


def evaluate(run: Path, layout: str, episodes: int, workers: int, seed: int) -> dict[str, Any]:
    """The dict ``minesar.eval.evaluate`` returns, for a SAC run on the stage-1 task."""
    seeds = [seed + i for i in range(episodes)]
    jobs = [(str(run), layout, seeds[i::workers], 16) for i in range(workers) if seeds[i::workers]]
    t = time.perf_counter()
    if len(jobs) > 1:
        with mp.get_context("spawn").Pool(len(jobs)) as pool:
            res = [r for part in pool.map(_eval_chunk, jobs) for r in part]
    else:
        res = [r for job in jobs for r in _eval_chunk(job)]
    from minesar.eval import summarize
    # stage 1: the task is the UAV's, so success is its arrival
    return {"checkpoint": str(run / MODEL_FILE), "layout": layout, "stage": 1, "seed": seed, **summarize(res),
            "wall_s": time.perf_counter() - t,
            "algo": "sac"}


def eval_main(args: argparse.Namespace) -> int:
    run = Path(args.runs_dir) / args.run_id
    if not (run / MODEL_FILE).is_file() or not (run / NORM_FILE).is_file():
        print(f"error: {run}: no {MODEL_FILE} and {NORM_FILE} (train first, without --eval-only)", file=sys.stderr)
        return 2
    res = evaluate(run, args.layout, args.episodes, args.workers, args.eval_seed)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=2))
    lo, hi = res["ci95"]
    print(f"layout {res['layout']}, {res['episodes']} episodes, stage 1 (SAC, UAV alone)")
    print(f"success rate     {res['success_rate']:.1%}  (95% CI {lo:.1%} .. {hi:.1%})  [UAV reached the victim]")
    print(f"collision rate   {res['collision_rate']:.1%}")
    print(f"timeout rate     {res['timeout_rate']:.1%}")
    print(f"mean episode     {res['mean_episode_s']:.1f} s   ({res['wall_s']:.0f} s wall)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--layout", default="original", help="builtin or YAML layout to train (or evaluate) on")
    ap.add_argument("--seed", type=int, default=0, help="training seed (env i of --envs gets SEED+i)")
    ap.add_argument("--run-id", default=None, help="run name: output in RUNS_DIR/RUN_ID (default: a timestamp)")
    ap.add_argument("--runs-dir", default="runs")
    ap.add_argument("--max-minutes", type=float, default=None, help="wall-clock budget of the training")
    ap.add_argument("--max-steps", type=int, default=None, help="env-step budget of the training")
    ap.add_argument("--envs", type=int, default=1, help="envs stepped in lockstep (default: %(default)s)")
    ap.add_argument("--buffer-size", type=int, default=1_000_000, help="replay buffer (default: %(default)s)")
    ap.add_argument("--train-freq", type=int, default=1,
                    help="collect this many vector-env steps between updates (default: %(default)s)")
    ap.add_argument("--gradient-steps", type=int, default=1,
                    help="gradient steps per update (default: %(default)s: with --envs 1 and --train-freq 1, "
                         "standard SAC's one gradient step per env step)")
    ap.add_argument("--torch-threads", type=int, default=1)
    ap.add_argument("--force", action="store_true", help="overwrite a finished run of the same name")
    ap.add_argument("--quiet", action="store_true")
    e = ap.add_argument_group("evaluation")
    e.add_argument("--eval-only", action="store_true", help="evaluate the saved run RUN_ID on --layout; no training")
    e.add_argument("--episodes", type=int, default=1000)
    e.add_argument("--workers", type=int, default=2)
    e.add_argument("--eval-seed", type=int, default=0, help="episode i uses seed EVAL_SEED+i (minesar.eval's --seed)")
    e.add_argument("--json", default=None, help="write the evaluation as minesar.eval's JSON object")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    require_sb3()
    from minesar.sim.layout import LayoutError, load_layout
    from minesar.wire.topics import validate_run_id
    try:
        load_layout(args.layout)
        if args.eval_only and not args.run_id:
            raise ValueError("--eval-only needs --run-id")
        args.run_id = args.run_id or time.strftime("sac-%Y%m%d-%H%M%S")
        validate_run_id(args.run_id)
    except (LayoutError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.eval_only:
        if args.episodes < 1 or args.workers < 1:
            print("error: --episodes and --workers must be >= 1", file=sys.stderr)
            return 2
        return eval_main(args)
    if not args.max_minutes and not args.max_steps:
        print("error: give a budget: --max-minutes and/or --max-steps", file=sys.stderr)
        return 2
    if args.train_freq < 1 or args.gradient_steps < 1 or args.envs < 1 or (args.max_steps is not None and args.max_steps < 1) or (
            args.max_minutes is not None and args.max_minutes <= 0):
        print("error: --envs, --train-freq, --gradient-steps, --max-steps and --max-minutes must be positive", file=sys.stderr)
        return 2
    return train(args)


if __name__ == "__main__":
    sys.exit(main())
