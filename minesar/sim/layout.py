"""Mine layouts as data: a dataclass, a YAML loader that refuses bad files, builtins,
and a seeded random generator for domain randomisation.

Frame: x along the tunnel (the UGV starts near x=0 and drives +x), y to the right,
altitude up. The main tunnel runs from x=0 to x=``tunnel_length`` (the fork centre,
the paper's x_cross); two branches leave the fork centre at +-``fork_angle_deg``
from the tunnel axis (``fork_angle_deg`` is each branch's turn, not the angle
between them). The victim lies in one branch, ``victim_distance`` metres from the
fork centre, ``target_angle_deg`` off that branch's axis towards its outer wall.
"""
from __future__ import annotations

import dataclasses
import inspect
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

# the builtin layouts: package data (pyproject.toml), so a wheel install finds them; configs/layouts in a
# checkout is a link here
LAYOUT_DIR = Path(__file__).resolve().parent / "layouts"
# original / complex: the paper's training and generalisation worlds. hard / hard-complex: the same two
# geometries with the UAV starting low, where the victim's branch cannot be told from the fork centre
# (exploration matters; minesar.sim.visibility). docs/world.md has the table of what differs and why.
BUILTIN_LAYOUTS = ("original", "complex", "hard", "hard-complex")

OBSTACLE_KINDS = ("pillar", "rock")


class LayoutError(ValueError):
    """A layout file or override is invalid; the message names the field."""


@dataclass(frozen=True)
class Obstacle:
    kind: str          # "pillar" blocks both vehicles at any altitude; "rock" blocks the UGV and a UAV below its top
    x: float
    y: float
    radius: float      # obstacles are upright cylinders
    height: float      # m; pillars reach the ceiling


@dataclass(frozen=True)
class ObstacleGenerator:
    """Seeded obstacle placement used when a layout lists none explicitly."""

    pillars: int = 4
    rocks: int = 4
    x_min: float = 6.0
    x_margin_before_fork: float = 4.0    # keep the fork entrance clear
    pillar_radius: tuple[float, float] = (0.4, 0.8)
    rock_radius: tuple[float, float] = (0.4, 0.9)
    rock_height: tuple[float, float] = (0.4, 0.9)
    min_gap: float = 2.2                 # free space kept between obstacles and to walls (UGV must pass)
    seed: int = 0
    # obstacles placed in the branches, after the tunnel's (so 0 leaves every tunnel draw as it was):
    # each in a branch drawn at random, past the fork's walls, clear of both victim places
    branch_obstacles: int = 0


@dataclass(frozen=True)
class Layout:
    name: str = "custom"
    # geometry (m, degrees)
    tunnel_length: float = 30.0          # start to fork centre (x_cross)
    tunnel_width: float = 8.0
    tunnel_height: float = 4.0           # ceiling for the UAV
    fork_angle_deg: float = 60.0         # each branch's angle from the tunnel axis
    branch_length: float = 16.0          # along the branch axis from the fork centre
    branch_width: float = 6.0
    wall_thickness: float = 0.2
    # victim
    victim_distance: float = 9.0         # from the fork centre
    target_angle_deg: float = 8.0        # off the branch axis, towards the outer wall
    victim_radius: float = 0.6
    victim_height: float = 1.0
    # obstacles: explicit list, else the generator
    obstacles: tuple[Obstacle, ...] = ()
    generator: ObstacleGenerator | None = None
    # task thresholds
    theta_1: float = 1.5                 # arrival: planar distance to the victim (both agents)
    theta_2: float = 4.0                 # UGV "near the UAV" distance for r_distance
    time_limit_s: float = 60.0
    control_hz: float = 10.0
    # start poses
    ugv_start: tuple[float, float] = (2.0, 0.0)
    uav_start: tuple[float, float, float] = (3.0, 0.0, 2.0)   # x, y, altitude
    start_jitter: float = 0.3            # uniform +- on start x/y at reset (m)
    uav_start_yaw_deg: float = 0.0       # start headings from the tunnel axis (+x), counter-clockwise
    ugv_start_yaw_deg: float = 0.0
    # sensors
    uav_forward_range: float = 10.0
    uav_down_range: float = 12.0
    down_beam_tilt_deg: float = 15.0     # below the horizontal
    ugv_lidar_range: float = 10.0
    ugv_lidar_height: float = 0.3        # the UGV's beams pass over rocks lower than this

    # ---- derived geometry -------------------------------------------------
    @property
    def x_cross(self) -> float:
        return self.tunnel_length

    @property
    def fork_center(self) -> tuple[float, float]:
        return (self.tunnel_length, 0.0)

    def branch_direction(self, branch: int) -> tuple[float, float]:
        """Unit vector of branch 0 (left, -y) or 1 (right, +y)."""
        phi = math.radians(self.fork_angle_deg) * (-1.0 if branch == 0 else 1.0)
        return (math.cos(phi), math.sin(phi))

    def victim_position(self, branch: int) -> tuple[float, float]:
        sign = -1.0 if branch == 0 else 1.0
        phi = sign * math.radians(self.fork_angle_deg + self.target_angle_deg)
        cx, cy = self.fork_center
        return (cx + self.victim_distance * math.cos(phi), cy + self.victim_distance * math.sin(phi))

    @property
    def max_steps(self) -> int:
        return int(round(self.time_limit_s * self.control_hz))

    def outline(self) -> list[tuple[float, float]]:
        """Free-space boundary polygon (closed implicitly): main tunnel walls meet each branch's
        outer wall where the lines cross; the inner walls meet at the divider apex."""
        L, W, w = self.tunnel_length, self.tunnel_width / 2.0, self.branch_width / 2.0
        p0 = math.radians(self.fork_angle_deg)
        s_a = (W - w * math.cos(p0)) / math.sin(p0)        # branch param where the outer wall meets y=+-W
        x_a = L + s_a * math.cos(p0) - w * math.sin(p0)
        apex = (L + w / math.sin(p0), 0.0)
        pts_right: list[tuple[float, float]] = []
        for sign in (-1.0, 1.0):
            d = (math.cos(p0), sign * math.sin(p0))
            # the outer normal points away from the tunnel axis (the sign of the branch's y)
            cand = (-d[1], d[0])
            n_out = cand if cand[1] * sign > 0 else (d[1], -d[0])
            n_in = (-n_out[0], -n_out[1])
            B = self.branch_length
            outer_end = (L + B * d[0] + w * n_out[0], B * d[1] + w * n_out[1])
            inner_end = (L + B * d[0] + w * n_in[0], B * d[1] + w * n_in[1])
            corner = (x_a, sign * W)
            pts_right.append((corner, outer_end, inner_end))  # type: ignore[arg-type]
        (cl, ol, il), (cr, orr, ir) = pts_right
        return [(0.0, -W), cl, ol, il, apex, ir, orr, cr, (0.0, W)]

    # ---- obstacles ----------------------------------------------------------
    def resolved_obstacles(self) -> tuple[Obstacle, ...]:
        if self.obstacles or self.generator is None:
            return self.obstacles
        return generate_obstacles(self, self.generator)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["obstacles"] = [dataclasses.asdict(o) for o in self.obstacles]
        return d


# ---------------------------------------------------------------------------
# validation
_RANGES: dict[str, tuple[float, float]] = {
    "tunnel_length": (10.0, 500.0),
    "tunnel_width": (3.0, 40.0),
    "tunnel_height": (2.0, 20.0),
    "fork_angle_deg": (20.0, 90.0),
    "branch_length": (5.0, 200.0),
    "branch_width": (2.0, 30.0),
    "wall_thickness": (0.01, 2.0),
    "victim_distance": (1.0, 200.0),
    "target_angle_deg": (-45.0, 45.0),
    "victim_radius": (0.1, 3.0),
    "victim_height": (0.1, 5.0),
    "theta_1": (0.1, 20.0),
    "theta_2": (0.1, 50.0),
    "time_limit_s": (1.0, 3600.0),
    "control_hz": (1.0, 100.0),
    "start_jitter": (0.0, 5.0),
    "uav_start_yaw_deg": (-90.0, 90.0),
    "ugv_start_yaw_deg": (-90.0, 90.0),
    "uav_forward_range": (0.5, 200.0),
    "uav_down_range": (0.5, 200.0),
    "down_beam_tilt_deg": (1.0, 89.0),
    "ugv_lidar_range": (0.5, 200.0),
    "ugv_lidar_height": (0.0, 5.0),
}


def _check_range(where: str, value: Any, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise LayoutError(f"{where}: expected a number in [{lo}, {hi}], got {value!r}")
    if not lo <= float(value) <= hi:
        raise LayoutError(f"{where}: {value} is outside the allowed range [{lo}, {hi}]")
    return float(value)


def _pair(where: str, value: Any, lo: float, hi: float) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise LayoutError(f"{where}: expected [min, max], got {value!r}")
    a, b = (_check_range(f"{where}[{i}]", v, lo, hi) for i, v in enumerate(value))
    if a > b:
        raise LayoutError(f"{where}: min {a} > max {b}")
    return (a, b)


def branch_length_needed(tunnel_width: float, branch_width: float, fork_angle_deg: float) -> float:
    """The shortest branch that still leaves the fork's walls 2 m of straight branch beyond both
    the apex between the branches and the point where a branch wall meets the tunnel wall; the
    one rule `validate` and the random generators share."""
    p0 = math.radians(fork_angle_deg)
    w = branch_width / 2.0
    apex_s = w / math.tan(p0)
    s_a = (tunnel_width / 2.0 - w * math.cos(p0)) / math.sin(p0)
    return max(apex_s, s_a) + 2.0


def inside_polygon(point: tuple[float, float], polygon: list[tuple[float, float]]) -> bool:
    """Even-odd ray casting: whether ``point`` lies inside the closed ``polygon`` (a mine's
    `Layout.outline`)."""
    x, y = point
    inside = False
    for (x0, y0), (x1, y1) in zip(polygon, polygon[1:] + polygon[:1]):
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


def validate(layout: Layout) -> Layout:
    """Check ranges and geometric consistency; raise LayoutError naming the field."""
    for name, (lo, hi) in _RANGES.items():
        _check_range(name, getattr(layout, name), lo, hi)
    w = layout.branch_width / 2.0
    need = branch_length_needed(layout.tunnel_width, layout.branch_width, layout.fork_angle_deg)
    if layout.branch_length < need:
        raise LayoutError(
            f"branch_length: {layout.branch_length} too short for this width/angle (need > {need:.2f})")
    if layout.victim_distance > layout.branch_length - layout.victim_radius - 0.5:
        raise LayoutError(f"victim_distance: {layout.victim_distance} must be < branch_length - victim_radius - 0.5")
    lateral = layout.victim_distance * math.sin(math.radians(abs(layout.target_angle_deg)))
    if lateral > w - layout.victim_radius:
        raise LayoutError(
            f"target_angle_deg: {layout.target_angle_deg} puts the victim {lateral:.2f} m off the branch axis; "
            f"the branch half-width minus victim radius is {w - layout.victim_radius:.2f}")
    outline = layout.outline()
    for i, o in enumerate(layout.obstacles):
        where = f"obstacles[{i}]"
        if o.kind not in OBSTACLE_KINDS:
            raise LayoutError(f"{where}.kind: {o.kind!r} is not one of {OBSTACLE_KINDS}")
        _check_range(f"{where}.x", o.x, 0.0, layout.tunnel_length + layout.branch_length)
        _check_range(f"{where}.y", o.y, -(layout.tunnel_width / 2 + layout.branch_length),
                     layout.tunnel_width / 2 + layout.branch_length)
        if not inside_polygon((o.x, o.y), outline):
            raise LayoutError(f"{where}: ({o.x}, {o.y}) lies outside the mine (tunnel and branches)")
        _check_range(f"{where}.radius", o.radius, 0.05, 5.0)
        _check_range(f"{where}.height", o.height, 0.05, 100.0)
    ux, uy, ua = layout.uav_start
    _check_range("uav_start[2]", ua, 0.3, layout.tunnel_height - 0.3)
    for name, (sx, sy) in (("ugv_start", layout.ugv_start), ("uav_start", (ux, uy))):
        _check_range(f"{name}[0]", sx, 0.5, layout.tunnel_length - 1.0)
        _check_range(f"{name}[1]", sy, -layout.tunnel_width / 2 + 0.5, layout.tunnel_width / 2 - 0.5)
    return layout


# ---------------------------------------------------------------------------
# loading
def _build(data: dict[str, Any], source: str) -> Layout:
    if not isinstance(data, dict):
        raise LayoutError(f"{source}: a layout must be a mapping, got {type(data).__name__}")
    fields = {f.name for f in dataclasses.fields(Layout)}
    unknown = sorted(set(data) - fields)
    if unknown:
        raise LayoutError(f"{source}: unknown field(s) {unknown}; known: {sorted(fields)}")
    kw: dict[str, Any] = dict(data)
    if "obstacles" in kw:
        obs = kw["obstacles"] or []
        if not isinstance(obs, list):
            raise LayoutError(f"{source}: obstacles must be a list")
        built = []
        ofields = {f.name for f in dataclasses.fields(Obstacle)}
        for i, o in enumerate(obs):
            if not isinstance(o, dict) or set(o) != ofields:
                raise LayoutError(f"{source}: obstacles[{i}] needs exactly the keys {sorted(ofields)}, got {o!r}")
            built.append(Obstacle(kind=str(o["kind"]), x=o["x"], y=o["y"], radius=o["radius"], height=o["height"]))
        kw["obstacles"] = tuple(built)
    if kw.get("generator") is not None:
        g = kw["generator"]
        gfields = {f.name for f in dataclasses.fields(ObstacleGenerator)}
        if not isinstance(g, dict) or set(g) - gfields:
            raise LayoutError(f"{source}: generator has unknown keys {sorted(set(g) - gfields) if isinstance(g, dict) else g!r}")
        gk = dict(g)
        for key in ("pillar_radius", "rock_radius", "rock_height"):
            if key in gk:
                gk[key] = _pair(f"generator.{key}", gk[key], 0.05, 10.0)
        for key in ("pillars", "rocks", "seed"):
            if key in gk and (not isinstance(gk[key], int) or isinstance(gk[key], bool) or gk[key] < 0):
                raise LayoutError(f"generator.{key}: expected a non-negative integer, got {gk[key]!r}")
        kw["generator"] = ObstacleGenerator(**gk)
    for key in ("ugv_start", "uav_start"):
        if key in kw:
            n = 2 if key == "ugv_start" else 3
            if not isinstance(kw[key], (list, tuple)) or len(kw[key]) != n:
                raise LayoutError(f"{key}: expected a list of {n} numbers, got {kw[key]!r}")
            kw[key] = tuple(float(v) for v in kw[key])
    if "name" in kw:
        kw["name"] = str(kw["name"])
    try:
        layout = Layout(**kw)
    except TypeError as e:  # pragma: no cover - guarded by the field check above
        raise LayoutError(f"{source}: {e}") from e
    return validate(layout)


def layout_from_dict(data: dict[str, Any], source: str = "layout") -> Layout:
    """A Layout from ``Layout.to_dict()``'s form (as a run's env travels to remote actors),
    checked like a YAML file."""
    if not isinstance(data, dict):
        raise LayoutError(f"{source}: expected a mapping, got {type(data).__name__}")
    return _build(dict(data), source)


def load_layout(spec: str | Path | Layout, **overrides: Any) -> Layout:
    """A builtin name (``BUILTIN_LAYOUTS``), a YAML path, or a Layout; overrides replace fields."""
    if isinstance(spec, Layout):
        base = spec.to_dict()
        base["obstacles"] = [dataclasses.asdict(o) for o in spec.obstacles]
        if spec.generator is not None:
            base["generator"] = dataclasses.asdict(spec.generator)
        source = spec.name
    else:
        path = LAYOUT_DIR / f"{spec}.yaml" if str(spec) in BUILTIN_LAYOUTS else Path(spec)
        if not path.is_file():
            raise LayoutError(f"layout {spec!r}: not a builtin ({', '.join(BUILTIN_LAYOUTS)}) and no such file {path}")
        try:
            base = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as e:
            raise LayoutError(f"{path}: not valid YAML: {e}") from e
        source = str(path)
        if isinstance(base, dict):
            base.setdefault("name", path.stem)
    if isinstance(base, dict):
        base.update(overrides)
    return _build(base, source)


# ---------------------------------------------------------------------------
# generation
def generate_obstacles(layout: Layout, gen: ObstacleGenerator) -> tuple[Obstacle, ...]:
    """Rejection-sample obstacles in the main tunnel so a UGV-sized gap always remains, then
    ``gen.branch_obstacles`` more in the branches (`_branch_obstacles`)."""
    rng = np.random.default_rng(gen.seed)
    half = layout.tunnel_width / 2.0
    x_hi = layout.tunnel_length - gen.x_margin_before_fork
    placed: list[Obstacle] = []
    kinds = ["pillar"] * gen.pillars + ["rock"] * gen.rocks
    rng.shuffle(kinds)
    for kind in kinds:
        for _ in range(200):
            r = float(rng.uniform(*(gen.pillar_radius if kind == "pillar" else gen.rock_radius)))
            h = layout.tunnel_height if kind == "pillar" else float(rng.uniform(*gen.rock_height))
            x = float(rng.uniform(gen.x_min, x_hi))
            # keep a gap of min_gap to at least one wall so the tunnel stays passable
            y_lim = half - r - 0.3
            if y_lim <= 0:
                break
            y = float(rng.uniform(-y_lim, y_lim))
            if half - abs(y) - r < gen.min_gap and half + abs(y) - r < gen.min_gap:
                continue
            if all(math.hypot(x - o.x, y - o.y) > r + o.radius + gen.min_gap for o in placed):
                placed.append(Obstacle(kind, round(x, 3), round(y, 3), round(r, 3), round(h, 3)))
                break
    placed += _branch_obstacles(layout, gen, rng, placed)
    return tuple(sorted(placed, key=lambda o: o.x))


def _branch_obstacles(layout: Layout, gen: ObstacleGenerator, rng: np.random.Generator,
                      placed: list[Obstacle]) -> list[Obstacle]:
    """Obstacles at the fork and in the branches, where the tunnel generator never puts one
    (it keeps the last ``x_margin_before_fork`` of the tunnel clear): a policy that only ever
    met obstacles in the straight tunnel can fly and drive the fork by position alone.
    Each is a pillar or a rock (even odds) in a random branch, from the fork centre to 1 m
    before the branch end. It keeps the tunnel rule's gap of ``min_gap`` to one branch wall and
    to every other obstacle, 0.3 m to every wall of the mine, and 1.2 m of floor round both
    victim places, so either victim can be reached (theta_1 is 1.5 m) and seen up close."""
    w = layout.branch_width / 2.0
    cx, cy = layout.fork_center
    victims = [layout.victim_position(b) for b in (0, 1)]
    outline = layout.outline()
    walls = list(zip(outline, outline[1:] + outline[:1]))
    out: list[Obstacle] = []
    for _ in range(gen.branch_obstacles):
        kind = "pillar" if rng.random() < 0.5 else "rock"
        for _ in range(200):
            r = float(rng.uniform(*(gen.pillar_radius if kind == "pillar" else gen.rock_radius)))
            h = layout.tunnel_height if kind == "pillar" else float(rng.uniform(*gen.rock_height))
            dx, dy = layout.branch_direction(int(rng.integers(2)))
            t_lim = w - r - 0.3
            if t_lim <= 0:
                break
            s = float(rng.uniform(0.0, layout.branch_length - 1.0 - r))
            t = float(rng.uniform(-t_lim, t_lim))
            if w - abs(t) - r < gen.min_gap and w + abs(t) - r < gen.min_gap:
                continue
            x, y = cx + s * dx - t * dy, cy + s * dy + t * dx
            if not inside_polygon((x, y), outline) or min(_segment_distance((x, y), *ab) for ab in walls) < r + 0.3:
                continue
            if any(math.hypot(x - vx, y - vy) < r + layout.victim_radius + 1.2 for vx, vy in victims):
                continue
            if all(math.hypot(x - o.x, y - o.y) > r + o.radius + gen.min_gap for o in placed + out):
                out.append(Obstacle(kind, round(x, 3), round(y, 3), round(r, 3), round(h, 3)))
                break
    return out


def _segment_distance(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    """Distance from point ``p`` to the segment ``a``-``b``."""
    (px, py), (ax, ay), (bx, by) = p, a, b
    vx, vy = bx - ax, by - ay
    u = max(0.0, min(1.0, ((px - ax) * vx + (py - ay) * vy) / (vx * vx + vy * vy or 1.0)))
    return math.hypot(px - ax - u * vx, py - ay - u * vy)


def random_layout(seed: int, base: Layout | None = None, *, width: tuple[float, float] = (7.0, 15.0),
                  fork_angle: tuple[float, float] = (35.0, 70.0), target_angle: tuple[float, float] = (0.0, 12.0),
                  victim_distance: tuple[float, float] = (5.5, 9.0),
                  pillars: tuple[int, int] = (2, 6), rocks: tuple[int, int] = (2, 6)) -> Layout:
    """A seeded random layout for domain randomisation (the paper's future work)."""
    rng = np.random.default_rng(seed)
    base = base or load_layout("original")
    w = float(rng.uniform(*width))
    fa = float(rng.uniform(*fork_angle))
    need = branch_length_needed(w, base.branch_width, fa)
    gen = ObstacleGenerator(pillars=int(rng.integers(pillars[0], pillars[1] + 1)),
                            rocks=int(rng.integers(rocks[0], rocks[1] + 1)), seed=int(rng.integers(2**31)))
    vd = float(rng.uniform(*victim_distance))
    lay = dataclasses.replace(base, name=f"random-{seed}", tunnel_width=w, fork_angle_deg=fa, victim_distance=vd,
                              branch_length=max(base.branch_length, need + vd),
                              target_angle_deg=float(rng.uniform(*target_angle)), obstacles=(), generator=gen)
    lay = dataclasses.replace(lay, obstacles=generate_obstacles(lay, gen))
    return validate(lay)


def random_mine(seed: int, base: Layout | None = None, *, length: tuple[float, float] = (22.0, 40.0),
                width: tuple[float, float] = (7.0, 15.0), height: tuple[float, float] = (3.2, 5.0),
                fork_angle: tuple[float, float] = (35.0, 70.0), target_angle: tuple[float, float] = (0.0, 12.0),
                branch_width: tuple[float, float] = (4.5, 8.0), branch_extra: tuple[float, float] = (2.0, 10.0),
                victim_distance: tuple[float, float] = (5.5, 9.0), pillars: tuple[int, int] = (2, 6),
                rocks: tuple[int, int] = (2, 6),
                uav_start_box: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = (
                    (2.0, 5.0), (-2.0, 2.0), (1.6, 2.4)),
                ugv_start_box: tuple[tuple[float, float], tuple[float, float]] = ((1.0, 3.0), (-2.0, 2.0))) -> Layout:
    """Domain randomisation over every geometric field a mine varies (issue 10, item 4): tunnel
    length, width and height, fork and target angles, branch width and length (``branch_extra``
    beyond what the geometry needs), victim distance, obstacle counts and kinds, both start poses
    (the UAV's altitude too). Wider than `random_layout` (which keeps length, height, branch width
    and starts). A draw that breaks the layout's own consistency rules is redrawn."""
    rng = np.random.default_rng(seed)
    base = base or load_layout("original")
    last: Exception | None = None
    for _ in range(50):
        w, bw = float(rng.uniform(*width)), float(rng.uniform(*branch_width))
        fa, ta = float(rng.uniform(*fork_angle)), float(rng.uniform(*target_angle))
        need = branch_length_needed(w, bw, fa)
        vd = float(rng.uniform(*victim_distance))
        gen = ObstacleGenerator(pillars=int(rng.integers(pillars[0], pillars[1] + 1)),
                                rocks=int(rng.integers(rocks[0], rocks[1] + 1)), seed=int(rng.integers(2**31)))
        half = w / 2.0
        (ux0, ux1), (uy0, uy1), (ua0, ua1) = uav_start_box
        (gx0, gx1), (gy0, gy1) = ugv_start_box
        h = float(rng.uniform(*height))
        clamp = lambda v, m: max(-(half - m), min(half - m, v))  # noqa: E731
        try:
            lay = dataclasses.replace(
                base, name=f"mine-{seed}", tunnel_length=float(rng.uniform(*length)), tunnel_width=w,
                tunnel_height=h, fork_angle_deg=fa, target_angle_deg=ta, branch_width=bw,
                branch_length=need + vd + float(rng.uniform(*branch_extra)), victim_distance=vd, obstacles=(),
                generator=gen,
                uav_start=(float(rng.uniform(ux0, ux1)), clamp(float(rng.uniform(uy0, uy1)), 1.0),
                           min(float(rng.uniform(ua0, ua1)), h - 0.8)),
                ugv_start=(float(rng.uniform(gx0, gx1)), clamp(float(rng.uniform(gy0, gy1)), 1.0)))
            lay = dataclasses.replace(lay, obstacles=generate_obstacles(lay, gen))
            return validate(lay)
        except ValueError as e:  # LayoutError is a ValueError
            last = e
    raise LayoutError(f"random_mine({seed}): no consistent layout in 50 draws (last: {last})")


# random_mine's ranges (its keyword defaults), by name
MINE_RANGES: dict[str, tuple] = {n: prm.default for n, prm in inspect.signature(random_mine).parameters.items()
                                 if isinstance(prm.default, tuple)}


def jitter_layout(seed: int, base: Layout | None = None, *, pillars: tuple[int, int] = (2, 6),
                  rocks: tuple[int, int] = (2, 6), victim_distance_jitter: float = 1.5,
                  uav_start_box: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = (
                      (2.0, 5.0), (-2.0, 2.0), (1.6, 2.4)),
                  ugv_start_box: tuple[tuple[float, float], tuple[float, float]] = ((1.0, 3.0), (-2.0, 2.0)),
                  start_yaw_deg: float = 0.0, branch_obstacles: tuple[int, int] = (0, 0)) -> Layout:
    """The paper's protocol ("environmental randomness during the training process", tested on a
    geometry never trained on): the base geometry stays (tunnel length, width, height, fork and
    target angles, branches), while obstacles (count, kind, position, size, rock height), the
    victim's distance down its branch and both start poses (the UAV's altitude too) are redrawn.
    Start boxes lie before the generator's ``x_min`` (6 m), so no start is inside an obstacle.
    ``start_yaw_deg`` > 0 also redraws both start headings in +-that many degrees (a start pose
    the protocol allows; drawn after everything else, so 0 leaves every other draw as it was).
    ``branch_obstacles`` (low, high) > 0 also puts that many obstacles in the branches
    (`_branch_obstacles`; its count drawn last of all, its places after the tunnel's)."""
    if victim_distance_jitter < 0:
        raise ValueError(f"victim_distance_jitter: must be >= 0, got {victim_distance_jitter}")
    if not 0 <= start_yaw_deg <= 90:
        raise ValueError(f"start_yaw_deg: must be in [0, 90], got {start_yaw_deg}")
    for what, (lo, hi) in (("pillars", pillars), ("rocks", rocks), ("branch_obstacles", branch_obstacles)):
        if not 0 <= lo <= hi:
            raise ValueError(f"{what}: need 0 <= low <= high, got ({lo}, {hi})")
    rng = np.random.default_rng(seed)
    base = base or load_layout("original")
    gen = ObstacleGenerator(pillars=int(rng.integers(pillars[0], pillars[1] + 1)),
                            rocks=int(rng.integers(rocks[0], rocks[1] + 1)), seed=int(rng.integers(2**31)))
    half = base.tunnel_width / 2.0
    (ux0, ux1), (uy0, uy1), (ua0, ua1) = uav_start_box
    (gx0, gx1), (gy0, gy1) = ugv_start_box
    clamp = lambda v, m: max(-(half - m), min(half - m, v))  # noqa: E731
    vd = base.victim_distance + float(rng.uniform(-victim_distance_jitter, victim_distance_jitter))
    vd = max(base.branch_width / 2.0 + base.victim_radius, min(base.branch_length - 2.0, vd))
    lay = dataclasses.replace(
        base, name=f"{base.name}-jitter-{seed}", victim_distance=vd, obstacles=(), generator=gen,
        uav_start=(float(rng.uniform(ux0, ux1)), clamp(float(rng.uniform(uy0, uy1)), 1.0), float(rng.uniform(ua0, ua1))),
        ugv_start=(float(rng.uniform(gx0, gx1)), clamp(float(rng.uniform(gy0, gy1)), 1.0)))
    if start_yaw_deg > 0:
        lay = dataclasses.replace(lay, uav_start_yaw_deg=float(rng.uniform(-start_yaw_deg, start_yaw_deg)),
                                  ugv_start_yaw_deg=float(rng.uniform(-start_yaw_deg, start_yaw_deg)))
    if branch_obstacles[1] > 0:
        gen = dataclasses.replace(gen, branch_obstacles=int(rng.integers(branch_obstacles[0], branch_obstacles[1] + 1)))
        lay = dataclasses.replace(lay, generator=gen)
    lay = dataclasses.replace(lay, obstacles=generate_obstacles(lay, gen))
    return validate(lay)



def as_tuples(v: Any) -> Any:
    """Lists (YAML, JSON, msgpack) back to the tuples the generators take, recursively."""
    return tuple(as_tuples(x) for x in v) if isinstance(v, (list, tuple)) else v


def range_overrides(name: str, ranges: dict[str, Any], known: dict[str, Any]) -> dict[str, Any]:
    """``ranges`` checked against a generator's ``known`` keyword ranges and made tuples;
    ValueError naming ``name`` and the unknown keys otherwise."""
    unknown = set(ranges) - set(known)
    if unknown:
        raise ValueError(f"{name}: unknown ranges {sorted(unknown)}; known {sorted(known)}")
    return {k: as_tuples(v) for k, v in ranges.items()}


# random_layout's keyword ranges and their defaults
LAYOUT_RANGES: dict[str, Any] = {n: prm.default for n, prm in inspect.signature(random_layout).parameters.items()
                                 if prm.kind is inspect.Parameter.KEYWORD_ONLY}

# jitter_layout's keyword ranges and their defaults (the paper protocol's ranges as first shipped)
JITTER_RANGES: dict[str, Any] = {n: prm.default for n, prm in inspect.signature(jitter_layout).parameters.items()
                                 if prm.kind is inspect.Parameter.KEYWORD_ONLY}