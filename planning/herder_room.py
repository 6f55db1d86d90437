"""The herder's room: a target path along which the herder, pushing from behind, never blows on a sheet.

The herder stands behind the target, opposite the direction it must move, between ``standoff_min_m``
(pushing hardest) and ``standoff_max_m`` (waiting, before the push starts). Every untargeted sheet
within ``keep_out_m`` of the herder moves (docs/herding-physics.md). So whether the target may be at
a point depends on the direction it moves there: with heading ``u`` the herder occupies the segment
``p - r u``, ``r`` in ``[standoff_min, standoff_max]``, and that segment must keep ``keep_out_m`` from
every sheet. Equivalently ``p`` must keep ``keep_out_m`` from the segment ``o + r u`` of every sheet
``o``: a capsule per sheet and heading.

:func:`allowed_headings` stamps those capsules on the planning grid for the eight 45-degree headings,
and for the eight halfway between them that a smooth curve takes in a turn; :func:`search` runs A* over
(cell, heading) on the compiled core ``planning._lattice`` (turns of at most 45 degrees a step, each
with room at its corner for the halfway direction, and a small cost per turn so the path does not
weave); :func:`segment_ok` is the exact test of a straight piece of path (a shortcut),
:func:`herder_track_clearance` the check of a smooth curve. The start's heading is the side the herder
approaches from, so the waiting point and the creep in are inside the same test.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _lattice
from .errors import PlanningError
from .grid import Grid, Obstacle

# Heading a = 0..7 points 45 a degrees from +x (columns) towards +y (rows), as planning/_lattice.c's
# (DR[a], DC[a]) steps do.
# 45 degrees per grid step at most: the herder swings round the target through every heading between,
# and only the headings the path takes are checked for room (90 degrees in one step skipped the middle
# one, and the herder passed 0.3-0.4 m closer to a sheet than the plan said).
MAX_TURN_STEPS = 1
TURN_COST = 0.05  # cells of path length per 45 degrees of turning: ties go to the straighter path


@dataclass(frozen=True)
class HerderRoom:
    """What the herder needs around the target: its keep-out from sheets and where it stands."""

    keep_out_m: float
    standoff_min_m: float
    standoff_max_m: float


def allowed_headings(grid: Grid, obstacles: list[Obstacle], room: HerderRoom) -> tuple[np.ndarray, np.ndarray]:
    """(allowed, turning), each (8, rows, cols) bool: True where the target may be while moving in
    heading ``a`` (allowed), or halfway between headings ``a`` and ``a + 1`` (turning).

    A smooth curve through the nodes turns gradually: at the corner of a 45-degree turn it points halfway
    between the two headings, where neither heading's capsule looks (the herder then came 0.02-0.20 m
    inside the room the lattice had kept). The search asks for ``turning`` at every turn's corner.
    The capsules are grown by a quarter cell, so the curve has that much slack for the exact checks that
    follow.
    """
    angles = np.deg2rad(45.0 * np.arange(8))
    return (_room_for(grid, obstacles, room, angles), _room_for(grid, obstacles, room, angles + np.deg2rad(22.5)))


def _room_for(grid: Grid, obstacles: list[Obstacle], room: HerderRoom, angles_rad: np.ndarray) -> np.ndarray:
    """(len(angles), rows, cols) bool: the target may be at the cell moving in that direction (x towards y)."""
    allowed = np.ones((len(angles_rad), *grid.shape), dtype=bool)
    if not obstacles:
        return allowed
    xs, ys = grid.x_m, grid.y_m
    res = grid.resolution_m
    for a, angle in enumerate(angles_rad):
        u = np.array([math.cos(angle), math.sin(angle)])
        for o in obstacles:
            c0 = np.array([o.x_m, o.y_m]) + room.standoff_min_m * u
            c1 = np.array([o.x_m, o.y_m]) + room.standoff_max_m * u
            radius = room.keep_out_m + 0.25 * res
            lo = np.minimum(c0, c1) - radius
            hi = np.maximum(c0, c1) + radius
            cols = slice(max(0, int(lo[0] / res)), min(grid.n_cols, int(math.ceil(hi[0] / res)) + 1))
            rows = slice(max(0, int(lo[1] / res)), min(grid.n_rows, int(math.ceil(hi[1] / res)) + 1))
            px, py = np.meshgrid(xs[cols], ys[rows])
            d = _segment_distance_grid(px, py, c0, c1)
            allowed[a, rows, cols] &= d >= radius
    return allowed


def _segment_distance_grid(px: np.ndarray, py: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    n2 = float(ab @ ab)
    if n2 == 0.0:
        return np.hypot(px - a[0], py - a[1])
    u = np.clip(((px - a[0]) * ab[0] + (py - a[1]) * ab[1]) / n2, 0.0, 1.0)
    return np.hypot(px - (a[0] + u * ab[0]), py - (a[1] + u * ab[1]))


def search(cost: np.ndarray, allowed: np.ndarray, turning: np.ndarray, start: tuple[int, int],
           goal: tuple[int, int], room: HerderRoom) -> tuple[np.ndarray, np.ndarray, float, int]:
    """(cells (k, 2), headings (k,), cost in cells, expanded) of the least-cost path that keeps the herder's room.

    Raises PlanningError ``no_herder_room`` when no such path exists.
    """
    H, W = cost.shape
    cost = np.ascontiguousarray(np.where(np.isnan(cost), np.inf, cost), dtype=np.float64)
    flags = np.ascontiguousarray(allowed, dtype=np.uint8)
    turn_flags = np.ascontiguousarray(turning, dtype=np.uint8)
    s, g = start[0] * W + start[1], goal[0] * W + goal[1]
    path_cost, cells_raw, heads_raw, expanded = _lattice.search(cost, flags, turn_flags, H, W, s, g, MAX_TURN_STEPS,
                                                                  TURN_COST)
    if not math.isfinite(path_cost):
        raise PlanningError(
            "no_herder_room",
            f"no path keeps the herder {room.keep_out_m:.2f} m from every untargeted sheet while it pushes "
            f"from {room.standoff_min_m:.2f}-{room.standoff_max_m:.2f} m behind the target: the sheets stand "
            "too close together or to the start, the goal or a wall for this layout to be herded without "
            "moving one; move a sheet, the start or the goal, or enlarge the arena",
            expanded=int(expanded), keep_out_m=room.keep_out_m)
    flat = np.frombuffer(cells_raw, dtype=np.int32)
    cells = np.column_stack(np.divmod(flat, W)).astype(np.int64)
    headings = np.frombuffer(heads_raw, dtype=np.int32).astype(np.int64)
    return cells, headings, float(path_cost), int(expanded)


def segment_ok(a_xy, b_xy, obstacles: list[Obstacle], room: HerderRoom) -> bool:
    """Exact: while the target moves straight from a to b, the herder (behind it) keeps its room.

    The herder sweeps the segment from ``a - standoff_max u`` to ``b - standoff_min u``.
    """
    a = np.asarray(a_xy, dtype=float)
    b = np.asarray(b_xy, dtype=float)
    d = b - a
    n = float(math.hypot(*d))
    if n == 0.0:
        return True
    u = d / n
    p0, p1 = a - room.standoff_max_m * u, b - room.standoff_min_m * u
    for o in obstacles:
        centre = np.array([o.x_m, o.y_m])
        if _point_segment_distance(centre, p0, p1) < room.keep_out_m:
            return False
    return True


def _point_segment_distance(c: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    n2 = float(ab @ ab)
    u = 0.0 if n2 == 0.0 else min(max(float((c - a) @ ab) / n2, 0.0), 1.0)
    return float(math.hypot(*(a + u * ab - c)))


def herder_track_clearance(points_xy: np.ndarray, tangents_xy: np.ndarray, obstacles: list[Obstacle],
                           room: HerderRoom, samples: int = 5) -> tuple[float, int, str | None]:
    """(smallest herder-sheet distance, index of the curve point where it happens, sheet name) over a
    curve sampled as ``points_xy`` with tangents ``tangents_xy`` (any length: a curve's d/du is fine, they
    are normalised here), the herder anywhere in its standoff range."""
    if not obstacles:
        return math.inf, 0, None
    r = np.linspace(room.standoff_min_m, room.standoff_max_m, samples)
    norm = np.linalg.norm(tangents_xy, axis=1, keepdims=True)
    unit = np.divide(tangents_xy, norm, out=np.zeros_like(tangents_xy, dtype=float), where=norm > 0)
    herder = points_xy[:, None, :] - r[None, :, None] * unit[:, None, :]  # (k, samples, 2)
    centres = np.array([[o.x_m, o.y_m] for o in obstacles])
    d = np.linalg.norm(herder[:, :, None, :] - centres[None, None, :, :], axis=3)  # (k, samples, m)
    per_point = d.min(axis=(1, 2))
    k = int(np.argmin(per_point))
    m = int(np.argmin(d[k].min(axis=0)))
    return float(per_point[k]), k, obstacles[m].name or f"obstacle {m}"
