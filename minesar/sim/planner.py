"""Grid A* on a layout's known geometry: the classical baseline's path planner.

The occupancy grid is built from pymunk point queries against the world (so it sees
exactly the shapes the physics sees), inflated by the vehicle's clearance.
"""
from __future__ import annotations

import heapq
import math

import numpy as np
import pymunk

from minesar.sim.world import CAT_PILLAR, CAT_ROCK, CAT_WALL, MineWorld


class GridPlanner:
    def __init__(self, world: MineWorld, clearance: float, include_rocks: bool, cell: float = 0.25) -> None:
        self.world = world
        self.cell = cell
        pts = world.layout.outline()
        xs, ys = [p[0] for p in pts], [p[1] for p in pts]
        self.x0, self.y0 = min(xs) - 1.0, min(ys) - 1.0
        self.nx = int(math.ceil((max(xs) + 1.0 - self.x0) / cell))
        self.ny = int(math.ceil((max(ys) + 1.0 - self.y0) / cell))
        mask = CAT_WALL | CAT_PILLAR | (CAT_ROCK if include_rocks else 0)
        flt = pymunk.ShapeFilter(categories=0b1, mask=mask)
        free = np.zeros((self.nx, self.ny), bool)
        space = world.space
        for i in range(self.nx):
            x = self.x0 + (i + 0.5) * cell
            for j in range(self.ny):
                y = self.y0 + (j + 0.5) * cell
                if not world.inside(x, y):
                    continue
                q = space.point_query_nearest((x, y), clearance, flt)
                free[i, j] = q is None
        self.free = free
        # distance-to-obstacle cost so paths keep to the middle where they can
        self.penalty = np.zeros_like(free, dtype=np.float64)
        for i in range(self.nx):
            for j in range(self.ny):
                if free[i, j]:
                    x = self.x0 + (i + 0.5) * cell
                    y = self.y0 + (j + 0.5) * cell
                    q = space.point_query_nearest((x, y), clearance + 1.0, flt)
                    if q is not None:
                        self.penalty[i, j] = max(0.0, clearance + 1.0 - q.distance)

    def to_cell(self, x: float, y: float) -> tuple[int, int]:
        return (min(self.nx - 1, max(0, int((x - self.x0) / self.cell))),
                min(self.ny - 1, max(0, int((y - self.y0) / self.cell))))

    def to_xy(self, c: tuple[int, int]) -> tuple[float, float]:
        return (self.x0 + (c[0] + 0.5) * self.cell, self.y0 + (c[1] + 0.5) * self.cell)

    def nearest_free(self, c: tuple[int, int]) -> tuple[int, int]:
        if self.free[c]:
            return c
        idx = np.argwhere(self.free)
        d = (idx[:, 0] - c[0]) ** 2 + (idx[:, 1] - c[1]) ** 2
        k = int(np.argmin(d))
        return (int(idx[k, 0]), int(idx[k, 1]))

    def plan(self, start: tuple[float, float], goal: tuple[float, float]) -> list[tuple[float, float]]:
        """Waypoints from start to goal (empty when unreachable)."""
        s = self.nearest_free(self.to_cell(*start))
        g = self.nearest_free(self.to_cell(*goal))
        free, pen = self.free, self.penalty
        openq: list[tuple[float, tuple[int, int]]] = [(0.0, s)]
        cost = {s: 0.0}
        parent: dict[tuple[int, int], tuple[int, int]] = {}
        steps = [(1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0),
                 (1, 1, 1.4142), (1, -1, 1.4142), (-1, 1, 1.4142), (-1, -1, 1.4142)]
        while openq:
            _, c = heapq.heappop(openq)
            if c == g:
                break
            cc = cost[c]
            for dx, dy, w in steps:
                n = (c[0] + dx, c[1] + dy)
                if not (0 <= n[0] < self.nx and 0 <= n[1] < self.ny) or not free[n]:
                    continue
                nc = cc + w * (1.0 + 4.0 * pen[n])
                if nc < cost.get(n, math.inf):
                    cost[n] = nc
                    parent[n] = c
                    h = math.hypot(g[0] - n[0], g[1] - n[1])
                    heapq.heappush(openq, (nc + h, n))
        if g not in cost:
            return []
        path = [g]
        while path[-1] != s:
            path.append(parent[path[-1]])
        path.reverse()
        return [self.to_xy(c) for c in path[::2]] + [self.to_xy(g)]
