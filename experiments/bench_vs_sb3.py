"""Stable-Baselines3 PPO against MineSAR on the same stage-1 UAV task, same cores, same wall clock.

Each system trains for ``--minutes`` of wall clock on this machine, one after the other
in this run, and then its final policy is evaluated deterministically on the same seeded
episodes of the Gymnasium wrapper (``minesar.sim.gym_uav.UAVSearchEnv``):

- SB3: ``PPO("MlpPolicy")`` on ``SubprocVecEnv`` of ``--envs`` wrappers (one process per
  env, as SB3 runs them) under ``VecNormalize`` (observations and rewards, as an SB3 user
  would), learner on one torch thread. The paper's hyperparameters mapped to SB3 names:
  learning_rate 3e-4, n_steps = buffer_size / envs (one 4096-sample rollout per update),
  batch_size 512, n_epochs 3, gamma 0.99, gae_lambda 0.95, clip_range 0.2, clip_range_vf 0.2,
  ent_coef = beta / 4 (SB3 sums the Gaussian entropy over the 4 action dimensions, ML-Agents
  and MineSAR average it), vf_coef 0.5, max_grad_norm 0.5, 2 x 256 SiLU layers,
  log_std_init -1 (MineSAR's init_log_std), VecNormalize clip_obs 5 (MineSAR's clip). SB3
  has no ICM: it runs plain PPO, so MineSAR is measured both with its ICM (the paper's
  algorithm, more work per sample) and without (``--no-curiosity``, the like-for-like).
  The schedules decay over 1e7 steps in the paper's config; over minutes that is constant.
- MineSAR in-process: ``python -m learner --local --stage1-only`` with the same env count.
- MineSAR over Zenoh: ``python -m learner --listen ...`` + ``python -m actors`` on loopback.

MineSAR's collectors step ``MineEnv(stage=1)``, which the wrapper wraps with identical
transitions (tests/sim/test_gym_uav.py). Printed per system: env steps/s over the whole budget
(startup included), time to 80 % training arrival (arrival rate of the episodes finished in
one 4096-step window), final deterministic arrival over ``--eval-episodes`` with a 95 %
Wilson interval, and the ratios against SB3 from this run. Load from other processes slows
every system; the load average is printed with the figures.

Needs the optional extra: ``pip install -e '.[bench]'`` (scripts/setup_env.sh installs it).

    .venv/bin/python -m experiments.bench_vs_sb3 [--minutes 2] [--envs 16] [--systems sb3,minesar,minesar-noicm,zenoh]
        [--eval-episodes 100] [--layout original] [--seed 0] [--out docs/results/bench/bench_vs_sb3.txt]
"""
from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from experiments.report_out import emit_report
from minesar.metrics import read_rows


ROOT = Path(__file__).resolve().parents[1]

PY = sys.executable
WINDOW = 4096  # samples per update (paper.yaml buffer_size): the arrival-rate window of both systems
MIN_EPISODES = 10  # a window with fewer finished episodes does not count for "80 % arrival"


def _load() -> str:
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def _make_env(layout: str, seed: int) -> Callable[[], Any]:
    def f():
        from minesar.sim.gym_uav import UAVSearchEnv
        return UAVSearchEnv(layout, seed=seed)
    return f


# ------------------------------------------------------------------------------------------ evaluation
def evaluate(act: Callable[[np.ndarray], np.ndarray], layout: str, episodes: int, seed: int,
             batch: int = 20) -> dict[str, float]:
    """Deterministic arrival over ``episodes`` seeded stage-1 episodes, ``batch`` in lockstep,
    through the harness every method uses (`minesar.eval.run_episodes`)."""
    from minesar.eval import FunctionPolicy, run_episodes, summarize
    from minesar.sim.env_config import EnvConfig
    s = summarize(run_episodes({"uav": FunctionPolicy(act)}, EnvConfig(layout=layout).validate(), 1,
                               [seed + i for i in range(episodes)], lockstep=batch))
    lo, hi = s["ci95"]  # stage 1: success is the UAV's arrival
    return {"arrival": s["uav_arrival_rate"], "lo": lo, "hi": hi, "episodes": episodes}


# ------------------------------------------------------------------------------------------ SB3
def run_sb3(layout: str, envs: int, seconds: float, seed: int, cfg: Any) -> dict[str, Any]:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import SubprocVecEnv, VecNormalize

    torch.set_num_threads(1)
    uav = cfg.agents["uav"]
    t0 = time.monotonic()
    venv = SubprocVecEnv([_make_env(layout, seed + i) for i in range(envs)], start_method="spawn")
    venv.seed(seed)
    venv = VecNormalize(venv, norm_obs=True, norm_reward=True, clip_obs=5.0, gamma=uav.extrinsic_gamma)
    model = PPO("MlpPolicy", venv, learning_rate=uav.learning_rate, n_steps=max(1, uav.buffer_size // envs),
                batch_size=uav.batch_size, n_epochs=uav.num_epoch, gamma=uav.extrinsic_gamma, gae_lambda=uav.lambd,
                clip_range=uav.epsilon, clip_range_vf=uav.epsilon if uav.value_clip else None,
                ent_coef=uav.beta / 4.0, vf_coef=0.5, max_grad_norm=uav.max_grad_norm, seed=seed, device="cpu",
                policy_kwargs={"net_arch": [uav.hidden_units] * uav.num_layers, "activation_fn": torch.nn.SiLU,
                               "log_std_init": uav.init_log_std}, verbose=0)

    class Clock(BaseCallback):
        """Stops at the wall-clock budget; records arrival per WINDOW env steps."""

        def __init__(self) -> None:
            super().__init__()
            self.rows: list[dict[str, float]] = []
            self.eps = self.arr = 0
            self.next_row = WINDOW

        def _on_step(self) -> bool:
            for d, info in zip(self.locals["dones"], self.locals["infos"]):
                if d:
                    self.eps += 1
                    self.arr += bool(info.get("arrived", False))
            if self.num_timesteps >= self.next_row:
                self.rows.append({"env_steps": self.num_timesteps, "wall_s": time.monotonic() - t0,
                                  "episodes": self.eps, "arrival_rate": self.arr / self.eps if self.eps else float("nan")})
                self.eps = self.arr = 0
                self.next_row += WINDOW
            return time.monotonic() - t0 < seconds

    clock = Clock()
    model.learn(total_timesteps=10**10, callback=clock)
    wall = time.monotonic() - t0
    steps = model.num_timesteps
    venv.training = False
    obs_rms = venv.obs_rms

    def act(obs: np.ndarray) -> np.ndarray:
        z = np.clip((obs - obs_rms.mean) / np.sqrt(obs_rms.var + venv.epsilon), -5.0, 5.0).astype(np.float32)
        a, _ = model.predict(z, deterministic=True)
        return np.clip(a, -1.0, 1.0)

    venv.close()
    return {"steps": steps, "wall": wall, "rows": clock.rows, "act": act}


# ------------------------------------------------------------------------------------------ MineSAR
def _rows(metrics: Path) -> list[dict[str, float]]:
    return [{"env_steps": m["env_steps"], "wall_s": m["wall_s"], "episodes": m.get("uav/episodes", 0),
             "arrival_rate": m.get("uav/arrival_rate")} for m in read_rows(metrics, missing_ok=False)]


def _minesar_result(run: Path, wall: float) -> dict[str, Any]:
    from minesar.nn.policy import load_policy
    rows = _rows(run / "metrics.jsonl")
    pol = load_policy(run / "policies" / "uav.pt", "uav")
    steps = rows[-1]["env_steps"] if rows else 0
    return {"steps": steps, "wall": wall, "rows": rows, "act": lambda o: pol.act(o, deterministic=True)}


def run_minesar_local(tmp: Path, layout: str, envs: int, seconds: float, seed: int, config: str,
                      workers: int | None, curiosity: bool) -> dict[str, Any]:
    runs = tmp / ("local" if curiosity else "local-noicm")
    cmd = [PY, "-m", "learner", "--local", "--envs", str(envs), "--config", config, "--layout", layout,
           "--stage1-only", "--seed", str(seed), "--run-id", "b", "--runs-dir", str(runs), "--quiet",
           "--no-tensorboard", "--max-minutes", str(seconds / 60)]
    if workers:
        cmd += ["--workers", str(workers)]
    if not curiosity:
        cmd.append("--no-curiosity")
    t0 = time.monotonic()
    subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=seconds + 180,
                   check=True)
    return _minesar_result(runs / "b", time.monotonic() - t0)


def run_minesar_zenoh(tmp: Path, layout: str, envs: int, seconds: float, seed: int, config: str,
                      actors: int) -> dict[str, Any]:
    runs = tmp / "zenoh"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        ep = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    t0 = time.monotonic()
    lp = subprocess.Popen([PY, "-m", "learner", "--config", config, "--stage1-only", "--seed", str(seed),
                           "--run-id", "b", "--runs-dir", str(runs), "--listen", ep, "--quiet", "--no-tensorboard",
                           "--max-minutes", str(seconds / 60)], cwd=ROOT,
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ap = subprocess.Popen([PY, "-m", "actors", "--connect", ep, "--run-id", "b", "--num-actors", str(actors),
                           "--envs-per-actor", str(max(1, envs // actors)), "--layout", layout,
                           "--actor-prefix", "bench", "--seed", str(seed)], cwd=ROOT,
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        lp.wait(timeout=seconds + 180)
    finally:
        ap.send_signal(signal.SIGTERM)
        ap.wait(timeout=30)
    return _minesar_result(runs / "b", time.monotonic() - t0)


# ------------------------------------------------------------------------------------------ report
def steady(rows: list[dict[str, float]]) -> float:
    """Env steps/s between the first and the last recorded window (process startup excluded)."""
    if len(rows) < 2 or rows[-1]["wall_s"] <= rows[0]["wall_s"]:
        return float("nan")
    return (rows[-1]["env_steps"] - rows[0]["env_steps"]) / (rows[-1]["wall_s"] - rows[0]["wall_s"])


def time_to(rows: list[dict[str, float]], level: float = 0.8) -> float:
    for r in rows:
        a = r.get("arrival_rate")
        if a is not None and a == a and r.get("episodes", 0) >= MIN_EPISODES and a >= level:
            return float(r["wall_s"])
    return float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=2.0, help="wall clock per system (default: %(default)s)")
    ap.add_argument("--envs", type=int, default=16, help="envs per system (default: %(default)s)")
    ap.add_argument("--systems", default="sb3,minesar,minesar-noicm,zenoh",
                    help="comma list of sb3, minesar, minesar-noicm, zenoh (default: %(default)s)")
    ap.add_argument("--workers", type=int, default=None, help="MineSAR in-process workers (default: the learner's)")
    ap.add_argument("--actors", type=int, default=1, help="MineSAR Zenoh actor processes (default: %(default)s)")
    ap.add_argument("--eval-episodes", type=int, default=100, help="deterministic evaluation episodes (default: %(default)s)")
    ap.add_argument("--layout", default="original")
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper.yaml"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="also write the report to this file")
    args = ap.parse_args(argv)
    systems = [s.strip() for s in args.systems.split(",") if s.strip()]
    bad = sorted(set(systems) - {"sb3", "minesar", "minesar-noicm", "zenoh"})
    if bad or args.minutes <= 0 or args.envs < 1:
        print(f"error: unknown systems {bad} or bad --minutes/--envs", file=sys.stderr)
        return 2
    if "sb3" in systems:
        try:
            import stable_baselines3  # noqa: F401
        except ImportError:
            print("error: stable-baselines3 is not installed: pip install -e '.[bench]'", file=sys.stderr)
            return 2
    from learner.config import load_config
    cfg = load_config(args.config)
    seconds = args.minutes * 60
    lines = [f"bench_vs_sb3: layout {args.layout}, {args.envs} envs per system, {args.minutes:g} min each, "
             f"{os.cpu_count()} cpus, load avg at start {_load()}"]
    print(lines[0], flush=True)
    results: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_vs_sb3_") as d:
        tmp = Path(d)
        for s in systems:
            t = time.monotonic()
            if s == "sb3":
                r = run_sb3(args.layout, args.envs, seconds, args.seed, cfg)
            elif s in ("minesar", "minesar-noicm"):
                r = run_minesar_local(tmp, args.layout, args.envs, seconds, args.seed, args.config, args.workers,
                                      curiosity=s == "minesar")
            else:
                r = run_minesar_zenoh(tmp, args.layout, args.envs, seconds, args.seed, args.config, args.actors)
            r["eval"] = evaluate(r["act"], args.layout, args.eval_episodes, seed=10_000 + args.seed)
            r["t80"] = time_to(r["rows"])
            results[s] = r
            print(f"  {s}: {r['steps']} env steps in {r['wall']:.0f} s, eval arrival {r['eval']['arrival']:.0%} "
                  f"(took {time.monotonic() - t:.0f} s; load avg {_load()})", flush=True)
    names = {"sb3": "SB3 PPO (SubprocVecEnv)", "minesar": "MineSAR in-process, PPO2-ICM",
             "minesar-noicm": "MineSAR in-process, PPO2", "zenoh": f"MineSAR Zenoh {args.actors} actor(s), PPO2-ICM"}
    base = results.get("sb3")
    lines.append(f"{'system':<38}{'env steps/s':>12}{'x SB3':>7}{'steady /s':>11}{'x SB3':>7}"
                 f"{'t 80% train arr.':>18}{'x SB3':>7}   final det. arrival (95% CI)")
    for s, r in results.items():
        sps, st = r["steps"] / r["wall"], steady(r["rows"])
        ratio = f"{sps / (base['steps'] / base['wall']):.2f}" if base and base["steps"] else "-"
        bst = steady(base["rows"]) if base else float("nan")
        sratio = f"{st / bst:.2f}" if bst == bst and bst > 0 and st == st else "-"
        t80 = r["t80"]
        t80s = f"{t80:.0f} s" if t80 == t80 else "not reached"
        tr = f"{base['t80'] / t80:.2f}" if base and t80 == t80 and base["t80"] == base["t80"] else "-"
        e = r["eval"]
        lines.append(f"{names[s]:<38}{sps:>12.0f}{ratio:>7}{st:>11.0f}{sratio:>7}{t80s:>18}{tr:>7}   "
                     f"{e['arrival']:.1%} ({e['lo']:.1%}-{e['hi']:.1%}, n={e['episodes']})")
    lines.append("env steps/s: whole budget, startup included; steady: between the first and last 4096-step "
                 "window (startup excluded)")
    lines.append("x SB3 for time: SB3's time / this system's (above 1 = sooner). Load avg at end " + _load())
    return emit_report(lines, args.out)


if __name__ == "__main__":
    sys.exit(main())
