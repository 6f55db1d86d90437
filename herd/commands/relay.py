"""``herd relay``: forward the herder's mocap pose to PX4 from a process of its own, so it outlives the service.

PX4 flying on mocap has no other position source. When the service forwards the pose itself and then
crashes, PX4's offboard-loss LAND descends on an estimate that nothing feeds, then blind, and stays armed
on the floor until the mocap comes back (docs/px4.md). With the relay running, PX4 lands on a live
estimate and disarms by itself: 5.7-8.1 s after the kill in 25 of 25 SITL flights.

It reads the mocap with the service's own NatNet client and settings and forwards with the service's own
loop (:class:`gcs.forwarding.MocapForwarder`), over the profile's ``vehicle.relay_url``: a MAVLink link
of its own (PX4 SITL: the onboard-payload link, ``udpin://0.0.0.0:14030``; a lab: a second telemetry
port or a MAVLink router endpoint). Run the service with ``vehicle.forward_mocap = false`` beside it,
so that PX4 gets each pose once. It prints one line every ``--report-period`` seconds; Ctrl-C stops it.
"""
from __future__ import annotations

import asyncio
import contextlib
import signal
import time
from enum import Enum
from typing import TYPE_CHECKING, Annotated, Any, Optional

import typer

if TYPE_CHECKING:
    from gcs.config import ServiceSettings, VehicleLinkSettings

RETRY_S = 2.0  # between attempts to reach the vehicle (as the service retries)


class RelayProfile(str, Enum):
    sitl = "sitl"
    lab = "lab"


def relay(
    profile: Annotated[Optional[RelayProfile], typer.Option(
        help="Settings profile whose mocap and vehicle the relay uses (sitl, lab). Default: the config's.")] = None,
    vehicle: Annotated[Optional[str], typer.Option(
        metavar="URL", help="MAVSDK URL of the relay's own link to PX4. Default: the profile's vehicle.relay_url.")]
    = None,
    body: Annotated[Optional[str], typer.Option(help="Rigid body to forward. Default: herder_body (herder).")] = None,
    report_period_s: Annotated[float, typer.Option("--report-period", metavar="S", min=0.1,
                                                   help="Seconds between status lines.")] = 5.0,
) -> None:
    """Forward the herder's mocap pose to PX4 apart from the service (PX4 keeps its estimate if the service dies)."""
    from gcs.config import ServiceSettings

    overrides: dict[str, Any] = {} if profile is None else {"profile": profile.value}
    settings = ServiceSettings(**overrides)
    link_settings = settings.active.vehicle
    url = vehicle or link_settings.relay_url
    if url is None:
        raise typer.BadParameter(
            f"the {settings.profile} profile has no vehicle.relay_url: give the relay a MAVLink link of its own "
            "(--vehicle URL: a second telemetry port, or a MAVLink router endpoint); the service holds its own")
    if url == link_settings.url:
        raise typer.BadParameter(f"{url} is the service's own link: the relay needs a link of its own")
    asyncio.run(_relay(settings, link_settings.model_copy(update={"url": url, "forward_mocap": True}),
                       body or settings.herder_body, report_period_s))


async def _relay(settings: "ServiceSettings", link_settings: "VehicleLinkSettings", body: str,
                 report_period_s: float) -> None:
    from gcs.forwarding import FORWARD_STALE_AFTER_S, MocapForwarder
    from gcs.link import VehicleLink, VehicleLinkError
    from telemetry.mocap.client import MocapClient

    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    mocap = MocapClient(settings.active.mocap)
    link = VehicleLink(link_settings)
    forwarder = MocapForwarder(link, mocap, link_settings, lambda: body)
    link.on_connection_change = lambda connected: None if connected else forwarder.link_lost()
    await mocap.start()
    try:
        while True:
            try:
                await link.connect()
                break
            except VehicleLinkError as exc:
                typer.echo(f"herd relay: {exc}; retrying in {RETRY_S:g} s", err=True)
                await link.close()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), RETRY_S)  # a URL that cannot open fails at once
                if stop.is_set():
                    return
        typer.echo(f"herd relay: forwarding {body!r} from NatNet {settings.active.mocap.server_host}:"
                   f"{settings.active.mocap.command_port} to PX4 over {link_settings.url} at "
                   f"{link_settings.mocap_forward_rate_hz:g} Hz", err=True)
        task = asyncio.create_task(forwarder.run(), name="mocap-forward")
        last_count, last_s = 0, time.monotonic()
        while not stop.is_set():
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), report_period_s)
            now = time.monotonic()
            rate = (forwarder.forwarded - last_count) / (now - last_s)
            tracked = body in mocap.bodies and not mocap.body(body).is_stale(now, FORWARD_STALE_AFTER_S)
            typer.echo(f"herd relay: {forwarder.forwarded} poses forwarded, {rate:.0f} Hz; {body} "
                       f"{'tracked' if tracked else 'NOT TRACKED'}; vehicle link "
                       f"{'up' if link.state.connected else 'LOST'}", err=True)
            last_count, last_s = forwarder.forwarded, now
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
    finally:
        await link.close()
        await mocap.stop()
