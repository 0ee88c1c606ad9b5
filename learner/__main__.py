"""The MineSAR learner.

In-process training on this machine (envs in worker processes):
    python -m learner --local --envs 16 --config configs/recipe.yaml --run-id NAME \
        [--max-steps N] [--resume] [--single-stage] [--no-curiosity] [--layout L] [--randomize-obstacles]

The distributed learner service (actors attach over Zenoh and take the env from it):
    python -m learner --config configs/recipe.yaml --run-id NAME --listen tcp/127.0.0.1:7447 [--resume]

The env (layout, randomisation, vehicle) is the config's ``env:`` section; the env flags
below override it, for either mode.

A run writes runs/NAME/: config.yaml, metrics.jsonl (one JSON object per update),
checkpoints/ (latest.pt + numbered), policies/ (uav.pt, ugv.pt). Ctrl-C or SIGTERM
writes a final checkpoint; --resume continues from it.
"""
from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import sys
from pathlib import Path


def build_parser() -> argparse.ArgumentParser:
    from minesar.machine import default_layout
    ap = argparse.ArgumentParser(prog="python -m learner", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=None,
                    help="trainer config YAML (default: the paper's table, learner/configs/paper.yaml)")
    ap.add_argument("--run-id", default=None, help="run name; output goes to RUNS_DIR/RUN_ID (default: a timestamp)")
    ap.add_argument("--runs-dir", default="runs", help="parent folder of runs (default: %(default)s)")
    ap.add_argument("--resume", action="store_true", help="continue the run from runs/RUN_ID/checkpoints/latest.pt")
    ap.add_argument("--max-steps", type=int, default=None, help="stop after this many env steps (overrides the config)")
    ap.add_argument("--stop-at-steps", type=int, default=None,
                    help="stop after this many env steps; unlike --max-steps the schedules still decay over the "
                         "config's max_steps (a budget that cuts the paper's run short)")
    ap.add_argument("--max-minutes", type=float, default=None, help="stop after this much wall clock")
    ap.add_argument("--single-stage", action="store_true", help="train both agents from the start (the paper's baseline)")
    ap.add_argument("--stage1-only", action="store_true",
                    help="never promote to stage 2 (the paper's UAV-only comparisons, Fig. 4)")
    ap.add_argument("--no-curiosity", action="store_true", help="turn the ICM off for both agents (the PPO2 baseline)")
    ap.add_argument("--seed", type=int, default=None, help="override the config seed")
    ap.add_argument("--eval-every-steps", type=int, default=None,
                    help="evaluate the policy every N env steps while training (the config's evaluation.every_steps; "
                         "0: never): deterministic episodes on evaluation.layout in a niced process, into metrics.jsonl")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    ap.add_argument("--device", default="cpu",
                    help="where the PPO-ICM updates run: cpu, cuda or cuda:N (default: %(default)s; see docs/distributed.md)")
    ap.add_argument("--torch-threads", type=int, default=1,
                    help="torch threads of the learner's updates (default: %(default)s: on a small machine the "
                         "actors need the other cores; on a many-core learner box raise it)")
    ap.add_argument("--no-tensorboard", action="store_true",
                    help="do not write TensorBoard events (written beside metrics.jsonl when tensorboard is installed)")
    e = ap.add_argument_group("the env (override the config's env: section; actors take it from the learner)")
    from minesar.sim.env_config import add_env_arguments
    add_env_arguments(e, layout_help="builtin layout or YAML file (default: the config's env.layout)")
    g = ap.add_argument_group("in-process training")
    g.add_argument("--local", action="store_true", help="run envs in worker processes on this machine")
    procs, per = default_layout()
    g.add_argument("--envs", type=int, default=procs * per,
                   help="total envs (default: 16 for one worker, else 8 per worker = %(default)s)")
    g.add_argument("--workers", type=int, default=procs,
                   help="worker processes (default: cores - 1 = %(default)s; the learner keeps a core)")
    s = ap.add_argument_group("learner service (Zenoh)")
    s.add_argument("--listen", default="tcp/127.0.0.1:7447", help="Zenoh endpoint to listen on (default: %(default)s)")
    s.add_argument("--auth", default=None, help="YAML with user/password (or a dictionary file) that actors must present")
    s.add_argument("--tls", default=None, help="YAML with root_ca, cert, key and optional mtls: true")
    s.add_argument("--max-lag", type=int, default=None, help="override max_policy_lag")
    return ap


def load_run_config(args: argparse.Namespace):
    from learner.config import DEFAULT_CONFIG, load_config
    cfg = load_config(args.config or DEFAULT_CONFIG)
    if args.resume and args.run_id:
        used = Path(args.runs_dir) / args.run_id / "config.yaml"
        if used.is_file():
            cfg = load_config(used)  # a resumed run keeps the config it started with
    if args.max_steps is not None:
        if args.max_steps < 1:
            raise ValueError(f"--max-steps: must be >= 1, got {args.max_steps}")
        cfg = dataclasses.replace(cfg, max_steps=args.max_steps)
    if args.stop_at_steps is not None:
        if args.stop_at_steps < 1:
            raise ValueError(f"--stop-at-steps: must be >= 1, got {args.stop_at_steps}")
        cfg = dataclasses.replace(cfg, stop_at_steps=args.stop_at_steps)
    if args.seed is not None:
        cfg = dataclasses.replace(cfg, seed=args.seed)
    if args.eval_every_steps is not None:
        if args.eval_every_steps < 0:
            raise ValueError(f"--eval-every-steps: must be >= 0, got {args.eval_every_steps}")
        cfg = dataclasses.replace(cfg, evaluation=dataclasses.replace(cfg.evaluation, every_steps=args.eval_every_steps))
    if args.max_lag is not None:
        cfg = dataclasses.replace(cfg, max_policy_lag=args.max_lag)
    if args.single_stage:
        cfg = dataclasses.replace(cfg, stage=dataclasses.replace(cfg.stage, single_stage=True))
    if args.stage1_only:
        cfg = dataclasses.replace(cfg, stage=dataclasses.replace(cfg.stage, promote=False))
    from minesar.sim.env_config import env_from_arguments
    cfg = dataclasses.replace(cfg, env=env_from_arguments(args, cfg.env))
    if args.no_curiosity:
        cfg = dataclasses.replace(cfg, agents={a: dataclasses.replace(c, curiosity_enabled=False)
                                               for a, c in cfg.agents.items()})
    return cfg


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    import time
    run_id = args.run_id or time.strftime("run-%Y%m%d-%H%M%S")
    try:
        cfg = load_run_config(args)
        from minesar.wire.topics import validate_run_id
        validate_run_id(run_id)  # it names files and Zenoh keys
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    import torch
    if args.torch_threads < 1:
        print(f"error: --torch-threads must be >= 1, got {args.torch_threads}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.torch_threads)
    run_dir = os.path.join(args.runs_dir, run_id)
    if args.local and (args.workers < 1 or args.envs < args.workers):
        print(f"error: --workers must be >= 1 and --envs >= --workers (got {args.envs} envs, {args.workers} workers)",
              file=sys.stderr)
        return 2
    try:
        if args.local:
            from learner.local import LocalTrainer
            runner = LocalTrainer(cfg, run_dir, args.envs, args.workers, resume=args.resume,
                                  quiet=args.quiet, device=args.device, tensorboard=not args.no_tensorboard)
        else:
            from learner.service import LearnerService, ServiceOptions
            runner = LearnerService(cfg, run_dir, ServiceOptions(listen=args.listen, auth=args.auth, tls=args.tls,
                                                                 run_id=run_id, quiet=args.quiet,
                                                                 device=args.device,
                                                                 tensorboard=not args.no_tensorboard),
                                    resume=args.resume)
    except (FileExistsError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    runner.run(max_wall_s=args.max_minutes * 60 if args.max_minutes else None)
    print(f"run {run_id}: checkpoints in {run_dir}/checkpoints, metrics in {run_dir}/metrics.jsonl")
    return 0


if __name__ == "__main__":
    sys.exit(main())
