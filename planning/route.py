"""The herder's own route: from where it is to where it must be, never over a sheet it must not disturb.

Before herding the herder flies from its take-off point to the waiting point behind the target, and
after herding to its landing spot. Its downwash moves any sheet within the disturbance radius
(docs/herding-physics.md), so each sheet is a disk the route must not enter: every untargeted sheet
with the keep-out radius, and the target with the radius it may be approached to before herding.

:func:`route` returns a polyline that keeps out of every disk *exactly* (each segment's distance to
each centre is computed, not sampled) and stays inside a rectangle (the flight volume's floor
plan). It searches an 8-connected grid (the compiled A* of :mod:`planning.search`) on which every
cell touching a disk is blocked, then shortcuts the node path by exact line of sight. Raises
:class:`~planning.errors.PlanningError` ``no_route`` when the disks cut the goal off, and
``route_goal_in_keep_out`` when the goal itself lies in a disk. A start inside a disk leaves it
first by the shortest way out (the herder may find itself there; it must get out).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import search
from .errors import PlanningError

_MARGIN_M = 1e-6  # route vertices sit this much outside the rims


@dataclass(frozen=True)
class Disk:
    """A keep-out disk on the floor: the herder's route may not come closer than ``radius_m`` to the centre."""

    x_m: float
    y_m: float
    radius_m: float
    name: str = ""


@dataclass(frozen=True)
class Bounds:
    """The rectangle the route stays in (arena metres)."""

    x_min_m: float
    y_min_m: float
    x_max_m: float
    y_max_m: float

    def contains(self, xy) -> bool:
        return bool(self.x_min_m <= xy[0] <= self.x_max_m and self.y_min_m <= xy[1] <= self.y_max_m)


def segment_distance(a_xy, b_xy, centre_xy) -> float:
    """Exact distance from ``centre_xy`` to the segment a-b."""
    a, b, c = (np.asarray(v, dtype=float)[:2] for v in (a_xy, b_xy, centre_xy))
    ab = b - a
    n2 = float(ab @ ab)
    u = 0.0 if n2 == 0.0 else min(max(float((c - a) @ ab) / n2, 0.0), 1.0)
    return float(math.hypot(*(a + u * ab - c)))


def segment_clear(a_xy, b_xy, disks: list[Disk]) -> bool:
    """True when the segment a-b enters no disk (touching a rim is allowed)."""
    return all(segment_distance(a_xy, b_xy, (d.x_m, d.y_m)) >= d.radius_m for d in disks)


def route_length_m(points_xy: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(np.asarray(points_xy, dtype=float), axis=0), axis=1).sum())


def route(start_xy, goal_xy, disks: list[Disk], bounds: Bounds, *, resolution_m: float = 0.05) -> np.ndarray:
    """(k, 2) waypoints from ``start_xy`` to ``goal_xy`` outside every disk, inside ``bounds`` (module docstring)."""
    start = np.asarray(start_xy, dtype=float)[:2]
    goal = np.asarray(goal_xy, dtype=float)[:2]
    for d in disks:
        gap = math.hypot(goal[0] - d.x_m, goal[1] - d.y_m)
        if gap < d.radius_m:
            raise PlanningError("route_goal_in_keep_out",
                                f"the herder's goal ({goal[0]:.2f}, {goal[1]:.2f}) m is {gap:.2f} m from "
                                f"{d.name or 'a sheet'}, inside its {d.radius_m:.2f} m keep-out",
                                obstacle=d.name)
    head = [start]
    exit_point = _leave_disks(start, disks)
    if exit_point is not None:
        head.append(exit_point)
        start = exit_point
    if segment_clear(start, goal, disks):
        return np.vstack((*head, goal))
    nodes = _grid_route(start, goal, disks, bounds, resolution_m)
    waypoints = _shortcut(nodes, disks)
    return np.vstack((*head[:-1], waypoints))


def _leave_disks(point: np.ndarray, disks: list[Disk]) -> np.ndarray | None:
    """The nearest point outside every disk, or None when ``point`` is outside already."""
    inside = [d for d in disks if math.hypot(point[0] - d.x_m, point[1] - d.y_m) < d.radius_m]
    if not inside:
        return None
    # Local import: gcs.keep_out holds the one exact projection; planning may not import gcs, so the
    # same geometry is done here for the single-disk case and by growing outwards for overlaps.
    best = None
    for d in inside:
        v = point - np.array([d.x_m, d.y_m])
        n = float(math.hypot(*v))
        u = v / n if n > 1e-12 else np.array([1.0, 0.0])
        q = np.array([d.x_m, d.y_m]) + u * (d.radius_m + _MARGIN_M)
        while any(math.hypot(q[0] - e.x_m, q[1] - e.y_m) < e.radius_m for e in disks):
            q = q + u * 0.02
        if best is None or math.hypot(*(q - point)) < math.hypot(*(best - point)):
            best = q
    return best


def _grid_route(start: np.ndarray, goal: np.ndarray, disks: list[Disk], bounds: Bounds,
                resolution_m: float) -> np.ndarray:
    width = bounds.x_max_m - bounds.x_min_m
    length = bounds.y_max_m - bounds.y_min_m
    n_cols = max(2, int(math.ceil(width / resolution_m)))
    n_rows = max(2, int(math.ceil(length / resolution_m)))
    xs = bounds.x_min_m + (np.arange(n_cols) + 0.5) * resolution_m
    ys = bounds.y_min_m + (np.arange(n_rows) + 0.5) * resolution_m
    cost = np.ones((n_rows, n_cols))
    half_diagonal = resolution_m / math.sqrt(2.0)
    for d in disks:  # a cell whose square meets the disk is blocked (conservative)
        dist = np.hypot(ys[:, None] - d.y_m, xs[None, :] - d.x_m)
        cost[dist < d.radius_m + half_diagonal] = np.inf

    def cell(p: np.ndarray) -> tuple[int, int]:
        col = min(max(int((p[0] - bounds.x_min_m) / resolution_m), 0), n_cols - 1)
        row = min(max(int((p[1] - bounds.y_min_m) / resolution_m), 0), n_rows - 1)
        return row, col

    own_s, own_g = cell(start), cell(goal)
    s, g = _end_cell(start, own_s, cost, xs, ys, disks), _end_cell(goal, own_g, cost, xs, ys, disks)
    # An end point's own cell may touch a rim that the point itself keeps: the search may use it.
    cost[s] = cost[g] = 1.0
    try:
        found = search.astar(cost, s, g)
    except PlanningError as exc:
        raise PlanningError("no_route", f"no herder route from ({start[0]:.2f}, {start[1]:.2f}) to "
                                        f"({goal[0]:.2f}, {goal[1]:.2f}) m that keeps out of every sheet's "
                                        f"keep-out: {exc.message}") from None
    centres = np.column_stack((xs[found.cells[:, 1]], ys[found.cells[:, 0]]))
    # An end's own cell stands for the end point itself; a neighbour cell it joined at stays a vertex.
    first = 1 if s == own_s else 0
    last = len(centres) - 1 if g == own_g else len(centres)
    return np.vstack((start, centres[first:last], goal))


def _end_cell(point: np.ndarray, own: tuple[int, int], cost: np.ndarray, xs: np.ndarray, ys: np.ndarray,
              disks: list[Disk], reach_cells: int = 4) -> tuple[int, int]:
    """The grid cell a route end joins the search at: its own cell when that is free, else the nearest free
    cell within ``reach_cells`` whose centre the point sees along a segment clear of every disk.

    A point just outside a rim (the waiting point behind the target keeps 0.02 m) lies in the band of cells
    blocked conservatively around the disk; freeing its own cell alone can leave that cell walled in (no
    8-connected move out without cutting a blocked corner), and the search then finds no route at all."""
    row, col = own
    if np.isfinite(cost[row, col]):
        return own
    best: tuple[float, tuple[int, int]] | None = None
    for r in range(max(row - reach_cells, 0), min(row + reach_cells + 1, cost.shape[0])):
        for c in range(max(col - reach_cells, 0), min(col + reach_cells + 1, cost.shape[1])):
            if not np.isfinite(cost[r, c]):
                continue
            gap = math.hypot(xs[c] - point[0], ys[r] - point[1])
            if (best is None or gap < best[0]) and segment_clear(point, (xs[c], ys[r]), disks):
                best = (gap, (r, c))
    return own if best is None else best[1]


def _shortcut(nodes: np.ndarray, disks: list[Disk]) -> np.ndarray:
    """Greedy exact line-of-sight shortcutting: from each kept node on to the farthest later node reached
    by extending one node at a time while the straight segment stays clear (a linear number of tests)."""
    kept = [0]
    anchor, j, last = 0, 1, len(nodes) - 1
    while j < last:
        if segment_clear(nodes[anchor], nodes[j + 1], disks):
            j += 1
            continue
        kept.append(j)
        anchor, j = j, j + 1
    kept.append(last)
    return nodes[kept]


def landing_spot(near_xy, disks: list[Disk], bounds: Bounds, *, resolution_m: float = 0.05) -> np.ndarray:
    """The point nearest ``near_xy`` inside ``bounds`` that lies outside every disk: where the herder may
    land without its downwash reaching a sheet. Raises PlanningError ``no_landing_spot`` when there is none."""
    near = np.asarray(near_xy, dtype=float)[:2]
    if bounds.contains(near) and all(math.hypot(near[0] - d.x_m, near[1] - d.y_m) >= d.radius_m for d in disks):
        return near.copy()
    xs = np.arange(bounds.x_min_m, bounds.x_max_m + 1e-9, resolution_m)
    ys = np.arange(bounds.y_min_m, bounds.y_max_m + 1e-9, resolution_m)
    px, py = np.meshgrid(xs, ys)
    free = np.ones(px.shape, dtype=bool)
    for d in disks:
        free &= np.hypot(px - d.x_m, py - d.y_m) >= d.radius_m
    if not free.any():
        raise PlanningError("no_landing_spot", "no point of the landing area keeps the keep-out from every sheet")
    gap = np.where(free, np.hypot(px - near[0], py - near[1]), np.inf)
    k = np.unravel_index(int(np.argmin(gap)), gap.shape)
    return np.array([float(px[k]), float(py[k])])
