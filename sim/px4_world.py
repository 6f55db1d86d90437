"""The herding world driven by real PX4: SIH flies the herder, the world blows the sheets, NatNet reports both.

:class:`Px4Runner` is a :class:`~sim.runner.WorldRunner` whose herder is PX4 SITL with SIH
(:mod:`sim.px4_sitl`): it starts PX4 from an installation (or attaches to one already running),
reads the herder's state from PX4's ground truth (its estimate where a build exposes none, and says
which), and feeds it to the world's downwash and to the NatNet server. The project's own vehicle
(``sim.vehicle``) is not used: the service flies PX4 exactly as in a lab (``sitl`` profile, MAVSDK on
``udpin://0.0.0.0:14540``), on the mocap pose it forwards.

Frames. SIH starts the vehicle at its local origin, on the floor. The arena puts that origin where the
herder waits before a mission (:func:`sim.runner.herder_start_ned`), so the ground truth maps to the
arena by one offset; PX4's own estimate, once it fuses the forwarded mocap, is already in the arena's
frame (the mocap frame is PX4's local frame, as in a lab).

PX4 runs at its own pace (lockstep): :attr:`Px4Runner.real_time_factor` compares its clock with ours;
the world and the mocap run on ours, so a PX4 slower than real time is logged.
"""
from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planning.scenario import Scenario
from sim.control import CommandRefused
from sim.px4_sitl import (
    GroundTruthReader,
    Px4Ports,
    Px4Sitl,
    coupled_world_parameters,
    resolve_installation,
)
from sim.runner import HerderState, SimConfig, WorldRunner, herder_start_ned

log = logging.getLogger(__name__)

# No state from PX4 this long: it has stopped, and the herder is reported as not tracked. A shorter silence is a
# busy machine's: SIH's physics paused with PX4, and a mocap still sees the vehicle where it is.
STALE_AFTER_S = 2.0
SLOW_RTF = 0.9  # PX4's real-time factor below this is worth a warning


@dataclass(frozen=True)
class Px4Options:
    """Which PX4 to run and how. ``installation`` None: attach to a PX4 SITL already running (``instance``)."""

    installation: Path | str | None
    instance: int | None = 0  # None: the first free one (tests); PX4's ports shift with it
    parameters: dict[str, float] = field(default_factory=dict)  # on top of the lab and SIH-herder sets
    log_file: Path | None = None  # PX4's console; None: px4.log in its working directory
    cache_dir: Path | None = None  # where a tarball is unpacked; None: ~/.cache/herding-gcs/px4


class Px4Runner(WorldRunner):
    """The world and the NatNet server around PX4 SITL; ``await start()`` / ``await stop()``.

    The mocap PX4 flies on is a lab's: the ``realistic`` profile's noise and latency (drawn for the seed)
    unless ``SimConfig.noise_m`` / ``latency_s`` say otherwise, whatever profile the sheets' world is.
    """

    MOCAP_PROFILE = "realistic"

    def __init__(self, scenario: Scenario, config: SimConfig = SimConfig(),  # noqa: B008 - frozen, as SimRunner's
                 px4: Px4Options = Px4Options(None)):
        super().__init__(scenario, config)
        self.options = px4
        start, _ = herder_start_ned(scenario, config.herder_start_behind_m)
        self.herder_start_ned = start
        self.parameters = {**coupled_world_parameters(), "MIS_TAKEOFF_ALT": scenario.herder.flight_height_m,
                           **px4.parameters}
        self.px4: Px4Sitl | None = None
        if px4.installation is not None:
            self.px4 = Px4Sitl(resolve_installation(px4.installation, px4.cache_dir), parameters=self.parameters,
                               instance=px4.instance, log_file=px4.log_file)
        self.reader = GroundTruthReader(Px4Ports(px4.instance or 0))
        self._last_rtf_warning_s = -1e9

    @property
    def ports(self) -> Px4Ports:
        return self.px4.ports if self.px4 is not None else self.reader.ports

    @property
    def real_time_factor(self) -> float | None:
        return self.reader.real_time_factor

    def herder_state(self) -> HerderState:
        state = self.reader.truth
        if state is None:
            return HerderState(self.herder_start_ned.copy(), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), 0.0, False)
        position = state.position_ned + (self.herder_start_ned if self.reader.source == self.reader.GROUND_TRUTH
                                         else 0.0)
        tracked = time.monotonic() - state.received_s < STALE_AFTER_S
        return HerderState(position, state.attitude_wxyz, state.acceleration_ned, state.thrust_n, tracked)

    def _reset_herder(self) -> str:
        if self.reader.armed:
            raise CommandRefused("PX4 is armed: land it (it disarms on the ground) before a reset")
        p = self.herder_state().position_ned
        return f"herder where PX4 landed it, N {p[0]:.2f} E {p[1]:.2f} (SIH's vehicle cannot be picked up)"

    def _step_herder(self, dt_s: float) -> None:
        rtf = self.reader.real_time_factor
        now = time.monotonic()
        if rtf is not None and rtf < SLOW_RTF and now - self._last_rtf_warning_s > 10.0:
            self._last_rtf_warning_s = now
            log.warning("PX4 runs at %.2f x real time (the machine is busy): the world and the mocap keep real time",
                        rtf)

    async def _start_herder(self) -> None:
        if self.px4 is not None:
            await asyncio.to_thread(self.px4.start)
            self.reader.ports = self.px4.ports
        try:
            await self.reader.start()
            await self.reader.wait_for_truth()
        except BaseException:
            await self._stop_herder()
            raise
        log.info("herder pose from PX4's %s", self.reader.source)

    async def _stop_herder(self) -> None:
        await self.reader.stop()
        if self.px4 is not None:
            await asyncio.to_thread(self.px4.stop)

    def describe_herder(self) -> str:
        ports = self.ports
        return (f"PX4 SITL instance {ports.instance} (offboard link {ports.offboard_local} -> {ports.offboard_remote}: "
                f"MAVSDK {ports.service_url}), herder pose from its {self.reader.source}, herder start "
                f"{np.round(self.herder_start_ned, 3).tolist()}")

    def status_line(self) -> str:
        """One line: time, PX4's mode and arming, herder and target, PX4's real-time factor, mocap clients."""
        rtf = self.reader.real_time_factor
        source = "truth" if self.reader.source == self.reader.GROUND_TRUTH else "estimate"
        return (f"t={self.time_s:7.1f}s PX4 {self.reader.mode:<8} {'ARMED' if self.reader.armed else 'disarmed':<8} "
                f"{self._world_status()}  ({source}, real time x{'?' if rtf is None else f'{rtf:.2f}'})  "
                f"mocap clients {len(self.natnet.clients)}")
