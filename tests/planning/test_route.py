"""The herder's own route (planning.route): exact clearance of every disk, and ends that lie on a rim.

The herder's waiting point keeps only 0.02 m outside the target's disk, so route ends just outside a
rim are the common case, not an edge case: the search must still find the way there.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from planning.errors import PlanningError
from planning.route import Bounds, Disk, route, segment_clear

BOX = Bounds(-1.0, -1.0, 8.0, 8.0)


def _keeps_out(vertices: np.ndarray, disks: list[Disk]) -> bool:
    return all(segment_clear(a, b, disks) for a, b in zip(vertices[:-1], vertices[1:], strict=True))


def test_the_thesis_approach_finds_its_way_round_the_target_to_a_waiting_point_on_its_rim():
    # Measured on a PX4 flight: with the target 2 mm from its plan's start, the waiting point's grid cell
    # was walled in by the blocked band round the target's disk, no route was found, and the herder flew
    # the straight line past the target (0.42 m from it), pushing it before herding began.
    target = (1.497423277072501, 0.500790244120364)
    behind = (-0.80885056, -0.58801427)
    waiting = (target[0] + 0.85 * behind[0], target[1] + 0.85 * behind[1])
    disks = [Disk(1.4, 2.0, 0.95, "sheet1"), Disk(1.75, 3.2, 0.95, "sheet2"), Disk(1.25, 4.3, 0.95, "sheet3"),
             Disk(target[0], target[1], 0.83, "the target")]
    vertices = route((2.553955458668799, 0.24556474935076336), waiting, disks, Bounds(-1.0, -1.0, 4.0, 7.0))
    assert _keeps_out(vertices, disks)
    assert np.allclose(vertices[-1], waiting)


@pytest.mark.parametrize("seed", range(40))
def test_a_goal_just_outside_a_rim_is_reached_without_entering_any_disk(seed):
    rng = np.random.default_rng(seed)
    centre = rng.uniform(2.5, 4.5, 2)
    radius = rng.uniform(0.6, 1.0)
    angle = rng.uniform(0.0, 2.0 * math.pi)
    gap = rng.uniform(0.001, 0.03)
    goal = centre + (radius + gap) * np.array([math.cos(angle), math.sin(angle)])
    start = centre - (radius + 1.0) * np.array([math.cos(angle), math.sin(angle)])  # the far side
    disks = [Disk(*centre, radius, "the target")]
    vertices = route(start, goal, disks, BOX)
    assert _keeps_out(vertices, disks)
    assert np.allclose(vertices[0], start) and np.allclose(vertices[-1], goal)
    # round the disk, not a detour: at most the half circumference plus the two tangents' slack
    length = float(np.sum(np.hypot(*np.diff(vertices, axis=0).T)))
    assert length < math.pi * (radius + gap) + 1.0 + 0.3


def test_a_goal_inside_a_disk_is_refused_with_its_reason():
    with pytest.raises(PlanningError) as error:
        route((0.0, 0.0), (3.0, 3.1), [Disk(3.0, 3.0, 0.5, "sheet1")], BOX)
    assert error.value.code == "route_goal_in_keep_out"
