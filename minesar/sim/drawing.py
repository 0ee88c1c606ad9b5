"""Top-down drawings of a mine: walls, obstacles, both possible victim places, trajectories.

matplotlib with the Agg backend (no screen needed); imported only when drawing. It takes
layouts and trajectories, not the env, so it depends on nothing the env depends on it for
(``MineEnv.render`` calls ``render_rgb``; the ``python -m minesar.render`` CLI calls ``save_png``).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from minesar.sim.layout import Layout


def _figure(layout: "Layout", dpi: int = 100, width_in: float = 8.0):
    import matplotlib
    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    pts = layout.outline()
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    aspect = (max(ys) - min(ys) + 2) / (max(xs) - min(xs) + 2)
    fig = Figure(figsize=(width_in, max(2.5, width_in * aspect)), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    return fig, ax


def draw_layout(ax, layout: "Layout", victim_branch: int | None = None, obstacles=None) -> None:
    from matplotlib.patches import Circle, Polygon
    pts = layout.outline()
    ax.add_patch(Polygon(pts, closed=True, facecolor="#f4efe6", edgecolor="black", linewidth=2.0))
    for o in (obstacles if obstacles is not None else layout.resolved_obstacles()):
        color = "#555555" if o.kind == "pillar" else "#b08d57"
        ax.add_patch(Circle((o.x, o.y), o.radius, facecolor=color, edgecolor="black", linewidth=0.5))
    for b in (0, 1):
        vx, vy = layout.victim_position(b)
        active = victim_branch is None or victim_branch == b
        ax.add_patch(Circle((vx, vy), layout.victim_radius, facecolor="red" if active else "none",
                            edgecolor="red", linestyle="-" if active else "--", linewidth=1.0,
                            alpha=0.9 if active else 0.6))
    ax.axvline(layout.x_cross, color="grey", linestyle=":", linewidth=0.8)
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    ax.set_xlim(min(xs) - 1, max(xs) + 1)
    ax.set_ylim(max(ys) + 1, min(ys) - 1)  # y points right of the direction of travel: draw it downwards
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def draw_trajectories(ax, trajectories: dict[str, Sequence[Sequence[float]]]) -> None:
    style = {"uav": dict(color="tab:blue", label="UAV"), "ugv": dict(color="tab:green", label="UGV")}
    for agent, traj in trajectories.items():
        if len(traj) < 1:
            continue
        arr = np.asarray(traj, dtype=float)
        ax.plot(arr[:, 0], arr[:, 1], linewidth=1.5, **style.get(agent, {}))
        ax.plot(arr[-1, 0], arr[-1, 1], "o", color=style.get(agent, {}).get("color", "k"), markersize=5)
    ax.legend(loc="upper left", fontsize=8)


def render_rgb(layout: "Layout", victim_branch: int | None, obstacles, trajectories: dict, title: str = "",
               dpi: int = 60) -> np.ndarray:
    """One RGB frame (H, W, 3) of the layout with the trajectories so far."""
    fig, ax = _figure(layout, dpi=dpi)
    draw_layout(ax, layout, victim_branch, obstacles)
    draw_trajectories(ax, trajectories)
    ax.set_title(title)
    fig.canvas.draw()
    buf = np.asarray(fig.canvas.buffer_rgba())
    return np.ascontiguousarray(buf[..., :3])


def save_png(path: str, layout: "Layout", trajectories: dict | None = None, victim_branch: int | None = None,
             title: str | None = None, obstacles=None) -> None:
    fig, ax = _figure(layout, dpi=120)
    draw_layout(ax, layout, victim_branch, obstacles)
    if trajectories:
        draw_trajectories(ax, trajectories)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path)
