"""The keep-out filter: no herder setpoint inside the disk around an untargeted sheet, whatever computed it.

A sheet within the herder's disturbance radius is blown away (docs/herding-physics.md), so the disks
are a hard constraint on what the service commands, applied last, to the smoothed reference itself
(not only to the point the controller would like): :func:`filter_setpoint` returns the nearest point
outside every disk, and drops the feed-forward velocity's component into a disk the point lies on.

Contract: for any finite input point, the returned point is outside every disk (distance to each
centre >= its radius, up to 1e-9 m) whenever such a point exists within ``search_m`` of the input;
a point already outside is returned unchanged. Pure. The ``*_xy`` forms take and return plain floats
(the disks as ``(x, y, r)`` tuples: :func:`disks_of`), for the control loop; the others numpy arrays.
"""
from __future__ import annotations

import math

import numpy as np

TOLERANCE_M = 1e-9
_GROW = 1e-7  # projections land this much outside, so rounding never leaves them on the inside

Disks = list[tuple[float, float, float]]  # (centre x, centre y, radius) in metres


def disks_of(centres_xy, radii_m) -> Disks:
    """(x, y, r) per disk from (k, 2) centres (any sequence of pairs) and one radius or one per centre."""
    centres = np.asarray(centres_xy, dtype=float).reshape(-1, 2).tolist()
    radii = np.broadcast_to(np.asarray(radii_m, dtype=float), (len(centres),)).tolist()
    return [(x, y, r) for (x, y), r in zip(centres, radii, strict=True)]


def _xy(v) -> tuple[float, float]:
    x, y = np.asarray(v, dtype=float)[:2].tolist()
    return x, y


# The functions below work on plain floats (they run several times per control tick); the public ones
# at the end take and return numpy arrays.


def _outside_all(x: float, y: float, disks: Disks) -> bool:
    for cx, cy, r in disks:
        if math.hypot(x - cx, y - cy) < r - TOLERANCE_M:
            return False
    return True


def nearest_outside_xy(x: float, y: float, disks: Disks) -> tuple[float, float]:
    """The nearest point to (x, y) that lies outside every disk.

    The nearest point outside a union of disks is the point itself, or the radial projection onto one
    circle, or an intersection of two circles: all candidates are tried and the nearest one outside
    every disk wins. Disks that cover each other entirely fall back to the radial projection onto the
    union's rim found by growing outwards (never returns a point inside a disk).
    """
    if not disks or _outside_all(x, y, disks):
        return x, y
    candidates: list[tuple[float, float]] = []
    for cx, cy, r in disks:
        ux, uy = _unit_from(cx, cy, x, y)
        candidates.append((cx + ux * (r + _GROW), cy + uy * (r + _GROW)))
    for i, (cx0, cy0, r0) in enumerate(disks):
        for cx1, cy1, r1 in disks[i + 1:]:
            candidates.extend(_circle_intersections(cx0, cy0, r0 + _GROW, cx1, cy1, r1 + _GROW))
    best, best_d = None, math.inf
    for qx, qy in candidates:
        if _outside_all(qx, qy, disks):
            dq = math.hypot(qx - x, qy - y)
            if dq < best_d:
                best, best_d = (qx, qy), dq
    if best is not None:
        return best
    # No candidate is outside (e.g. three disks meeting around the point): walk outwards radially
    # from the deepest disk until outside all of them.
    depth = [r - math.hypot(x - cx, y - cy) for cx, cy, r in disks]
    cx, cy, r = disks[depth.index(max(depth))]
    ux, uy = _unit_from(cx, cy, x, y)
    largest = max(d[2] for d in disks)
    qx, qy = cx + ux * (r + _GROW), cy + uy * (r + _GROW)
    while not _outside_all(qx, qy, disks):
        qx, qy = qx + ux * 0.05 * largest, qy + uy * 0.05 * largest
    return qx, qy


def _unit_from(cx: float, cy: float, x: float, y: float) -> tuple[float, float]:
    """The unit vector from (cx, cy) towards (x, y); +x when they coincide."""
    dx, dy = x - cx, y - cy
    n = math.hypot(dx, dy)
    return (dx / n, dy / n) if n > 1e-12 else (1.0, 0.0)


def _circle_intersections(x0: float, y0: float, r0: float, x1: float, y1: float,
                          r1: float) -> list[tuple[float, float]]:
    d = math.hypot(x1 - x0, y1 - y0)
    if d < 1e-12 or d > r0 + r1 or d < abs(r0 - r1):
        return []
    a = (r0 * r0 - r1 * r1 + d * d) / (2.0 * d)
    h = math.sqrt(max(r0 * r0 - a * a, 0.0))
    ex, ey = (x1 - x0) / d, (y1 - y0) / d
    mx, my = x0 + a * ex, y0 + a * ey
    return [(mx + h * -ey, my + h * ex), (mx - h * -ey, my - h * ex)]


def filter_setpoint_xy(x: float, y: float, vx: float, vy: float,
                       disks: Disks) -> tuple[float, float, float, float]:
    """(x, y, vx, vy) with the position outside every disk and no velocity into a disk it touches."""
    x, y = nearest_outside_xy(x, y, disks)
    for cx, cy, r in disks:
        dx, dy = x - cx, y - cy
        n = math.hypot(dx, dy)
        if n <= r + 1e-3 and n > 1e-12:  # on this rim: no component towards the centre
            ux, uy = dx / n, dy / n
            inward = -(vx * ux + vy * uy)
            if inward > 0.0:
                vx, vy = vx + inward * ux, vy + inward * uy
    return x, y, vx, vy


def brake_towards_xy(x: float, y: float, vx: float, vy: float, disks: Disks,
                     max_decel_m_s2: float) -> tuple[float, float]:
    """(vx, vy) with the component towards each disk limited to what can stop at the rim (:func:`brake_towards`)."""
    for cx, cy, r in disks:
        dx, dy = cx - x, cy - y
        n = math.hypot(dx, dy)
        if n <= 1e-12:
            continue
        ux, uy = dx / n, dy / n
        toward = vx * ux + vy * uy
        allowed = math.sqrt(2.0 * max_decel_m_s2 * max(n - r, 0.0))
        if toward > allowed:
            vx, vy = vx - (toward - allowed) * ux, vy - (toward - allowed) * uy
    return vx, vy


def brake_inside_xy(x: float, y: float, vx: float, vy: float, x_min_m: float, y_min_m: float, x_max_m: float,
                    y_max_m: float, max_decel_m_s2: float) -> tuple[float, float]:
    """(vx, vy) with the component towards each side of the rectangle (the flight volume's walls) limited
    to what can stop on it, as :func:`brake_towards_xy` does for a disk; a point on or beyond a side keeps
    no velocity outwards. The geofence clamps the setpoint's position only: a herder swinging round a
    target at 1.8 m/s against a clamped setpoint overshot the volume by 0.37 m (model mission)."""
    def limited(v: float, gap_m: float) -> float:  # v > 0 points at a side gap_m away
        return min(v, math.sqrt(2.0 * max_decel_m_s2 * max(gap_m, 0.0)))

    vx = limited(vx, x_max_m - x) if vx > 0.0 else -limited(-vx, x - x_min_m)
    vy = limited(vy, y_max_m - y) if vy > 0.0 else -limited(-vy, y - y_min_m)
    return vx, vy


def nearest_outside(point_xy, centres_xy, radii_m) -> np.ndarray:
    """The nearest point to ``point_xy`` that lies outside every disk (centre, radius): :func:`nearest_outside_xy`."""
    return np.array(nearest_outside_xy(*_xy(point_xy), disks_of(centres_xy, radii_m)))


def filter_setpoint(position_xy, velocity_xy, centres_xy, radii_m) -> tuple[np.ndarray, np.ndarray]:
    """(position, velocity) with the position outside every disk and no velocity into a disk it touches."""
    x, y, vx, vy = filter_setpoint_xy(*_xy(position_xy), *_xy(velocity_xy), disks_of(centres_xy, radii_m))
    return np.array([x, y]), np.array([vx, vy])


def brake_towards(position_xy, velocity_xy, centres_xy, radii_m, max_decel_m_s2: float) -> np.ndarray:
    """``velocity_xy`` with its component towards each disk limited to what can stop at the rim.

    The speed towards a disk at a gap ``d`` from its rim may be at most ``sqrt(2 a d)`` (``a`` the
    deceleration the vehicle is asked to manage): a point moving with the returned velocity reaches a
    rim at zero approach speed instead of being stopped there, so a vehicle that lags its setpoint
    does not overshoot into the disk.
    """
    return np.array(brake_towards_xy(*_xy(position_xy), *_xy(velocity_xy), disks_of(centres_xy, radii_m),
                                     max_decel_m_s2))
