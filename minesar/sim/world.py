"""The pymunk world of one mine: static walls, pillars, rocks and the victim, plus the
queries every sensor and collision check is built from.

2.5-D: pymunk holds the plane; heights live in the shapes' metadata. Pillars and walls
are taller than the tunnel, rocks are low, the victim is a short cylinder. All
contacts and beams are pymunk queries (segment queries, swept with a radius for the
vehicles' bodies), never hand-written geometry against the map.

Speed (``fast=True``, the default): the "first hit" queries call Chipmunk's
``cpSpaceSegmentQueryFirst`` through pymunk's own cffi binding with a preallocated
result struct and prebuilt filters. pymunk's wrapper allocates the struct, looks the
shape object up and builds a ``SegmentQueryInfo`` with two ``Vec2d`` per call, about
as much time again as the query; the sensors only need the hit fraction. Where every
rock would block anyway (the body or beam is below the lowest rock top) walls, pillars
and rocks are asked in one query instead of two: the first hit of the union is the
nearer of the two first hits, so the answer is the same. ``fast=False`` keeps pymunk's
public API and the separate queries (the reference the tests compare against).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import pymunk
from pymunk._chipmunk import ffi as _ffi
from pymunk._chipmunk import lib as _lib

from minesar.sim.layout import Layout, Obstacle, inside_polygon

CAT_WALL = 0b0001
CAT_PILLAR = 0b0010
CAT_ROCK = 0b0100
CAT_VICTIM = 0b1000
ALL_SOLID = CAT_WALL | CAT_PILLAR | CAT_ROCK

TALL = 1e6  # height of walls and pillars: they block at any altitude


def _filter(mask: int) -> pymunk.ShapeFilter:
    return pymunk.ShapeFilter(categories=0b1, mask=mask)


@dataclass
class WorldCounters:
    """How many pymunk queries the world made: the benchmark's floor replays as many."""

    segment_queries: int = 0


def _c_filter(f: pymunk.ShapeFilter):
    """The filter as a Chipmunk struct, built once (cffi converts a tuple on every call)."""
    return _ffi.new("cpShapeFilter *", (f.group, f.categories, f.mask))[0]


class MineWorld:
    def __init__(self, layout: Layout, fast: bool = True) -> None:
        self.layout = layout
        self.fast = fast
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.heights: dict[pymunk.Shape, float] = {}
        self.counters = WorldCounters()
        body = self.space.static_body
        pts = self.outline = layout.outline()
        r = layout.wall_thickness / 2.0
        self.walls: list[pymunk.Segment] = []
        for a, b in zip(pts, pts[1:] + pts[:1]):
            seg = pymunk.Segment(body, a, b, r)
            seg.filter = pymunk.ShapeFilter(categories=CAT_WALL)
            self.walls.append(seg)
            self.heights[seg] = TALL
        self.space.add(*self.walls)
        self.obstacles: tuple[Obstacle, ...] = layout.resolved_obstacles()
        self.rock_shapes: list[pymunk.Circle] = []
        for o in self.obstacles:
            c = pymunk.Circle(body, o.radius, (o.x, o.y))
            c.filter = pymunk.ShapeFilter(categories=CAT_PILLAR if o.kind == "pillar" else CAT_ROCK)
            self.heights[c] = TALL if o.kind == "pillar" else o.height
            if o.kind == "rock":
                self.rock_shapes.append(c)
            self.space.add(c)
        self.max_rock_height = max((o.height for o in self.obstacles if o.kind == "rock"), default=0.0)
        self.min_rock_height = min((o.height for o in self.obstacles if o.kind == "rock"), default=TALL)
        self.victim_shape = pymunk.Circle(body, layout.victim_radius, (0.0, 0.0))
        self.victim_shape.filter = pymunk.ShapeFilter(categories=CAT_VICTIM)
        self.victim_shape.sensor = True
        self.space.add(self.victim_shape)
        self.victim_xy = (0.0, 0.0)
        self._f_tall = _filter(CAT_WALL | CAT_PILLAR)
        self._f_rock = _filter(CAT_ROCK)
        self._f_solid = _filter(ALL_SOLID)
        self._f_victim = _filter(CAT_VICTIM)
        self._f_tall_rock = _filter(CAT_WALL | CAT_PILLAR | CAT_ROCK)
        self._cspace = self.space._space
        self._cinfo = _ffi.new("cpSegmentQueryInfo *")
        self._c = {name: _c_filter(getattr(self, name)) for name in ("_f_tall", "_f_rock", "_f_victim", "_f_tall_rock")}
        self._tilt_cached, self._tan_t, self._cos_t = float("nan"), 0.0, 1.0
        self.space.step(1e-3)  # index the static shapes once

    def _first(self, start: tuple[float, float], end: tuple[float, float], radius: float, name: str) -> float | None:
        """Fraction along start->end of the first shape that passes filter ``name``, None if none."""
        if self.fast:
            info = self._cinfo
            if _lib.cpSpaceSegmentQueryFirst(self._cspace, start, end, radius, self._c[name], info) == _ffi.NULL:
                return None
            return info.alpha
        hit = self.space.segment_query_first(start, end, radius, getattr(self, name))
        return hit.alpha if hit is not None else None

    def _first_alpha(self, start: tuple[float, float], end: tuple[float, float], radius: float, name: str) -> float:
        """As ``_first`` with 1.0 for no hit (what a beam reports)."""
        a = self._first(start, end, radius, name)
        return 1.0 if a is None else a

    # ------------------------------------------------------------------
    def place_victim(self, branch: int) -> tuple[float, float]:
        x, y = self.layout.victim_position(branch)
        body = self.space.static_body
        self.space.remove(self.victim_shape)
        self.victim_shape = pymunk.Circle(body, self.layout.victim_radius, (x, y))
        self.victim_shape.filter = pymunk.ShapeFilter(categories=CAT_VICTIM)
        self.victim_shape.sensor = True
        self.space.add(self.victim_shape)
        self.space.reindex_static()
        self.victim_xy = (x, y)
        return self.victim_xy

    # ------------------------------------------------------------------
    def first_hit(self, start: tuple[float, float], end: tuple[float, float], min_height: float) -> float:
        """Fraction along start->end of the first solid that rises above ``min_height``
        (1.0 when nothing is hit). Rocks lower than ``min_height`` are passed over."""
        c = self.counters
        c.segment_queries += 1
        if not self.rock_shapes or min_height >= self.max_rock_height:
            return self._first_alpha(start, end, 0.0, "_f_tall")
        if min_height < self.min_rock_height:
            if self.fast:  # every rock blocks: one query over the union
                return self._first_alpha(start, end, 0.0, "_f_tall_rock")
            alpha = self._first_alpha(start, end, 0.0, "_f_tall")
            c.segment_queries += 1
            return min(alpha, self._first_alpha(start, end, 0.0, "_f_rock"))
        alpha = self._first_alpha(start, end, 0.0, "_f_tall")
        c.segment_queries += 1
        for rh in self.space.segment_query(start, end, 0.0, self._f_rock):
            if rh.alpha < alpha and self.heights[rh.shape] > min_height:
                alpha = rh.alpha
        return alpha

    def lidar(self, x: float, y: float, heading: float, angles_rad: tuple[float, ...], max_range: float,
              height: float, out: list[float] | None = None) -> list[float]:
        """Horizontal beams at ``height``: normalised distance per beam (1.0 = nothing within range)."""
        res = out if out is not None else []
        res.clear()
        if self.fast:
            # one query per beam (no rocks in the way, or all of them block): the loop calls
            # Chipmunk directly; the rock-height case goes through first_hit
            if not self.rock_shapes or height >= self.max_rock_height:
                cf = self._c["_f_tall"]
            elif height < self.min_rock_height:
                cf = self._c["_f_tall_rock"]
            else:
                cf = None
            if cf is not None:
                q, sp, info, null = _lib.cpSpaceSegmentQueryFirst, self._cspace, self._cinfo, _ffi.NULL
                cos, sin = math.cos, math.sin
                for a in angles_rad:
                    t = heading + a
                    if q(sp, (x, y), (x + max_range * cos(t), y + max_range * sin(t)), 0.0, cf, info) == null:
                        res.append(1.0)
                    else:
                        res.append(info.alpha)
                self.counters.segment_queries += len(angles_rad)
                return res
        for a in angles_rad:
            t = heading + a
            res.append(self.first_hit((x, y), (x + max_range * math.cos(t), y + max_range * math.sin(t)), height))
        return res

    def down_beam(self, x: float, y: float, altitude: float, azimuth: float, tilt: float,
                  max_range: float) -> tuple[float, bool]:
        """One beam tilted ``tilt`` rad below the horizontal from altitude ``altitude``.
        Returns (3-D distance / max_range clipped to 1, hit the victim?)."""
        if tilt != self._tilt_cached:  # the tilt is a layout constant: its trigonometry once
            self._tilt_cached, self._tan_t, self._cos_t = tilt, math.tan(tilt), math.cos(tilt)
        tan_t, cos_t = self._tan_t, self._cos_t
        planar_max = max_range * cos_t
        ground = altitude / tan_t if altitude > 0 else 0.0
        s_end = min(planar_max, ground)
        if s_end <= 1e-9:
            return (0.0, False)
        ex, ey = x + s_end * math.cos(azimuth), y + s_end * math.sin(azimuth)
        # walls/pillars (and rocks) block when the beam is below their top at the entry point
        s_hit = s_end
        self.counters.segment_queries += 1
        alpha = self._first((x, y), (ex, ey), 0.0, "_f_tall")
        if alpha is not None:
            s_hit = alpha * s_end
        s_low = max(0.0, (altitude - self.max_rock_height) / tan_t)  # beyond here the beam is below a rock top
        if self.rock_shapes and s_low < s_hit:
            self.counters.segment_queries += 1
            ca, sa = math.cos(azimuth), math.sin(azimuth)
            for rh in self.space.segment_query((x, y), (ex, ey), 0.0, self._f_rock):
                s, h = rh.alpha * s_end, self.heights[rh.shape]
                if s >= s_hit:
                    continue
                if altitude - s * tan_t <= h:      # enters through the side
                    s_hit = s
                    continue
                s_top = (altitude - h) / tan_t      # else it may come down onto the top
                cx, cy = rh.shape.offset
                r = rh.shape.radius
                if s_top < s_hit and (x + s_top * ca - cx) ** 2 + (y + s_top * sa - cy) ** 2 <= r * r:
                    s_hit = s_top
        victim = False
        vx, vy = self.victim_xy
        # the victim is out of this beam's reach: skip the query (its answer would be "no hit")
        if (vx - x) ** 2 + (vy - y) ** 2 > (s_end + self.layout.victim_radius) ** 2:
            return (min(s_hit / cos_t / max_range, 1.0), False)
        self.counters.segment_queries += 1
        va = self._first((x, y), (ex, ey), 0.0, "_f_victim")
        if va is not None:
            s_in = va * s_end
            hv = self.layout.victim_height
            s_v = s_in if altitude - s_in * tan_t <= hv else (altitude - hv) / tan_t
            px, py = x + s_v * math.cos(azimuth), y + s_v * math.sin(azimuth)
            inside = (px - vx) ** 2 + (py - vy) ** 2 <= self.layout.victim_radius ** 2 + 1e-9
            if (s_v == s_in or inside) and s_v < s_hit:
                s_hit, victim = s_v, True
        dist3 = s_hit / cos_t
        return (min(dist3 / max_range, 1.0), victim)

    def body_collides(self, a: tuple[float, float], b: tuple[float, float], radius: float,
                      altitude: float) -> bool:
        """Does a body of ``radius`` moving a->b touch a solid taller than ``altitude``?
        A swept segment query: no tunnelling through thin walls at any speed."""
        c = self.counters
        c.segment_queries += 1
        rocks = bool(self.rock_shapes) and altitude < self.max_rock_height
        if rocks and self.fast and altitude < self.min_rock_height:  # every rock blocks: one query
            return self._first(a, b, radius, "_f_tall_rock") is not None
        if self._first(a, b, radius, "_f_tall") is not None:
            return True
        if rocks:
            c.segment_queries += 1
            for rh in self.space.segment_query(a, b, radius, self._f_rock):
                if self.heights[rh.shape] > altitude:
                    return True
        return False

    def inside(self, x: float, y: float) -> bool:
        """Point in the free-space outline (used to validate start poses and by tests)."""
        return inside_polygon((x, y), self.outline)
