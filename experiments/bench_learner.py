"""Where the learner's time goes, measured within one run (ratios and shares, not absolutes).

1. Update throughput: samples/s through one full PPO2-ICM update (``AgentTrainer.update``)
   per agent (UAV continuous, UGV discrete) on one torch thread, on real segments from a
   ``minesar.collector.Collector`` in stage 2 (both agents act) with fresh policies, one
   buffer_size batch each (the config's). With curiosity on and off, interleaved repeat by
   repeat so load from other processes hits both alike; the ICM's share of the update is
   (t_icm - t_no_icm) / t_icm, and also the time of the ICM's own work alone (intrinsic
   reward + its minibatch loss/backward/Adam steps) over t_icm.
2. A short local run (``LocalTrainer``, default 8 envs in 2 worker processes, 40k env steps,
   in a temporary folder): the share of the learner's wall time spent in updates (from
   metrics.jsonl's ``update_s``/``wall_s`` and from in-process timers) against waiting for /
   unpickling / ingesting experience, checkpointing and weight broadcast, and the workers'
   env-stepping rate as the learner receives it.
3. Collector rates in-process (one worker's share of the envs): ``Collector.collect`` with
   policy inference, the same with a no-inference stand-in policy (random actions), and the
   bare ``env.step`` loop, so the inference and bookkeeping cost per env step is visible.

Machine load from other processes makes absolute numbers noisy; compare the ratios.

    .venv/bin/python -m experiments.bench_learner [--config configs/paper.yaml] [--layout original]
        [--repeats 3] [--envs 8] [--workers 2] [--max-steps 40000] [--collector-steps 4096]
        [--skip-update] [--skip-local] [--skip-collector]
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
from typing import Any, Callable

import numpy as np
import torch

from learner.config import TrainerConfig, load_config
from learner.ppo import AgentTrainer
from minesar.collector import Collector
from minesar.metrics import read_rows
from minesar.segment import Segment
from minesar.sim import make_env
from minesar.sim.spec import ACTION_SPECS, AGENTS


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Clock of the single-process parts (1 and 3): CPU time of this process by default (one
# torch thread, one BLAS thread: waiting for a core on a loaded machine is not counted);
# part 2 (several processes) always uses wall time.
CLOCK = time.process_time


def _mean_std(xs: list[float]) -> tuple[float, float]:
    a = np.asarray(xs, float)
    return float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else 0.0


# ------------------------------------------------------------------------------------------
# 1. update throughput
def collect_batches(cfg: TrainerConfig, layout: str, num_envs: int, seed: int) -> dict[str, list[Segment]]:
    """Stage-2 segments from fresh policies until each agent holds >= its buffer_size samples
    (the same rule as ``LearnerCore.ready``: whole segments, the last one may overshoot)."""
    trainers = {a: AgentTrainer(a, cfg.agents[a], cfg) for a in AGENTS}
    col = Collector(layout, num_envs=num_envs, stage=2, seed=seed)
    col.set_weights({a: t.policy_state(stage=2) for a, t in trainers.items()}, version=0, stage=2)
    horizon = min(cfg.agents[a].time_horizon for a in AGENTS)
    pool: dict[str, list[Segment]] = {a: [] for a in AGENTS}
    have = {a: 0 for a in AGENTS}
    while any(have[a] < cfg.agents[a].buffer_size for a in AGENTS):
        segs, _ = col.collect(horizon)
        for s in segs:
            pool[s.agent].append(s)
            have[s.agent] += len(s)
    out: dict[str, list[Segment]] = {}
    for a in AGENTS:
        n, out[a] = 0, []
        for s in pool[a]:
            if n >= cfg.agents[a].buffer_size:
                break
            out[a].append(s)
            n += len(s)
    return out


def icm_only_time(trainer: AgentTrainer, segs: list[Segment]) -> float:
    """Seconds of the ICM's own work in one update: the intrinsic reward of the batch and,
    per minibatch, its loss, backward and Adam step (same shapes as ``AgentTrainer.update``)."""
    assert trainer.icm is not None and trainer.icm_optimizer is not None
    c = trainer.cfg
    obs_np = np.concatenate([s.obs for s in segs])
    nobs_np = np.concatenate([s.next_obs for s in segs])
    act_np = np.concatenate([s.actions for s in segs])
    obs = torch.as_tensor(trainer.normalizer.normalize(obs_np))
    nobs = torch.as_tensor(trainer.normalizer.normalize(nobs_np))
    acts = torch.as_tensor(act_np)
    n = obs.shape[0]
    n_mb = max(1, -(-n // c.batch_size))
    gen = torch.Generator().manual_seed(1)
    t = CLOCK()
    with torch.no_grad():
        trainer.icm.intrinsic_reward(obs, nobs, acts)
    for _ in range(c.num_epoch):
        for idx in torch.tensor_split(torch.randperm(n, generator=gen), n_mb):
            loss, fwd, inv = trainer.icm.losses(obs[idx], nobs[idx], acts[idx])
            trainer.icm_optimizer.zero_grad(set_to_none=True)
            loss.backward()
            trainer.icm_optimizer.step()
            fwd.item(), inv.item()
    return CLOCK() - t


def bench_updates(cfg: TrainerConfig, layout: str, repeats: int, num_envs: int, seed: int) -> dict[str, Any]:
    t = time.perf_counter()
    batches = collect_batches(cfg, layout, num_envs, seed)
    print(f"collected stage-2 batches in {time.perf_counter() - t:.1f} s: "
          + ", ".join(f"{a} {sum(len(s) for s in batches[a])} samples in {len(batches[a])} segments" for a in AGENTS))
    results: dict[str, Any] = {}
    for a in AGENTS:
        segs = batches[a]
        n = sum(len(s) for s in segs)
        ac = cfg.agents[a]
        variants = {
            "icm": AgentTrainer(a, dataclasses.replace(ac, curiosity_enabled=True), cfg),
            "no_icm": AgentTrainer(a, dataclasses.replace(ac, curiosity_enabled=False), cfg),
            # the reference computation (AgentTrainer(fast=False)): what the update cost before
            "icm_reference": AgentTrainer(a, dataclasses.replace(ac, curiosity_enabled=True), cfg, fast=False),
        }
        times: dict[str, list[float]] = {k: [] for k in variants}
        icm_alone: list[float] = []
        for r in range(repeats + 1):  # round 0 warms up (allocator, Adam state)
            order = list(variants) if r % 2 == 0 else list(variants)[::-1]
            for k in order:
                t0 = CLOCK()
                variants[k].update(segs, 0)
                dt = CLOCK() - t0
                if r > 0:
                    times[k].append(dt)
            if r > 0:
                icm_alone.append(icm_only_time(variants["icm"], segs))
        t_ref, sd_ref = _mean_std(times["icm_reference"])
        t_icm, sd_icm = _mean_std(times["icm"])
        t_no, sd_no = _mean_std(times["no_icm"])
        t_alone = float(np.mean(icm_alone))
        share_diff = (t_icm - t_no) / t_icm
        share_alone = t_alone / t_icm
        kind = ACTION_SPECS[a].kind
        n_mb = max(1, -(-n // ac.batch_size))
        print(f"update {a}: {n} samples in {t_icm:.2f} s = {n / t_icm:.0f} samples/s "
              f"(ICM {share_diff:.0%} of it; ICM work alone {share_alone:.0%})  "
              f"[{kind}, {ac.num_epoch} epochs x {n_mb} minibatches of ~{ac.batch_size}, "
              f"hidden {ac.hidden_units}x{ac.num_layers}, mean of {repeats}, sd {sd_icm:.2f} s]")
        print(f"update {a}, reference path (fast=False): {n / t_ref:.0f} samples/s [sd {sd_ref:.2f} s]; "
              f"fast path x{t_ref / t_icm:.2f} (goal: >= 25000 samples/s on one core)")
        print(f"update {a} without curiosity: {n} samples in {t_no:.2f} s = {n / t_no:.0f} samples/s "
              f"(curiosity makes the update x{t_icm / t_no:.2f} slower) "
              f"[sd {sd_no:.2f} s]")
        results[a] = {"samples": n, "t_icm": t_icm, "t_reference": t_ref, "t_no_icm": t_no, "t_icm_alone": t_alone,
                      "icm_share": share_diff, "icm_share_alone": share_alone}
    return results


# ------------------------------------------------------------------------------------------
# 2. a short local run
class _Timer:
    def __init__(self) -> None:
        self.s = 0.0
        self.calls = 0

    def wrap(self, fn: Callable) -> Callable:
        def inner(*a, **kw):
            t = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                self.s += time.perf_counter() - t
                self.calls += 1
        return inner


def bench_local(cfg: TrainerConfig, layout: str, num_envs: int, workers: int, max_steps: int) -> dict[str, Any]:
    from learner.local import LocalTrainer

    cfg = dataclasses.replace(cfg, max_steps=max_steps)
    with tempfile.TemporaryDirectory(prefix="bench_learner_") as tmp:
        run_dir = os.path.join(tmp, "run")
        trainer = LocalTrainer(cfg, run_dir, layout, num_envs=num_envs, workers=workers, quiet=True)
        core = trainer.core
        timers = {k: _Timer() for k in ("get", "ingest", "update", "checkpoint", "broadcast")}
        items = {"n": 0, "env_steps": 0, "first": None, "last": None, "startup": None}
        q_get = trainer.results_q.get

        def get(*a, **kw):
            item = q_get(*a, **kw)
            now = time.perf_counter()
            if items["first"] is None:
                items["first"] = now
            items["last"] = now
            items["n"] += 1
            items["env_steps"] += int(item[3])
            return item

        trainer.results_q.get = timers["get"].wrap(get)  # instance attribute; workers get the queue itself
        core.add_segment = timers["ingest"].wrap(core.add_segment)
        core.add_episodes = timers["ingest"].wrap(core.add_episodes)
        core.update = timers["update"].wrap(core.update)
        core.save_checkpoint = timers["checkpoint"].wrap(core.save_checkpoint)
        trainer._broadcast = timers["broadcast"].wrap(trainer._broadcast)
        t0 = time.perf_counter()
        trainer.run(max_wall_s=600)
        total = time.perf_counter() - t0
        lines = read_rows(os.path.join(run_dir, "metrics.jsonl"))

    if not lines:
        print("local run: no update happened (max_steps below one buffer?)")
        return {}
    upd = np.array([m["update_s"] for m in lines])
    wall = np.array([m["wall_s"] for m in lines])
    stale = sum(m.get("samples_dropped_stale", 0) for m in lines)
    ingested = sum(m.get("samples_ingested", 0) for m in lines)
    share_all = upd.sum() / wall[-1]
    share_steady = upd[1:].sum() / (wall[-1] - wall[0]) if len(lines) > 1 else float("nan")
    startup = (items["first"] - t0) if items["first"] else float("nan")
    window = (items["last"] - items["first"]) if items["first"] and items["last"] > items["first"] else float("nan")
    rate = items["env_steps"] / window if window == window else float("nan")
    ck_in_update = timers["checkpoint"].s  # includes the final save after the loop
    pure_update = timers["update"].s - ck_in_update  # update() also writes metrics and checkpoints
    print(f"local run: {num_envs} envs in {workers} workers, layout {layout}, {lines[-1]['env_steps']} env steps "
          f"(stage {lines[-1]['stage']}), {len(lines)} updates, {total:.1f} s wall "
          f"({startup:.1f} s before the first segments arrived)")
    print(f"learner wall in updates (metrics.jsonl): {share_all:.0%} of the whole run, {share_steady:.0%} between "
          f"the first and last update (mean update_s {upd.mean():.2f} s, {lines[-1].get('uav/samples', 0):.0f} uav "
          f"samples each)")
    print("learner wall breakdown (in-process timers, share of run wall):")
    parts = [
        ("waiting for + unpickling experience (results_q.get)", timers["get"].s),
        ("ingesting segments/episodes (add_segment)", timers["ingest"].s),
        ("PPO-ICM updates + metrics line", pure_update),
        ("checkpoints + policy files", ck_in_update),
        ("weights broadcast to workers", timers["broadcast"].s),
    ]
    acc = 0.0
    for name, s in parts:
        acc += s
        print(f"  {name:<55} {s:7.2f} s  {s / total:5.0%}")
    print(f"  {'other (startup, spawn, join)':<55} {total - acc:7.2f} s  {(total - acc) / total:5.0%}")
    print(f"workers' env-stepping rate (as received): {rate:.0f} env steps/s in all, "
          f"{rate / workers:.0f}/s per worker ({items['env_steps']} steps in {items['n']} batches over {window:.1f} s); "
          f"stale-dropped {stale} of {ingested + stale} samples")
    return {"update_share": share_all, "update_share_steady": share_steady, "worker_rate": rate}


# ------------------------------------------------------------------------------------------
# 3. collector rates in-process
class _RandomPolicy:
    """Stand-in for ``minesar.nn.Policy`` with no network: random actions like a fresh policy's."""

    def __init__(self, agent: str, std: float, seed: int) -> None:
        self.spec = ACTION_SPECS[agent]
        self.std = std
        self.rng = np.random.default_rng(seed)

    def act_with_logp(self, obs: np.ndarray, deterministic: bool = False) -> tuple[np.ndarray, np.ndarray]:
        n = obs.shape[0]
        if self.spec.is_continuous:
            a = self.rng.normal(0.0, self.std, (n, self.spec.dim)).astype(np.float32)
        else:
            a = self.rng.integers(0, self.spec.dim, n).astype(np.int64)
        return a, np.zeros(n, np.float32)


def bench_collector(cfg: TrainerConfig, layout: str, num_envs: int, steps: int, stage: int, seed: int) -> dict[str, float]:
    """Env steps/s of Collector.collect with inference, with a no-inference policy, and the bare env loop."""
    horizon = min(cfg.agents[a].time_horizon for a in AGENTS)
    states = {a: AgentTrainer(a, cfg.agents[a], cfg).policy_state(stage=stage) for a in AGENTS}
    real = Collector(layout, num_envs=num_envs, stage=stage, seed=seed)
    real.set_weights(states, version=0, stage=stage)
    slow = Collector(layout, num_envs=num_envs, stage=stage, seed=seed)  # torch inference (the old path)
    slow.set_weights(states, version=0, stage=stage)
    for pol in slow.policies.values():
        pol.backend = "torch"
    fake = Collector(layout, num_envs=num_envs, stage=stage, seed=seed)
    fake.set_weights(states, version=0, stage=stage)
    fake.policies = {a: _RandomPolicy(a, float(np.exp(cfg.agents[a].init_log_std)), seed + i)
                     for i, a in enumerate(AGENTS)}
    envs = [make_env(layout, stage=stage, seed=seed + i) for i in range(num_envs)]
    for i, e in enumerate(envs):
        e.reset(seed=seed + i)
    rnd = {a: _RandomPolicy(a, float(np.exp(cfg.agents[a].init_log_std)), seed + 10 + i) for i, a in enumerate(AGENTS)}

    def raw_block() -> int:
        n = 0
        pre = {a: rnd[a].act_with_logp(np.zeros((horizon * num_envs, 1), np.float32))[0] for a in AGENTS}
        for _ in range(horizon):
            for e in envs:
                acts: dict[str, Any] = {}
                for a in e.agents:
                    acts[a] = pre[a][n] if ACTION_SPECS[a].is_continuous else int(pre[a][n])
                e.step(acts)
                n += 1
                if not e.agents:
                    e.reset()
        return n

    def col_block(col: Collector) -> Callable[[], int]:
        def f() -> int:
            before = col.env_steps
            col.collect(horizon)
            return col.env_steps - before
        return f

    blocks = {"inference": col_block(real), "torch_inference": col_block(slow), "no_inference": col_block(fake),
              "raw_env": raw_block}
    tsum = {k: 0.0 for k in blocks}
    nsum = {k: 0 for k in blocks}
    for k, f in blocks.items():  # warm-up
        f()
    rounds = max(1, steps // (horizon * num_envs))
    for r in range(rounds):  # interleaved so machine load hits every variant alike
        for k in (list(blocks) if r % 2 == 0 else list(blocks)[::-1]):
            t = CLOCK()
            nsum[k] += blocks[k]()
            tsum[k] += CLOCK() - t
    rate = {k: nsum[k] / tsum[k] for k in blocks}
    us = {k: 1e6 / rate[k] for k in blocks}
    acting = "UAV" if stage == 1 else "UAV+UGV"
    print(f"collector stage {stage} ({acting} acting), {num_envs} envs, {nsum['inference']} steps each: "
          f"collect with inference {rate['inference']:.0f} env steps/s, without inference {rate['no_inference']:.0f}/s, "
          f"bare env loop {rate['raw_env']:.0f}/s")
    print(f"  per env step: inference {us['inference'] - us['no_inference']:.0f} us "
          f"({(us['inference'] - us['no_inference']) / us['inference']:.0%} of collect; goal <= 20%; through torch "
          f"{us['torch_inference'] - us['no_inference']:.0f} us = "
          f"{(us['torch_inference'] - us['no_inference']) / us['torch_inference']:.0%}), collector bookkeeping "
          f"{us['no_inference'] - us['raw_env']:.0f} us, env {us['raw_env']:.0f} us; "
          f"collect/raw-env rate ratio {rate['inference'] / rate['raw_env']:.2f}")
    return rate


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=os.path.join(ROOT, "configs", "paper.yaml"), help="trainer config YAML")
    ap.add_argument("--layout", default="original", help="builtin layout or YAML file (default: %(default)s)")
    ap.add_argument("--repeats", type=int, default=3, help="timed updates per agent and variant (default: %(default)s)")
    ap.add_argument("--collect-envs", type=int, default=8, help="envs producing the update batches (default: %(default)s)")
    ap.add_argument("--envs", type=int, default=8, help="envs of the local run (default: %(default)s)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes of the local run (default: %(default)s)")
    ap.add_argument("--max-steps", type=int, default=40000, help="env steps of the local run (default: %(default)s)")
    ap.add_argument("--collector-steps", type=int, default=4096,
                    help="env steps per variant of the in-process collector rates (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                    help="clock of parts 1 and 3: CPU time (default, robust to other load) or wall time")
    ap.add_argument("--skip-update", action="store_true", help="skip part 1 (update throughput)")
    ap.add_argument("--skip-local", action="store_true", help="skip part 2 (local run)")
    ap.add_argument("--skip-collector", action="store_true", help="skip part 3 (collector rates)")
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.envs < args.workers or args.workers < 1 or args.max_steps < 1:
        print("error: need --repeats >= 1, --workers >= 1, --envs >= --workers, --max-steps >= 1", file=sys.stderr)
        return 2
    try:
        cfg = load_config(args.config)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    global CLOCK
    CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter
    t0 = time.perf_counter()
    print(f"{args.clock} clock for parts 1 and 3; config {args.config}: buffer_size uav {cfg.agents['uav'].buffer_size}, ugv {cfg.agents['ugv'].buffer_size}; "
          f"torch threads {torch.get_num_threads()}, {os.cpu_count()} cpus, load avg "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    if not args.skip_update:
        print("--- 1. update throughput (one thread, stage-2 segments from a real Collector)")
        bench_updates(cfg, args.layout, args.repeats, args.collect_envs, args.seed)
    if not args.skip_local:
        print(f"--- 2. local run (LocalTrainer, {args.envs} envs, {args.workers} workers, {args.max_steps} env steps)")
        bench_local(cfg, args.layout, args.envs, args.workers, args.max_steps)
    if not args.skip_collector:
        per_worker = max(1, args.envs // args.workers)
        print(f"--- 3. collector rates in-process ({per_worker} envs = one worker's share, one thread)")
        for stage in (1, 2):
            bench_collector(cfg, args.layout, per_worker, args.collector_steps, stage, args.seed)
    print(f"total {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
