"""Real PX4 in the loop: the herding mission, position hold, take-off and offboard loss, measured.

Each flight runs real PX4 SITL with SIH (``$HERD_PX4_SITL`` or ``--px4``) in a private network
namespace (root), with the lab's parameters (``sim.px4_sitl.lab_parameters``), the coupled herding
world and the service in its ``sitl`` profile, on forwarded mocap with Motive-like noise and latency.

    herding    the thesis experiment, N seeds: outcome, RMS, untargeted sheets' largest displacement;
               peer: the same missions flown against the project's simulated vehicle (``herd demo``'s)
    hold       a hover point held in offboard at the default herding height (``--height-m``): error RMS
               (truth - setpoint); goal 5 cm
    tracking   a moving setpoint as the herding law sends it (a 0.5 m, 4 s sine across the arena, position
               with velocity feed-forward, acceleration folded in at MPC_XY_VEL_P_ACC): error RMS, gain and
               delay of the response, the residual; peer: the project's simulated vehicle (sim/quadrotor.py)
    takeoff    MIS_TAKEOFF_ALT = the default herding height (0.6 m; ``--height-m``): when and where PX4
               leaves TAKEOFF, the height after
    loss       ``herd serve`` SIGKILLed mid-herding: PX4's modes, time to land, highest point;
               with the lab's failsafe parameters and, for comparison, with PX4's defaults

``--load N`` runs N CPU-bound processes beside the flights (CI has 2 cores) and prints PX4's
real-time factor. Prints its figures; exit status 1 when a goal is missed.
"""
from __future__ import annotations

import argparse
import asyncio
import multiprocessing
import os
import re
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import numpy as np  # noqa: E402

from planning.scenario import DEFAULT_FLIGHT_HEIGHT_M  # noqa: E402

from support.px4 import (  # noqa: E402
    HOW_TO_GET_PX4,
    Px4Stack,
    fly_mission,
    hold_position,
    kill_service_mid_herding,
    px4_installation,
    run_in_private_netns,
)

PX4_FAILSAFE_DEFAULTS = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0, "NAV_RCL_ACT": 2, "COM_RCL_EXCEPT": 0}
MEASURES = ("takeoff", "hold", "tracking", "loss", "herding")
GOALS = {"rms_m": 0.12, "sheet_m": 0.02, "hold_rms_m": 0.05, "land_s": 5.0, "climb_m": 0.3}


def _burn() -> None:
    while True:
        pass


def herding(installation: Path, work: Path, seeds: list[int], parameters: dict[str, float], peer: bool = True) -> bool:
    print(f"herding: the thesis experiment through real PX4, seeds {seeds}")
    ok = True
    rms_all = []
    for seed in seeds:
        async def flight(seed=seed):
            stack = await Px4Stack(installation, work / f"herding-{seed}", seed=seed, parameters=parameters).start()
            try:
                return await fly_mission(stack), stack.real_time_factor
            finally:
                await stack.stop()
        t0 = time.monotonic()
        result, rtf = run_in_private_netns(flight)
        score = result.score
        sheet = max([score.max_sheet_displacement_m or 0.0, *result.sheet_moved_m.values()])
        rms = score.rms_error_m if score is not None and score.rms_error_m is not None else float("inf")
        rms_all.append(rms)
        good = result.phase == "done" and rms <= GOALS["rms_m"] and sheet <= GOALS["sheet_m"]
        landing = _landing_miss_m(result)
        ok &= good
        print(f"  seed {seed}: {result.phase} ({result.reason}), RMS {rms:.3f} m, time to goal "
              f"{score.time_to_goal_tolerance_s}, largest untargeted displacement {sheet * 100:.1f} cm "
              f"(mocap {100 * (score.max_sheet_displacement_m or 0):.1f}, truth "
              f"{100 * max(result.sheet_moved_m.values()):.1f}), landed {landing} from the landing spot, "
              f"PX4 real time x{rtf:.2f}, "
              f"{time.monotonic() - t0:.0f} s  {'ok' if good else 'MISSED'}")
    print(f"  RMS over seeds: mean {np.mean(rms_all):.3f} m, worst {max(rms_all):.3f} m (goal {GOALS['rms_m']} m)")
    peer = _peer_rms(seeds, work) if peer else []
    if peer:
        print(f"  peer, the project's simulated vehicle: RMS mean {np.mean(peer):.3f} m; PX4 / peer "
              f"{np.mean(rms_all) / np.mean(peer):.2f}")
    return ok


def _landing_miss_m(result) -> str:
    """How far from the landing spot the mission chose the herder came to rest (its last sample), in words."""
    spot = next((re.search(r"landing spot \(([-\d.]+), ([-\d.]+)\)", e.message) for e in result.events
                 if "landing spot (" in e.message), None)
    if spot is None or result.last_herder_xy is None:
        return "? m"
    x, y = float(spot.group(1)), float(spot.group(2))
    return f"{np.hypot(result.last_herder_xy[0] - x, result.last_herder_xy[1] - y):.2f} m"


def _peer_rms(seeds: list[int], work: Path) -> list[float]:
    from herd.demo import fly_demo

    root = Path(__file__).resolve().parents[1]
    out = []
    for seed in seeds:
        result = asyncio.run(fly_demo(root / "scenarios" / "thesis_experiment.json", work / f"peer-{seed}",
                                      seed=seed, echo=lambda *_: None, data_dir=work / f"peer-{seed}" / "data"))
        if result.score is not None and result.score.rms_error_m is not None:
            out.append(result.score.rms_error_m)
    return out


def hold(installation: Path, work: Path, height_m: float) -> bool:
    async def measure(stack):
        return await hold_position(stack, height_m), stack.real_time_factor
    held, rtf = _flight_on_control_loop(installation, work / "hold", measure)
    errors, setpoint = held.errors, held.setpoint
    rms_axes = np.sqrt((errors ** 2).mean(axis=0))
    rms_h = float(np.sqrt((errors[:, :2] ** 2).sum(axis=1).mean()))
    rms_3d = float(np.sqrt((errors ** 2).sum(axis=1).mean()))
    good = rms_3d <= GOALS["hold_rms_m"]
    print(f"hold at {np.round(setpoint, 2).tolist()} for {len(errors) / 50:.0f} s on forwarded mocap: RMS "
          f"N {rms_axes[0] * 100:.1f} E {rms_axes[1] * 100:.1f} D {rms_axes[2] * 100:.1f} cm, horizontal "
          f"{rms_h * 100:.1f} cm, 3-D {rms_3d * 100:.1f} cm, max {np.abs(errors).max() * 100:.1f} cm "
          f"(goal {GOALS['hold_rms_m'] * 100:.0f} cm), PX4 real time x{rtf:.2f}  {'ok' if good else 'MISSED'}")
    print(f"  then offboard stopped (Hold), Land 2 s later: touched down {held.landing_offset_m * 100:.1f} cm from the "
          f"held point, at most {held.landing_excursion_m * 100:.1f} cm away on the way")
    return good


TRACK_AMPLITUDE_M, TRACK_PERIOD_S = 0.5, 4.0  # 0.79 m/s and 1.2 m/s^2 at most: a herding bend's
TRACK_LEAD_S = 2.0  # the centre held before the sine starts
TRACK_SETTLE_S = 2.0  # the start's transient, not measured
TRACK_MEASURE_S = 12.0  # three periods measured
TRACK_WINDOW_S = (TRACK_LEAD_S + TRACK_SETTLE_S, TRACK_LEAD_S + TRACK_SETTLE_S + TRACK_MEASURE_S)


def sine_setpoint(t_s: float, centre_ned: np.ndarray, velocity_gain_1_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The tracking probe's setpoint at ``t_s``: east offset A sin(w t) after the lead-in, with the herding
    law's feed-forward (velocity plus acceleration / K_v, gcs.controller)."""
    w = 2.0 * np.pi / TRACK_PERIOD_S
    t = max(t_s - TRACK_LEAD_S, 0.0)
    started = t_s > TRACK_LEAD_S
    east = TRACK_AMPLITUDE_M * np.sin(w * t)
    v = TRACK_AMPLITUDE_M * w * np.cos(w * t) if started else 0.0
    a = -TRACK_AMPLITUDE_M * w * w * np.sin(w * t)
    return centre_ned + [0.0, east, 0.0], np.array([0.0, v + a / velocity_gain_1_s, 0.0])


def fit_response(t_s: np.ndarray, east_m: np.ndarray, north_m: np.ndarray, centre_ned: np.ndarray) -> dict[str, float]:
    """How the vehicle followed the sine, from its true east offset over the measured window: the error
    RMS against the setpoint, the gain and delay of the fitted sine, what the fit leaves, and the
    cross-track (north) wander."""
    w = 2.0 * np.pi / TRACK_PERIOD_S
    tt = t_s - TRACK_LEAD_S
    y = east_m - centre_ned[1]
    basis = np.column_stack([np.sin(w * tt), np.cos(w * tt), np.ones_like(tt)])
    coef = np.linalg.lstsq(basis, y, rcond=None)[0]
    a, b = coef[0], coef[1]
    setpoint = TRACK_AMPLITUDE_M * np.sin(w * tt)
    return {"error_rms_m": float(np.sqrt(np.mean((y - setpoint) ** 2))),
            "gain": float(np.hypot(a, b)) / TRACK_AMPLITUDE_M,
            "delay_s": float(np.arctan2(-b, a)) / w,
            "residual_m": float(np.std(y - basis @ coef)),
            "cross_rms_m": float(np.std(north_m - centre_ned[0]))}


def _tracking_peer() -> dict[str, float]:
    """The probe flown by the project's simulated vehicle (its cascade at 250 Hz, setpoints at 50 Hz)."""
    from sim.quadrotor import Quadrotor, QuadrotorParams, Setpoint

    params = QuadrotorParams()
    centre = np.array([0.0, 0.0, -1.0])
    vehicle = Quadrotor(params, position_ned=centre)
    vehicle.hover()
    samples = []
    for k in range(int(TRACK_WINDOW_S[1] * 50)):
        t = k / 50.0
        position, velocity = sine_setpoint(t, centre, params.vel_gain_xy_1_s)
        for _ in range(5):
            vehicle.step(0.004, Setpoint(position, velocity), armed=True)
        samples.append((t + 0.02, *vehicle.position_ned[:2]))
    s = np.array([row for row in samples if row[0] >= TRACK_WINDOW_S[0]])
    return fit_response(s[:, 0], s[:, 2], s[:, 1], centre)


def _flight_on_control_loop(installation: Path, work_dir: Path, body):
    """PX4, the world and the service in a private network namespace; ``body(stack)`` run on the service's
    control loop (where the vehicle link lives); what it returned."""
    async def flight():
        stack = await Px4Stack(installation, work_dir).start()
        try:
            return await stack.service.control.call(body, stack)
        finally:
            await stack.stop()
    return run_in_private_netns(flight)


def tracking(installation: Path, work: Path) -> bool:
    from support.px4 import TruthRecorder

    async def probe(stack):
        link = stack.service.link
        velocity_gain = await link.float_parameter("MPC_XY_VEL_P_ACC")
        await link.arm()
        await link.takeoff(1.0)
        await asyncio.sleep(10.0)
        centre = np.array([stack.herder_start_ned[0], stack.herder_start_ned[1], -1.0])
        await link.start_offboard(centre)
        period = 1.0 / link.settings.setpoint_rate_hz
        recorder = TruthRecorder(stack, rate_hz=100.0)
        async with recorder:
            t0 = time.monotonic()
            while (t := time.monotonic() - t0) < TRACK_WINDOW_S[1]:
                link.send_setpoint(*sine_setpoint(t, centre, velocity_gain))
                await asyncio.sleep(period)
        await link.stop_offboard()
        await link.land()
        s = np.array([(x.t_s - t0, *x.position_ned[:2]) for x in recorder.samples if x.t_s - t0 >= TRACK_WINDOW_S[0]])
        return fit_response(s[:, 0], s[:, 2], s[:, 1], centre), velocity_gain, stack.real_time_factor

    fit, velocity_gain, rtf = _flight_on_control_loop(installation, work / "tracking", probe)
    peer = _tracking_peer()

    def line(f):
        return (f"error RMS {f['error_rms_m'] * 100:.1f} cm, gain {f['gain']:.3f}, delay {f['delay_s'] * 1000:.0f} ms, "
                f"residual {f['residual_m'] * 100:.1f} cm, cross-track {f['cross_rms_m'] * 100:.1f} cm")
    print(f"tracking a {TRACK_AMPLITUDE_M} m, {TRACK_PERIOD_S:g} s sine (the herding law's feed-forward, "
          f"K_v {velocity_gain:g}), PX4 real time x{rtf:.2f}:\n  PX4:  {line(fit)}\n  peer, the project's "
          f"simulated vehicle: {line(peer)}\n  PX4 / peer error RMS {fit['error_rms_m'] / peer['error_rms_m']:.2f}")
    return True


def takeoff(installation: Path, work: Path, height_m: float) -> bool:
    from support.px4 import TruthRecorder

    async def take_off(stack):
        link = stack.service.link
        recorder = TruthRecorder(stack)
        async with recorder:
            await link.arm()
            t0 = time.monotonic()
            await link.takeoff(height_m)
            await asyncio.sleep(15.0)
        await link.land()
        return recorder, t0
    recorder, t0 = _flight_on_control_loop(installation, work / "takeoff", take_off)
    changes = recorder.mode_changes(t0)
    climb = next((i for i, s in enumerate(changes) if s.mode == "TAKEOFF"), None)
    hold = None if climb is None else next((s for s in changes[climb:] if s.mode == "HOLD"), None)
    print(f"take-off to {height_m:g} m: " + ", ".join(f"{s.mode} at +{s.t_s - t0:.2f} s, {-s.position_ned[2]:.2f} m"
                                          for s in changes))
    if hold is not None:
        for dt in (2.0, 5.0, 10.0):
            s = min(recorder.after(hold.t_s + dt) or recorder.samples[-1:], key=lambda x: x.t_s)
            print(f"  {dt:g} s after HOLD: {-s.position_ned[2]:.2f} m")
    return hold is not None


def loss(installation: Path, work: Path, parameters: dict[str, float], label: str, check: bool) -> bool:
    async def flight():
        stack = await Px4Stack(installation, work / f"loss-{label}", parameters=parameters).start(service=False)
        try:
            return await kill_service_mid_herding(stack)
        finally:
            await stack.stop()
    result = run_in_private_netns(flight)
    modes = ", ".join(f"{s.mode}{'' if s.armed else ' (disarmed)'} at +{s.t_s - result.killed_s:.2f} s, "
                      f"{-s.position_ned[2]:.2f} m" for s in result.mode_changes)
    climb = result.max_height_m - result.herding_height_m
    good = (result.landed_after_s is not None and result.landed_after_s <= GOALS["land_s"]
            and climb <= GOALS["climb_m"])
    print(f"offboard loss, {label}: herding at {result.herding_height_m:.2f} m, killed; {modes}; on the floor "
          f"after {result.landed_after_s} s, disarmed after {result.disarmed_after_s} s; highest "
          f"{result.max_height_m:.2f} m (+{climb:.2f} m)" + (f"  {'ok' if good else 'MISSED'}" if check else ""))
    return good or not check


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("what", nargs="*", help=f"what to measure: any of {', '.join(MEASURES)} (default: all)")
    parser.add_argument("--px4", type=Path, default=None,
                        help="PX4 SITL (directory or .tar.gz); default $HERD_PX4_SITL")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--px4-param", action="append", default=[], metavar="NAME=VALUE",
                        help="a PX4 parameter on top of the lab's and the SIH herder's, for the herding flights")
    parser.add_argument("--height-m", type=float, default=DEFAULT_FLIGHT_HEIGHT_M,
                        help="takeoff and hold: the height (default: the default herding height)")
    parser.add_argument("--no-peer", action="store_true", help="herding: skip the simulated vehicle's flights")
    parser.add_argument("--load", type=int, default=0, help="CPU-bound processes running beside the flights")
    parser.add_argument("--work", type=Path, default=None, help="where PX4's console and the data go")
    args = parser.parse_args()
    args.what = args.what or list(MEASURES)
    if unknown := set(args.what) - set(MEASURES):
        parser.error(f"nothing called {', '.join(sorted(unknown))} to measure; choose from {', '.join(MEASURES)}")
    installation = args.px4 or px4_installation()
    if installation is None:
        print(f"no PX4: {HOW_TO_GET_PX4}")
        return 2
    work = args.work or Path(tempfile.mkdtemp(prefix="bench-px4-"))
    burners = [multiprocessing.Process(target=_burn, daemon=True) for _ in range(args.load)]
    for b in burners:
        b.start()
    print(f"PX4 {installation}; work {work}; {args.load} CPU-bound processes beside; load average "
          f"{os.getloadavg()[0]:.1f}")
    ok = True
    try:
        if "takeoff" in args.what:
            ok &= takeoff(installation, work, args.height_m)
        if "hold" in args.what:
            ok &= hold(installation, work, args.height_m)
        if "tracking" in args.what:
            ok &= tracking(installation, work)
        if "loss" in args.what:
            ok &= loss(installation, work, {}, "lab parameters", check=True)
            loss(installation, work, PX4_FAILSAFE_DEFAULTS, "PX4's default failsafe parameters", check=False)
        if "herding" in args.what:
            parameters = {k: float(v) for k, _, v in (p.partition("=") for p in args.px4_param)}
            ok &= herding(installation, work, list(range(args.seeds)), parameters, peer=not args.no_peer)
    finally:
        for b in burners:
            b.terminate()
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
