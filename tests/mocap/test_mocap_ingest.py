"""The ingest's pure logic, datagram by datagram (no sockets): ordering, anomalies, filters."""
from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.natnet import HEADER, MessageId
from sim.natnet_server import CLOCK_HZ, MotiveBody, encode_frame, encode_model_def, encode_server_info
from telemetry.mocap.ingest import FOREIGN, FRAME_COPY, REJECT_KINDS, REJECTED, MocapIngest
from telemetry.mocap.state import BodyTrack

NAMES = [(1, "herder"), (2, "target")]


def server_info(version=(4, 1)) -> bytes:
    return encode_server_info(app_name="Motive", app_version=(3, 1, 0, 0), natnet_version=version,
                              clock_hz=CLOCK_HZ, data_port=1511, multicast_group=None)


def frame(number: int, bodies=None, *, t_s: float | None = None, changed=False, latency_ticks=0) -> bytes:
    bodies = bodies if bodies is not None else [
        MotiveBody(1, (1.0, 1.0, 2.0), (0.0, 0.0, 0.0, 1.0), True),
        MotiveBody(2, (1.5, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0), True),
    ]
    stamp = number * 1000
    return encode_frame(frame_number=number, bodies=bodies, natnet_version=(4, 1),
                        timestamp_s=number / 120.0 if t_s is None else t_s, stamp_exposure=stamp,
                        stamp_received=stamp, stamp_transmit=stamp + latency_ticks, models_changed=changed)


def ready() -> MocapIngest:
    ingest = MocapIngest(up_axis="y")
    assert ingest.handle(server_info(), 0.0) == MessageId.SERVERINFO
    assert ingest.handle(encode_model_def(NAMES, (4, 1)), 0.0) == MessageId.MODELDEF
    return ingest


def test_nothing_decodes_before_server_info():
    ingest = MocapIngest()
    ingest.server_info_wanted = False  # no CONNECT sent yet
    assert ingest.handle(server_info(), 0.0) == REJECTED
    assert ingest.handle(frame(1), 0.0) == REJECTED
    assert ingest.handle(encode_model_def(NAMES, (4, 1)), 0.0) == REJECTED
    assert ingest.stats.rejected == {"unexpected_message": 1, "before_server_info": 2}


def test_frame_ordering_duplicates_gaps_and_restart():
    ingest = ready()
    assert ingest.handle(frame(5000), 1.0) == MessageId.FRAMEOFDATA
    assert ingest.handle(frame(5000), 1.0) == REJECTED  # duplicate
    assert ingest.handle(frame(4990), 1.0) == REJECTED  # late
    assert ingest.handle(frame(5004), 1.0) == MessageId.FRAMEOFDATA
    assert ingest.stats.frames_missed == 3
    assert ingest.handle(frame(3), 2.0) == MessageId.FRAMEOFDATA  # far back: the server restarted
    assert ingest.stats.stream_restarts == 1
    assert ingest.stats.rejected == {"duplicate_frame": 1, "out_of_order": 1}


def test_a_frame_by_two_paths_is_taken_once_and_the_copy_counted_apart():
    ingest = ready()
    assert ingest.handle(frame(10), 1.000, "data_port") == MessageId.FRAMEOFDATA
    assert ingest.handle(frame(11), 1.008, "data_port") == MessageId.FRAMEOFDATA
    # the command socket's copies, read after the data port's newer frame: copies, not late frames
    assert ingest.handle(frame(10), 1.009, "command") == FRAME_COPY
    assert ingest.handle(frame(11), 1.009, "command") == FRAME_COPY
    # the command socket first this time
    assert ingest.handle(frame(12), 1.016, "command") == MessageId.FRAMEOFDATA
    assert ingest.handle(frame(12), 1.016, "data_port") == FRAME_COPY
    # a second copy on the data port (another client on this host shares it): a copy too
    assert ingest.handle(frame(12), 1.017, "data_port") == FRAME_COPY
    # the same frame twice on the command socket is the network's duplicate: a reject, as before
    assert ingest.handle(frame(12), 1.018, "command") == REJECTED
    stats = ingest.stats
    assert stats.frames == 3 and stats.frames_missed == 0
    assert stats.frames_by_path == {"data_port": 2, "command": 1}
    assert stats.frame_copies_by_path == {"command": 2, "data_port": 2}
    assert stats.rejected == {"duplicate_frame": 1}
    assert ingest.frame_paths(1.5) == ["command", "data_port"] and ingest.frame_paths(3.0) == []
    assert stats.datagrams == stats.accepted + stats.rejected_total + stats.frame_copies


def test_a_copy_long_after_its_frame_is_judged_as_a_frame():
    ingest = ready()
    assert ingest.handle(frame(10), 1.0, "command") == MessageId.FRAMEOFDATA
    assert ingest.handle(frame(11), 1.1, "command") == MessageId.FRAMEOFDATA
    assert ingest.handle(frame(10), 2.0, "data_port") == REJECTED  # 1 s later: no copy, a late frame
    assert ingest.stats.rejected == {"out_of_order": 1}


def test_replies_not_from_the_command_port_are_foreign_and_frames_are_not():
    ingest = ready()
    for message_id in (MessageId.RESPONSE, MessageId.MESSAGESTRING, MessageId.MODELDEF, 77):
        assert ingest.handle(HEADER.pack(message_id, 4) + bytes(4), 1.0, "command", from_command_port=False) == FOREIGN
    assert ingest.handle(frame(1), 1.0, "data_port", from_command_port=False) == MessageId.FRAMEOFDATA
    assert ingest.count_foreign(100) == FOREIGN
    stats = ingest.stats
    assert stats.foreign_datagrams == 5 and stats.responses == 0 and stats.message_strings == 0
    assert stats.model_defs == 1 and stats.rejected_total == 0


def test_counters_are_integers_over_a_fixed_set_of_kinds():
    """Issue 15: asdict() turned Counter({'truncated': 7170}) into {('truncated', 7170): 1}."""
    ingest = ready()
    for _ in range(7170):
        ingest.handle(b"\x07", 1.0)
    ingest.stats.rejected["made_up_kind"] += 2  # a kind nobody registered: reported as "other"
    counts = ingest.stats.to_dict()
    assert counts["rejected"] == {**{kind: 0 for kind in REJECT_KINDS}, "truncated": 7170, "other": 2}
    assert set(counts["frames_by_path"]) == {"command", "data_port", "multicast", "other"}
    assert all(type(v) is int for v in counts.values() if not isinstance(v, dict))
    assert all(type(n) is int for v in counts.values() if isinstance(v, dict) for n in v.values())


def test_positions_are_converted_and_latency_measured():
    ingest = ready()
    ingest.handle(frame(1, latency_ticks=CLOCK_HZ // 100), 5.0)
    target = ingest.bodies["target"]
    assert tuple(target.position_ned) == pytest.approx((1.5, 0.5, 0.0))  # Y-up (x, y, z) -> (x, z, -y)
    assert ingest.latest_frame.latency_s == pytest.approx(0.01)
    assert target.stamp_s == 5.0 and target.mocap_time_s == pytest.approx(1 / 120)


def test_unknown_body_and_implausible_poses_are_anomalies_not_rejections():
    ingest = ready()
    bodies = [
        MotiveBody(1, (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), True),
        MotiveBody(2, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), True),  # zero quaternion
        MotiveBody(9, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), True),
    ]
    assert ingest.handle(frame(1, bodies), 1.0) == MessageId.FRAMEOFDATA
    assert ingest.stats.body_anomalies == {"implausible_pose": 2, "unknown_body": 1}
    assert not ingest.bodies["herder"].tracking_valid and not ingest.bodies["herder"].has_pose
    assert ingest.modeldef_wanted


def test_models_changed_flag_asks_for_model_definitions():
    ingest = ready()
    ingest.handle(frame(1, changed=True), 1.0)
    assert ingest.modeldef_wanted
    ingest.handle(encode_model_def(NAMES, (4, 1)), 1.1)
    assert not ingest.modeldef_wanted


def test_duplicate_names_are_ignored_and_reported():
    ingest = ready()
    ingest.handle(encode_model_def([(1, "herder"), (2, "sheet"), (3, "sheet")], (4, 1)), 1.0)
    assert ingest.names == {"herder": 1}
    kinds = sorted((c.kind, c.body_id) for c in ingest.model_changes)
    assert kinds == [("duplicate_name", 2), ("duplicate_name", 3), ("removed", 2)]


def test_model_definitions_with_unexplained_bytes_are_malformed():
    ingest = ready()
    good = encode_model_def(NAMES, (4, 1))
    padded = HEADER.pack(MessageId.MODELDEF, len(good) - 4 + 8) + good[4:] + bytes(8)
    assert ingest.handle(padded, 1.0) == REJECTED
    assert ingest.stats.rejected == {"malformed": 1}
    assert ingest.names == {"herder": 1, "target": 2}


def test_velocity_filter_exact_on_constant_velocity_and_restarts_after_a_gap():
    track = BodyTrack(tau_s=0.05, max_gap_s=0.25)
    v = np.array([0.5, -0.25, 0.1])
    q = (1.0, 0.0, 0.0, 0.0)
    for k in range(30):
        t = k / 120.0
        state = track.update_valid(1, "b", tuple(v * t), q, t, t, k)
    assert state.velocity_ned == pytest.approx(v, abs=1e-9)
    assert state.rate_hz == pytest.approx(120.0)
    state = track.update_valid(1, "b", tuple(v * 10.0), q, 10.0, 10.0, 99)  # 9.75 s later
    assert tuple(state.velocity_ned) == (0.0, 0.0, 0.0)


def test_velocity_filter_reduces_noise_as_documented():
    rng = np.random.default_rng(1)
    sigma_m, dt_s, tau_s = 0.001, 1 / 120.0, 0.05
    track = BodyTrack(tau_s=tau_s)
    velocities = []
    for k in range(3000):
        p = tuple(rng.normal(0.0, sigma_m, 3))
        velocities.append(track.update_valid(1, "b", p, (1.0, 0.0, 0.0, 0.0), k * dt_s, k * dt_s, k).velocity_ned)
    a = dt_s / (tau_s + dt_s)
    predicted = a * sigma_m / dt_s * math.sqrt(2 / (2 - a))  # the docstring's figure
    measured = np.std(np.array(velocities[100:]), axis=0)
    assert measured == pytest.approx([predicted] * 3, rel=0.1)


def test_a_stale_body_says_whether_it_is_in_the_frames_untracked_or_not_in_them():
    track = BodyTrack()
    q = (1.0, 0.0, 0.0, 0.0)
    state = track.update_valid(1, "herder", (0.0, 0.0, -1.0), q, 0.0, 10.0, 1)
    assert state.why_stale() == "not in the frames"  # no later frame carried it
    state = track.update_invalid(1, "herder", 10.3, 37)
    assert state.age_s(10.3) == pytest.approx(0.3) and state.why_stale() == "in the frames, not tracked"
    assert track.update_valid(1, "herder", (0.0, 0.0, -1.0), q, 0.31, 10.31, 38).why_stale() == "not in the frames"
