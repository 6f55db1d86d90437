"""The herder's mocap pose to PX4 (external vision), at a fixed rate: the service's task, or ``herd relay``'s.

PX4 on mocap has no other position or height source, so whatever forwards the pose keeps the vehicle's
estimate alive. Run in the service, it dies with the service: PX4's offboard-loss LAND then descends on an
estimate that nothing feeds, gives it up a few seconds later (a second failsafe, a blind descent), and,
with no position to detect its landing by, stays armed on the floor for 14 s or more (measured:
``docs/px4.md``). ``herd relay`` runs the same loop as a process of its own, on a MAVLink link of its own,
so a service that crashes leaves PX4 landing on a live estimate and disarming by itself.
"""
from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable

from gcs.config import VehicleLinkSettings
from gcs.link import VehicleLink, VehicleLinkError
from telemetry.mocap.client import MocapClient

log = logging.getLogger(__name__)

#: A pose older than this is not forwarded: PX4 would fuse a stale position as a current one.
FORWARD_STALE_AFTER_S = 0.1


class MocapForwarder:
    """Forward ``body()``'s mocap pose over ``link`` at ``settings.mocap_forward_rate_hz`` until cancelled.

    Before the first pose on each connection, PX4 gets a global origin if it has none
    (``settings.global_origin``): call :meth:`link_lost` when the link goes, since a vehicle that comes
    back may have rebooted."""

    def __init__(self, link: VehicleLink, mocap: MocapClient, settings: VehicleLinkSettings,
                 body: Callable[[], str]) -> None:
        self.link, self.mocap, self.settings, self.body = link, mocap, settings, body
        self.forwarded = 0  # poses handed to the link
        self._origin_pending = True

    def link_lost(self) -> None:
        self._origin_pending = True

    async def run(self) -> None:
        period = 1.0 / self.settings.mocap_forward_rate_hz
        while True:
            await asyncio.sleep(period)
            if not self.link.state.connected:
                continue
            if self._origin_pending and self.settings.global_origin is not None:
                try:
                    if await self.link.ensure_global_origin(*self.settings.global_origin):
                        log.info("gave PX4's estimator the global origin %s (it had none)", self.settings.global_origin)
                    self._origin_pending = False
                except VehicleLinkError as exc:
                    log.warning("%s; retrying", exc)
                    continue
            name = self.body()
            if name not in self.mocap.bodies:
                continue
            body = self.mocap.body(name)
            if body.is_stale(time.monotonic(), FORWARD_STALE_AFTER_S):
                continue
            try:
                await self.link.forward_mocap(body.position_ned, body.quaternion_wxyz, body.velocity_ned)
                self.forwarded += 1
            except Exception:
                log.exception("mocap forwarding failed")
