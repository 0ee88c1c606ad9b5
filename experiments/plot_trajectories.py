"""The paper's Fig. 6: trajectories of a trained UAV + UGV pair, on `original` and `complex`,
plus an animated GIF of one episode.

    .venv/bin/python -m experiments.plot_trajectories --checkpoint models/mine-v1
    .venv/bin/python -m experiments.plot_trajectories --checkpoint runs/t3-icm-original-s0 \\
        --layouts original,complex --seed 0 --out docs/results/table3/fig6_trajectories.png --gif docs/results/table3/fig6_episode.gif

One panel per (layout, victim branch): the pair's deterministic episode with the victim forced
into the left and then the right branch (episode seed ``--seed``, like ``python -m minesar.render
--checkpoint``), so the figure shows the UAV choosing the branch from what its down beams see
and the UGV following it there. Drawn with ``minesar.sim.drawing`` (the same walls, obstacles,
victim places and trajectory style as the layout PNGs); policies from ``minesar.eval.load_agents``
(a run folder, a checkpoint, or a policy folder such as ``models/mine-v1``).

``--gif``: one episode (the first layout, victim branch ``--gif-branch``) animated with
matplotlib's ``PillowWriter``; pillow is needed for that (it comes with matplotlib >= 3.3; if it
is missing the PNG is still written and the script says so).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


ROOT = Path(__file__).resolve().parents[1]


def run_episode(policies: dict, stage: int, layout: str, seed: int, branch: int,
                checkpoint: str | Path | None = None) -> dict[str, Any]:
    """One deterministic episode; returns the env's trajectories, its layout/obstacles and the
    outcome. ``checkpoint``: the policies' source, whose run says what its UAV observes (frames)."""
    from minesar.eval import observed_as_trained, run_policy_episode
    from minesar.sim.env_config import EnvConfig
    env_cfg = EnvConfig(layout=layout)
    if checkpoint is not None:
        env_cfg = observed_as_trained(env_cfg, checkpoint)
    env = env_cfg.make_env(stage=stage)
    res = run_policy_episode(env, policies, seed=seed, options={"victim_branch": branch})
    return {"trajectory": {a: list(t) for a, t in env.trajectory.items() if t}, "layout": env.layout,
            "obstacles": env.world.obstacles, "branch": env.victim_branch, "success": res["success"],
            "outcome": env.outcome, "time_s": env.t * env.dt, "stage": stage}


def _title(ep: dict[str, Any]) -> str:
    side = "left" if ep["branch"] == 0 else "right"
    oc = ep["outcome"]
    if ep["success"]:
        what = "task success" if ep["stage"] == 2 else "UAV arrived"
    else:
        why = [f"{a.upper()} {k}" for a in ("uav", "ugv") for k in ("collided", "timeout") if oc[a][k]]
        what = "failure" + (f" ({', '.join(why)})" if why else "")
    return f"{ep['layout'].name}, victim {side}: {what} at {ep['time_s']:.1f} s"


def figure(episodes: list[dict[str, Any]], out: Path, label: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from minesar.sim.drawing import draw_layout, draw_trajectories
    layouts = list(dict.fromkeys(ep["layout"].name for ep in episodes))
    fig, axes = plt.subplots(len(layouts), 2, figsize=(13, 4.6 * len(layouts)), squeeze=False)
    for ep in episodes:
        ax = axes[layouts.index(ep["layout"].name)][ep["branch"]]
        draw_layout(ax, ep["layout"], ep["branch"], ep["obstacles"])
        draw_trajectories(ax, ep["trajectory"])
        ax.set_title(_title(ep), fontsize=10)
    fig.suptitle(f"Fig. 6: trajectories of the trained UAV and UGV ({label})", fontsize=11)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(f"wrote {out}")


def animate(ep: dict[str, Any], out: Path, every: int = 3, fps: int = 15) -> bool:
    """An animated GIF of one episode; False (with a message) when pillow is missing."""
    try:
        import PIL  # noqa: F401
    except ImportError:
        print(f"no GIF: pillow is not installed (pip install pillow); {out} not written", file=sys.stderr)
        return False
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter
    from minesar.sim.drawing import draw_layout
    traj = ep["trajectory"]
    n = max(len(t) for t in traj.values())
    frames = list(range(0, n, every)) + [n - 1]
    fig, ax = plt.subplots(figsize=(8, 4.2))
    draw_layout(ax, ep["layout"], ep["branch"], ep["obstacles"])
    style = {"uav": ("tab:blue", "UAV"), "ugv": ("tab:green", "UGV")}
    lines = {a: ax.plot([], [], color=style[a][0], linewidth=1.5, label=style[a][1])[0] for a in traj}
    dots = {a: ax.plot([], [], "o", color=style[a][0], markersize=6)[0] for a in traj}
    ax.legend(loc="upper left", fontsize=8)
    title = ax.set_title("")
    dt = ep["time_s"] / max(1, n - 1)

    def update(k: int):
        for a, t in traj.items():
            part = t[: min(k, len(t) - 1) + 1]
            lines[a].set_data([p[0] for p in part], [p[1] for p in part])
            dots[a].set_data([part[-1][0]], [part[-1][1]])
        title.set_text(f"{ep['layout'].name}: t = {k * dt:.1f} s" + (f"  ({_title(ep).split(': ', 1)[1]})"
                                                                      if k == n - 1 else ""))
        return [*lines.values(), *dots.values(), title]

    anim = FuncAnimation(fig, update, frames=frames, blit=False)
    anim.save(str(out), writer=PillowWriter(fps=fps), dpi=70)
    plt.close(fig)
    print(f"wrote {out} ({len(frames)} frames)")
    return True


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True, help="run folder, learner checkpoint, or policy folder (models/NAME)")
    ap.add_argument("--layouts", default="original,complex", help="comma list (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="episode seed (start jitter) (default: %(default)s)")
    ap.add_argument("--stage", type=int, choices=(1, 2), default=None, help="default: the policies' stage")
    ap.add_argument("--out", default="docs/results/table3/fig6_trajectories.png")
    ap.add_argument("--gif", default="docs/results/table3/fig6_episode.gif", help="animated episode ('' for none)")
    ap.add_argument("--gif-branch", type=int, choices=(0, 1), default=1)
    ap.add_argument("--gif-every", type=int, default=3, help="one frame per this many control steps")
    ap.add_argument("--label", default=None, help="what the policies are, for the title (default: the path)")
    args = ap.parse_args(argv)
    from minesar.eval import load_agents
    from minesar.sim.layout import LayoutError, load_layout
    layouts = [s.strip() for s in args.layouts.split(",") if s.strip()]
    try:
        for lay in layouts:
            load_layout(lay)
        policies, trained = load_agents(args.checkpoint)
    except (LayoutError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    stage = args.stage or trained
    if stage == 2 and "ugv" not in policies:
        print(f"error: {args.checkpoint}: no UGV policy for a stage-2 episode (use --stage 1)", file=sys.stderr)
        return 2
    if args.gif_every < 1:
        print("error: --gif-every must be >= 1", file=sys.stderr)
        return 2
    episodes = [run_episode(policies, stage, lay, args.seed, b, args.checkpoint) for lay in layouts for b in (0, 1)]
    for ep in episodes:
        print(_title(ep))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    figure(episodes, Path(args.out), args.label or args.checkpoint)
    if args.gif:
        ep = next(e for e in episodes if e["layout"].name == episodes[0]["layout"].name and e["branch"] == args.gif_branch)
        animate(ep, Path(args.gif), every=args.gif_every)
    return 0


if __name__ == "__main__":
    sys.exit(main())
