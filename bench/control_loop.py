"""Control-loop benchmark: mocap-to-setpoint latency and setpoint interval jitter, over real UDP.

The simulator runs on its own thread (sim.thread.SimThread); the service runs a whole mission of the
thesis experiment scenario against it. Two figures, against the issue's targets:

* control latency: from the setpoint's instant on the control clock (the instant the target's and the
  herder's mocap states are extrapolated to, gcs.mission.Mission._control_ticks; the setpoint is computed
  COMPUTE_LEAD_S before it) to the setpoint being handed to MAVSDK (the mission's latency log): p50, p99,
  max; target p99 <= 2 ms. Beside it, the extrapolation's lead: the setpoint's instant minus the latest
  mocap sample's arrival (at 120 Hz: up to one frame, 8.3 ms, plus the compute lead);
* the interval between fresh setpoints as they arrive at the simulator's vehicle (MAVSDK's own
  20 Hz re-sends of an unchanged setpoint are not counted; sim.setpoint_timing, while in OFFBOARD):
  deviation from the nominal 20 ms at 50 Hz, p50 and p99; target p99 <= 5 ms; and the same at the
  hand-off to MAVSDK, which tells the service's part from the transport's and the simulator's. Its p99.9
  and max over the whole stream are the mission's constant holds (the waiting point, the landing spot:
  MAVSDK re-sends them, and they are not fresh), so they are printed again for the herding phase alone.

The peer for the interval is the nominal period itself (a perfect clock), and the frame-driven loop this
clock replaced (issue 13 measured its p99 deviation at 5.9-6.5 ms and its frame-arrival-to-setpoint p99 at
1.3-2.4 ms at 120 Hz mocap); for the latency, the mocap frame period.

    .venv/bin/python bench/control_loop.py [--rate-hz 50] [--mocap-hz 120] [--seconds 0 (whole mission)]
                                           [--simulator process|thread]
"""
from __future__ import annotations

import argparse
import asyncio
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from gcs.config import ServiceSettings
from gcs.mission import COMPUTE_LEAD_S, MissionRequest, Phase
from gcs.service import HerdingService
from herd.simulator import (
    UdpSimControl,
    connect_when_ready,
    sim_profile,
    start_simulator,
    stop_simulator,
)
from planning.scenario import Scenario
from sim.ports import SimPorts
from sim.runner import SimConfig
from sim.thread import SimThread

ROOT = Path(__file__).resolve().parents[1]


def percentiles(values_ms: np.ndarray) -> str:
    p50, p99 = np.percentile(values_ms, [50, 99])
    return f"p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {values_ms.max():.3f} ms (n = {len(values_ms)})"


async def main_async(args) -> None:
    scenario_path = ROOT / "scenarios" / "thesis_experiment.json"
    scenario = Scenario.model_validate_json(scenario_path.read_text())
    ports, control_port = SimPorts.free_with_control()
    sim = proc = None
    if args.simulator == "thread":
        sim = SimThread(scenario, SimConfig(mavlink_port=ports.mavlink, gcs_port=ports.gcs,
                                            natnet_command_port=ports.natnet_command,
                                            natnet_data_port=ports.natnet_data, natnet_rate_hz=args.mocap_hz)).start()
    else:
        log_dir = Path(tempfile.mkdtemp(prefix="bench-control-loop-"))
        proc = start_simulator(scenario_path, ports, log_dir / "sim.log", control_port=control_port,
                               extra=["--natnet-rate-hz", str(args.mocap_hz)], die_with_parent=True)
        if args.sim_nice is not None:  # a flight controller has a CPU of its own; here it shares two with others
            try:
                os.setpriority(os.PRIO_PROCESS, proc.pid, args.sim_nice)
            except OSError as exc:
                print(f"the simulator stays at nice 0 ({exc})")
    data_dir = Path(tempfile.mkdtemp(prefix="bench-control-loop-data-"))
    service = HerdingService(ServiceSettings(profile="sim", data_dir=data_dir, control_nice=args.control_nice),
                             profile=sim_profile(ports, setpoint_rate_hz=args.rate_hz))
    nominal_ms = 1e3 / args.rate_hz
    try:
        if proc is not None:
            await connect_when_ready(service, proc)
        else:
            await service.start()
        record = await service.start_mission(MissionRequest(scenario))
        herding = asyncio.create_task(herding_window(record))
        if args.seconds > 0:
            await asyncio.sleep(args.seconds)
            record.mission.stop()
        outcome = await record.task
        herd_from, herd_to = await herding
        print(f"mission ended {outcome.phase.value}: {outcome.reason}")
        if not record.mission.latency_log:
            print("no setpoints were streamed (the mission ended before offboard): run longer")
            return
        pairs = np.array(list(record.mission.latency_log))
        latency_ms = (pairs[:, 1] - pairs[:, 0]) * 1e3
        # at the vehicle: fresh setpoints while in OFFBOARD (sim.setpoint_timing), over the whole stream, and
        # while herding alone: before and after it the mission holds a constant setpoint at times (the waiting
        # point, the landing spot), which MAVSDK re-sends and the vehicle does not count as fresh.
        async def vehicle_timing(from_s=None, to_s=None) -> dict:
            window = {"from_s": -math.inf if from_s is None else from_s, "to_s": math.inf if to_s is None else to_s}
            if sim is not None:
                return sim.call(lambda: sim.runner.vehicle.fresh_setpoints.summary(nominal_s=nominal_ms / 1e3,
                                                                                    **window))
            return await UdpSimControl(control_port).setpoint_timing(from_s, to_s, nominal_s=nominal_ms / 1e3)
        at_vehicle = await vehicle_timing()
        while_herding = await vehicle_timing(herd_from, herd_to) if herd_from is not None else None
        print(f"\nsetpoint rate {args.rate_hz:g} Hz, mocap {args.mocap_hz:g} Hz, simulator in a {args.simulator}"
              f"{'' if args.sim_nice is None or sim is not None else f' at nice {args.sim_nice}'}, control_nice "
              f"{args.control_nice}; "
              f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs\n")
        print("| figure | value | target | ratio to target |")
        print("|---|---|---|---|")
        p99_lat = float(np.percentile(latency_ms, 99))
        p99_dev = float(at_vehicle["deviation_p99_s"]) * 1e3
        print(f"| control tick -> setpoint handed to MAVSDK | {percentiles(latency_ms)} | p99 <= 2 ms | "
              f"{p99_lat / 2.0:.2f} |")
        print(f"| fresh setpoint interval at the vehicle, whole stream (a setpoint held constant, at the waiting "
              f"point or the landing spot, is not fresh: its p99.9 and max are those holds) | p50 "
              f"{at_vehicle['p50_s'] * 1e3:.2f} ms, p99 "
              f"{at_vehicle['p99_s'] * 1e3:.2f} ms, p99.9 {at_vehicle['p999_s'] * 1e3:.2f} ms, max "
              f"{at_vehicle['max_s'] * 1e3:.2f} ms (n = {at_vehicle['n']}) | {nominal_ms:.1f} ms | - |")
        if while_herding and while_herding.get("n"):
            print(f"| the same while herding | p50 {while_herding['p50_s'] * 1e3:.2f} ms, p99 "
                  f"{while_herding['p99_s'] * 1e3:.2f} ms, p99.9 {while_herding['p999_s'] * 1e3:.2f} ms, max "
                  f"{while_herding['max_s'] * 1e3:.2f} ms (n = {while_herding['n']}) | {nominal_ms:.1f} ms | - |")
        handoff_ms = np.diff(pairs[:, 1]) * 1e3
        handoff_ms = handoff_ms[handoff_ms < 10 * nominal_ms]  # the streaming phases, not the gaps between them
        handoff_dev_ms = np.abs(handoff_ms - nominal_ms)
        print(f"| interval deviation from {nominal_ms:.0f} ms at the hand-off to MAVSDK | "
              f"{percentiles(handoff_dev_ms)} | - | - |")
        print(f"| interval deviation from {nominal_ms:.0f} ms at the vehicle | p50 "
              f"{at_vehicle['deviation_p50_s'] * 1e3:.3f} ms, p99 {p99_dev:.3f} ms | p99 <= 5 ms | "
              f"{p99_dev / 5.0:.2f} |")
        ages_ms = np.array([age for _, age in list(record.mission.frame_age_log)]) * 1e3
        print(f"| extrapolation lead: setpoint instant - latest mocap sample's arrival | {percentiles(ages_ms)} "
              f"| <= {1e3 / args.mocap_hz:.1f} ms + {COMPUTE_LEAD_S * 1e3:.0f} ms compute lead + transport | - |")
        print(f"\nagainst the frame-driven loop of issue 13 (p99 deviation 5.9 ms; frame arrival -> setpoint p99 "
              f"1.3 ms at best): deviation {p99_dev / 5.9:.2f}x, latency {p99_lat / 1.3:.2f}x (its latency was the "
              "age of the frame it used; here the inputs are extrapolated to the setpoint's instant, and the latency "
              "is how late the hand-off is after it)")
    finally:
        await service.stop()
        if sim is not None:
            sim.stop()
        if proc is not None:
            stop_simulator(proc)


async def herding_window(record) -> tuple[float | None, float | None]:
    """The monotonic instants the mission entered and left its herding phase (None if it never herded)."""
    start = None
    while not record.task.done():
        if record.phase == Phase.HERDING and start is None:
            start = time.monotonic()
        elif start is not None and record.phase != Phase.HERDING:
            return start, time.monotonic()
        await asyncio.sleep(0.02)
    return start, (None if start is None else time.monotonic())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rate-hz", type=float, default=50.0, help="setpoint rate, Hz")
    ap.add_argument("--mocap-hz", type=float, default=120.0, help="simulated mocap frame rate, Hz")
    ap.add_argument("--seconds", type=float, default=0.0, help="stop the mission after this long (0: whole mission)")
    ap.add_argument("--simulator", choices=("process", "thread"), default="process",
                    help="the simulator in a process of its own (as under herd serve, and as PX4 is), or in a thread "
                         "of this one (it then shares the interpreter lock with the control loop)")
    ap.add_argument("--control-nice", type=int, default=None,
                    help="the service's control_nice setting (e.g. -10; needs root or CAP_SYS_NICE)")
    ap.add_argument("--sim-nice", type=int, default=None,
                    help="the simulator process's niceness (e.g. -10: ahead of other load, as a flight controller on "
                         "its own CPU would be; needs root or CAP_SYS_NICE)")
    asyncio.run(main_async(ap.parse_args()))


if __name__ == "__main__":
    main()
