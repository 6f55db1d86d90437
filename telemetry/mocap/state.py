"""Per-body tracking state from mocap samples (pure; no I/O).

:class:`BodyTrack` turns successive samples of one rigid body into a
:class:`BodyState` snapshot: NED pose, a velocity from a filtered finite
difference, the sample rate, and the times needed for staleness.

Velocity filter (first-order low-pass on the finite difference)::

    dt      = t_mocap[k] - t_mocap[k-1]          (Motive's exposure clock, immune to
                                                  network and event-loop jitter)
    v_raw   = (p[k] - p[k-1]) / dt
    v[k]    = v[k-1] + a (v_raw - v[k-1]),   a = dt / (tau + dt)

The first difference after a (re)start initialises ``v`` to ``v_raw``; a gap
longer than ``max_gap_s`` or a clock going backwards (server restart) restarts
the filter (velocity 0 until the next sample). ``tau`` trades noise for lag
(about ``tau``): white position noise sigma gives a velocity noise of
``a * sigma / dt * sqrt(2 / (2 - a))`` (0.018 m/s for 1 mm at 120 Hz, tau 0.05 s).

Staleness is age since the last *valid* sample (arrival clock): a body that
loses tracking keeps its last valid pose, is flagged ``tracking_valid=False``
and goes stale once its age passes the caller's limit.
"""
from __future__ import annotations

import math
from typing import Mapping, NamedTuple

import numpy as np

_NAN3 = (math.nan, math.nan, math.nan)
_ZERO3 = (0.0, 0.0, 0.0)
_RATE_EMA_GAIN = 0.1  # interval EMA gain: about ten samples of memory


def _array(values: tuple[float, ...]) -> np.ndarray:
    a = np.array(values, dtype=float)
    a.flags.writeable = False  # a view of an immutable snapshot
    return a


class BodyState(NamedTuple):
    """One rigid body, latest known; immutable. Times are seconds.

    ``stamp_s`` is the ``time.monotonic()`` arrival of the last valid sample
    (``-inf`` before the first), ``mocap_time_s`` that sample's Motive timestamp,
    ``seen_s`` the arrival of the last frame that carried the body at all.
    ``position``/``velocity``/``quaternion`` are plain tuples (NED metres, m/s,
    w-x-y-z); the ``*_ned``/``*_wxyz`` properties give them as read-only arrays.
    Tuples keep the ingest's per-body cost low: most of the 20 bodies updated per
    frame are never read before the next frame replaces them.
    """

    id: int
    name: str
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    stamp_s: float
    mocap_time_s: float
    frame_number: int
    tracking_valid: bool
    rate_hz: float
    seen_s: float

    @property
    def position_ned(self) -> np.ndarray:
        return _array(self.position)

    @property
    def velocity_ned(self) -> np.ndarray:
        return _array(self.velocity)

    @property
    def quaternion_wxyz(self) -> np.ndarray:
        return _array(self.quaternion)

    def age_s(self, now_s: float) -> float:
        """Seconds since the last valid sample arrived (inf if none yet)."""
        return now_s - self.stamp_s

    def why_stale(self) -> str:
        """Why the pose is old: the body is in the frames but not tracked (occluded markers, a pose the ingest
        found implausible), or not in them at all (an asset disabled or renamed in Motive, a stalled stream)."""
        return "in the frames, not tracked" if self.seen_s > self.stamp_s else "not in the frames"

    def is_stale(self, now_s: float, limit_s: float) -> bool:
        """True when the last valid sample is older than ``limit_s`` (or there is none)."""
        return now_s - self.stamp_s > limit_s

    @property
    def has_pose(self) -> bool:
        return self.stamp_s > -math.inf


def untracked_state(body_id: int, name: str) -> BodyState:
    """A defined body with no valid sample yet: NaN pose, infinitely stale."""
    return BodyState(body_id, name, _NAN3, _NAN3, (math.nan,) * 4, -math.inf, math.nan, -1, False, 0.0, -math.inf)


class BodyTrack:
    """Filter state of one rigid body (keyed by its NatNet id)."""

    __slots__ = ("tau_s", "max_gap_s", "_p", "_v", "_t", "_n", "_interval_s", "_state")

    def __init__(self, tau_s: float = 0.05, max_gap_s: float = 0.25):
        if tau_s < 0 or max_gap_s <= 0:
            raise ValueError("tau_s must be >= 0 and max_gap_s > 0")
        self.tau_s = tau_s
        self.max_gap_s = max_gap_s
        self._p: tuple[float, float, float] | None = None
        self._v = _ZERO3
        self._t = 0.0
        self._n = 0  # samples since the last (re)start
        self._interval_s = 0.0
        self._state: BodyState | None = None

    @property
    def state(self) -> BodyState | None:
        return self._state

    def update_valid(
        self,
        body_id: int,
        name: str,
        p: tuple[float, float, float],
        q_wxyz: tuple[float, float, float, float],
        mocap_time_s: float,
        arrival_s: float,
        frame_number: int,
    ) -> BodyState:
        """Fold in a valid sample (NED position, unit quaternion) and return the new state."""
        prev = self._p
        dt = mocap_time_s - self._t
        if prev is None or not (0.0 < dt <= self.max_gap_s):
            self._n = 1
            self._v = _ZERO3
            rate_hz = self._state.rate_hz if (self._state is not None and prev is not None) else 0.0
        else:
            inv = 1.0 / dt
            raw = ((p[0] - prev[0]) * inv, (p[1] - prev[1]) * inv, (p[2] - prev[2]) * inv)
            if self._n == 1:
                self._v = raw
                self._interval_s = dt
            else:
                a = dt / (self.tau_s + dt)
                v = self._v
                self._v = (v[0] + a * (raw[0] - v[0]), v[1] + a * (raw[1] - v[1]), v[2] + a * (raw[2] - v[2]))
                self._interval_s += _RATE_EMA_GAIN * (dt - self._interval_s)
            self._n += 1
            rate_hz = 1.0 / self._interval_s
        self._p = p
        self._t = mocap_time_s
        self._state = BodyState(
            body_id, name, p, self._v, q_wxyz, arrival_s, mocap_time_s, frame_number, True, rate_hz, arrival_s
        )
        return self._state

    def update_invalid(self, body_id: int, name: str, arrival_s: float, frame_number: int) -> BodyState:
        """The body was in a frame but not tracked: keep the last valid pose, flag it."""
        last = self._state
        if last is None:
            last = untracked_state(body_id, name)
        self._state = last._replace(frame_number=frame_number, tracking_valid=False, seen_s=arrival_s)
        return self._state

    def rename(self, name: str) -> None:
        """The body's id now carries another name (the filter is the same physical body)."""
        if self._state is not None and self._state.name != name:
            self._state = self._state._replace(name=name)


class MocapFrame(NamedTuple):
    """One accepted FRAMEOFDATA, as handed to frame listeners.

    ``bodies`` maps every named body to its state after this frame (bodies absent
    from the frame keep their older state). ``latency_s`` is the server-side
    latency (transmit minus camera exposure) when the server reports its clock.
    ``transmit_ticks`` is on the server's clock, comparable to the local clock only
    when the server runs on this host (the simulator, the benchmark).
    """

    frame_number: int
    arrival_s: float
    mocap_time_s: float
    latency_s: float | None
    bodies: Mapping[str, BodyState]
    models_changed: bool
    transmit_ticks: int | None = None  # server's transmit stamp, in ticks of its clock_hz
