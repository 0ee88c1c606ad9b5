"""Draw a layout (and optionally one scripted episode) to a PNG.

    python -m minesar.render --layout complex --out layout.png
    python -m minesar.render --layout original --episode --seed 3 --out ep.png
"""
from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m minesar.render", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--layout", default="original", help="builtin name (original, complex, hard, hard-complex) or a YAML file")
    ap.add_argument("--out", default="layout.png", help="PNG file to write")
    ap.add_argument("--episode", action="store_true",
                    help="run one episode of the scripted UAV/UGV pair and draw its trajectories")
    ap.add_argument("--checkpoint", default=None, help="draw an episode of trained policies instead (a checkpoint or policy dir)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--branch", type=int, choices=(0, 1), default=None, help="force the victim's branch")
    args = ap.parse_args(argv)
    from minesar.sim import LayoutError, load_layout, make_env
    from minesar.sim.drawing import save_png
    try:
        layout = load_layout(args.layout)
    except LayoutError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not args.episode and args.checkpoint is None:
        save_png(args.out, layout, title=f"layout {layout.name}")
        print(f"wrote {args.out}")
        return 0
    env = make_env(layout, stage=2)
    opts = {"victim_branch": args.branch} if args.branch is not None else None
    if args.checkpoint is not None:
        from minesar.eval import run_policy_episode, load_agents
        try:
            policies, stage = load_agents(args.checkpoint)
        except (FileNotFoundError, ValueError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        env = make_env(layout, stage=stage)
        res = run_policy_episode(env, policies, seed=args.seed, options=opts)
    else:
        from minesar.sim.pilots import run_scripted_episode
        res = run_scripted_episode(env, seed=args.seed, options=opts)
    title = f"{layout.name} seed {args.seed}: {'success' if res['success'] else 'failure'} in {env.t * env.dt:.1f}s"
    save_png(args.out, layout, env.trajectory, env.victim_branch, title, env.world.obstacles)
    print(f"wrote {args.out} ({title})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
