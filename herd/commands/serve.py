"""``herd serve``: the service with its REST API and web client, on uvicorn.

In the ``sim`` profile it first starts the embedded simulator itself, as ``herd demo`` does (a subprocess
on free loopback ports, with its own control port so ``POST /api/v1/sim/reset`` can put the sheets and
the herder back), unless ``--no-simulator`` says one is already running on the profile's ports. In the
``sitl`` profile, ``--px4 PATH`` starts real PX4 SITL and the herding world around it the same way
(``herd sim --vehicle px4``, NatNet on the profile's mocap port; docs/px4.md).
``--foxglove-port`` adds a live Foxglove WebSocket server (:mod:`herd.foxglove_live`).
"""
from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer


class ProfileChoice(str, Enum):
    """gcs.config.ProfileName's values: importing gcs.config here would slow every `herd` command's start."""

    sim = "sim"
    sitl = "sitl"
    lab = "lab"


def serve(
    profile: Annotated[Optional[ProfileChoice], typer.Option(
        help="Vehicle and mocap profile: sim (the embedded simulator, started here), sitl (PX4 SITL on "
             "udpin://0.0.0.0:14540), lab (the URL in the config file). Default: the config's (sim).")] = None,
    host: Annotated[Optional[str], typer.Option(
        help="Address to bind the HTTP server to (loopback unless you mean it). Default: api_host (127.0.0.1).")]
    = None,
    port: Annotated[Optional[int], typer.Option(help="HTTP port. Default: api_port (8000).")] = None,
    scenario: Annotated[Optional[Path], typer.Option(
        help="Site scenario (arena, rigid-body names, default goal); default: the config's.")] = None,
    simulator: Annotated[bool, typer.Option(
        "--simulator/--no-simulator",
        help="In the sim profile, start the embedded simulator on free loopback ports (default); "
             "--no-simulator connects to one you run yourself (herd sim) on the profile's ports.")] = True,
    seed: Annotated[int, typer.Option(help="The simulator's seed (sheet parameters, turbulence).")] = 0,
    px4: Annotated[Optional[Path], typer.Option(
        help="In the sitl profile, start PX4 SITL with SIH from this installation (directory or .tar.gz) and the "
             "herding world around it (herd sim --vehicle px4; PX4's ports are fixed, so one per machine). "
             "Default: connect to a PX4 and a mocap already running.")] = None,
    foxglove_port: Annotated[Optional[int], typer.Option(
        help="Also run a Foxglove WebSocket server on this port (same host), publishing live the topics of "
             "the MCAP export; open ws://HOST:PORT in Foxglove, with docs/foxglove-layout.json.")] = None,
) -> None:
    """Run the service with its REST API and web client (FastAPI on uvicorn)."""
    import uvicorn

    from api.app import Companion, create_app
    from api.auth import load_or_create_token
    from gcs.config import ServiceSettings
    from gcs.service import HerdingService

    overrides: dict = {}
    if profile is not None:
        overrides["profile"] = profile.value
    if scenario is not None:
        overrides["scenario"] = scenario
    settings = ServiceSettings(**overrides)
    host = settings.api_host if host is None else host
    port = settings.api_port if port is None else port
    token, where = load_or_create_token(settings.data_dir, settings.api_token)
    sim_process = None
    if settings.profile == "sim" and simulator:
        from herd.simulator import UdpSimControl, sim_profile, start_simulator
        from sim.ports import SimPorts

        ports, control_port = SimPorts.free_with_control()
        log_file = settings.data_dir / "sim.log"
        sim_process = start_simulator(settings.scenario, ports, log_file, seed=seed, control_port=control_port,
                                      die_with_parent=True)
        service = HerdingService(settings, profile=sim_profile(ports, settings.profiles["sim"]),
                                 sim_control=UdpSimControl(control_port))
        typer.echo(f"herd serve: started the embedded simulator (pid {sim_process.pid}) for {settings.scenario}: "
                   f"MAVLink 127.0.0.1:{ports.mavlink} -> {ports.gcs}, NatNet 127.0.0.1:{ports.natnet_command}/"
                   f"{ports.natnet_data}, control 127.0.0.1:{control_port}; its log: {log_file}")
    elif settings.profile == "sitl" and px4 is not None:
        from herd.simulator import UdpSimControl, free_udp_port, start_px4_world

        control_port = free_udp_port()
        log_file = settings.data_dir / "world.log"
        sim_process = start_px4_world(settings.scenario, px4, settings.profiles["sitl"].mocap.command_port, log_file,
                                      seed=seed, control_port=control_port)
        service = HerdingService(settings, sim_control=UdpSimControl(control_port))
        typer.echo(f"herd serve: started PX4 SITL ({px4}) and the herding world around it (pid {sim_process.pid}) "
                   f"for {settings.scenario}; their logs: {log_file}, {log_file.with_name('px4.log')}")
    elif px4 is not None:
        raise typer.BadParameter("--px4 starts PX4 SITL for the sitl profile: add --profile sitl")
    else:
        service = HerdingService(settings)
    link, mocap = service.profile.vehicle, service.profile.mocap
    typer.echo(f"herd serve: profile {settings.profile}, vehicle {link.url}, mocap {mocap.server_host}:"
               f"{mocap.command_port}")
    companions: list[Companion] = []
    if foxglove_port is not None:
        from herd.foxglove_live import foxglove_live

        companions.append(foxglove_live(host, foxglove_port))
        typer.echo(f"herd serve: Foxglove live on ws://{host}:{foxglove_port} (layout: docs/foxglove-layout.json)")
    typer.echo(f"web client http://{host}:{port}/  API http://{host}:{port}/api/v1  docs http://{host}:{port}/docs  "
               f"(token: {where})")
    app_ = create_app(settings, service=service, api_token=token, companions=companions)
    try:
        uvicorn.run(app_, host=host, port=port, log_level="info")
    finally:
        if sim_process is not None:
            from herd.simulator import stop_simulator

            stop_simulator(sim_process)
            typer.echo("herd serve: simulator stopped")
