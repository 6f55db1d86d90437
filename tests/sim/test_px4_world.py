"""The coupled PX4 world's view of the herder, without PX4: what its mocap reports when PX4 falls silent."""
import time

import numpy as np

from sim.px4_sitl import HerderTruth
from sim.px4_world import STALE_AFTER_S, Px4Options, Px4Runner

from support.px4 import load_scenario


def runner_with_truth(age_s: float) -> Px4Runner:
    runner = Px4Runner(load_scenario(), px4=Px4Options(None))  # attach mode: nothing is started
    reader = runner.reader
    reader.truth = HerderTruth(np.array([0.2, 0.1, -1.0]), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), 4.9,
                               time.monotonic() - age_s)
    reader.source = reader.GROUND_TRUTH
    return runner


def test_a_busy_machines_pause_of_px4_keeps_the_herder_tracked_where_it_is():
    runner = runner_with_truth(age_s=0.8)  # longer than the service's 0.25 s hold: a stall, not a lost vehicle
    state = runner.herder_state()
    assert state.tracked
    assert np.allclose(state.position_ned, runner.herder_start_ned + [0.2, 0.1, -1.0])


def test_a_px4_silent_for_longer_than_a_stall_is_reported_as_not_tracked():
    assert not runner_with_truth(age_s=STALE_AFTER_S + 0.5).herder_state().tracked
