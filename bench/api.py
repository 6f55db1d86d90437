"""API under load during a running mission: what lab-tool clients get, and what the mission sees.

The whole stack runs on loopback (support.live.LiveServer: uvicorn + the service over the embedded
simulator). A mission is started; while it herds, clients in a process of their own (as lab tools are)
load the API. Two loads:

* the default: N concurrent clients loop over ``GET /health``, ``GET /vehicle`` and ``POST /plans`` (a
  scenario body: a real plan each time) for a fixed time. Printed: p50 and p99 latency and throughput
  per route, and the interval between fresh setpoints at the simulator's vehicle during the load. The
  peer is the same mission with no clients (the first phase of the run). Target: p99 interval within
  25 ms at 50 Hz.

      .venv/bin/python bench/api.py [--clients 8] [--seconds 8]

* ``--flood`` (issue 13): the simulator in a process of its own (as under ``herd serve``), a fresh stack
  per mission; before the mission a 16 M-cell plan (200 m x 200 m at 0.05 m) is made; during the whole
  herding phase several clients hammer every GET route (that plan's cost map in every encoding and its
  plot, the mission's score, replay, exports and Figure 7 included), others POST 4 M-cell plans, others
  hold the live stream open. The rate limits are lifted so that the flood reaches the workers (with the
  defaults, the same clients are mostly answered 429). Printed per mission, for quiet missions (one per
  seed: the seed spread) and flooded ones, in the same run: the setpoint interval at the vehicle (p50,
  p99, p99.9, max, from the simulator's own record of fresh setpoints), the control latency (p50, p99,
  the mission's own log), the outcome and the score, the requests served, and the peak RSS of the
  service's process and of its workers against the plan store's bound. The load average is printed with
  every mission, and the service process's CPU time, since figures from a shared machine depend on it.
  Goals: interval p99.9 <= 25 ms and max <= 50 ms under the flood, latency p99 <= 2 ms, the flooded
  score within the quiet missions' spread, peak RSS under the plan store's bound plus the stated base.

      .venv/bin/python bench/api.py --flood [--seeds 0 1 2] [--flood-seeds 0] [--getters 4] [--posters 1]
                                            [--streams 3]
"""
from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing
import os
import random
import resource
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

# Run as a script, this file's folder comes first on sys.path and its name would shadow the `api`
# package it benchmarks.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the live stack: tests/support/live.py

import httpx  # noqa: E402
import numpy as np  # noqa: E402

from herd.simulator import UdpSimControl  # noqa: E402

from support.live import SCENARIO, LiveServer  # noqa: E402

ROUTES = ("GET /health", "GET /vehicle", "POST /plans")
THESIS = json.loads(SCENARIO.read_text())
LIFTED = {"plans_per_minute": 1e6, "plans_burst": 10_000, "heavy_per_minute": 1e6, "heavy_burst": 10_000}
FLOOD_PLAN_STORE_BYTES = 1024 ** 3  # the bench's bound: the flood's plans pass it, so eviction runs


def load_average() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


# -- the default load ---------------------------------------------------------------------------

async def client_loop(client: httpx.AsyncClient, token: str, until: float, latencies: dict) -> None:
    body = {"scenario": THESIS}
    headers = {"Authorization": f"Bearer {token}"}
    k = 0
    while time.monotonic() < until:
        route = ROUTES[k % len(ROUTES)]
        k += 1
        t0 = time.perf_counter()
        if route == "POST /plans":
            r = await client.post("/api/v1/plans", json=body, headers=headers)
        else:
            r = await client.get("/api/v1" + route.split()[1], headers=headers)
        latencies[route].append((time.perf_counter() - t0, r.status_code))


def run_clients(url: str, token: str, n: int, seconds: float, results) -> None:
    """In a process of its own: n concurrent clients for ``seconds``; puts the latencies on ``results``."""

    async def go() -> dict:
        latencies = {route: [] for route in ROUTES}
        until = time.monotonic() + seconds
        clients = [httpx.AsyncClient(base_url=url, timeout=30) for _ in range(n)]
        await asyncio.gather(*(client_loop(c, token, until, latencies) for c in clients))
        for c in clients:
            await c.aclose()
        return latencies

    results.put(asyncio.run(go()))


def fresh_intervals_ms(live: LiveServer, t_from: float, t_to: float) -> np.ndarray:
    """The intervals between fresh setpoints at the simulator's vehicle (sim.setpoint_timing), in ms."""
    return live.sim.call(lambda: live.sim.runner.vehicle.fresh_setpoints.intervals_s(t_from, t_to)) * 1e3


async def default_load(args) -> None:
    live = await asyncio.to_thread(LiveServer(Path(tempfile.mkdtemp(prefix="herd-bench-api-")),
                                              settings={"rate_limits": LIFTED}).start)
    try:
        async with httpx.AsyncClient(base_url=live.url, timeout=30,
                                     headers={"Authorization": f"Bearer {live.token}"}) as admin:
            plan = (await admin.post("/api/v1/plans", json={})).json()
            mission_id = (await admin.post("/api/v1/missions", json={"plan_id": plan["id"]})).json()["id"]
            while (await admin.get(f"/api/v1/missions/{mission_id}")).json()["phase"] != "herding":
                await asyncio.sleep(0.1)
            quiet_from = time.monotonic()
            await asyncio.sleep(args.seconds / 2)  # the peer: the same mission, no load
            quiet_to = time.monotonic()
            # The lab tools are other processes: so are the bench's clients (they must not share the
            # service's interpreter lock).
            ctx = multiprocessing.get_context("spawn")
            results = ctx.Queue()
            worker = ctx.Process(target=run_clients, args=(live.url, live.token, args.clients, args.seconds, results))
            t_load = time.monotonic()
            worker.start()
            latencies = await asyncio.to_thread(results.get, True, args.seconds + 60)
            worker.join(10)
            load_to = time.monotonic()
            phase = (await admin.get(f"/api/v1/missions/{mission_id}")).json()["phase"]
            await admin.post(f"/api/v1/missions/{mission_id}/stop")
        quiet = fresh_intervals_ms(live, quiet_from, quiet_to)
        loaded = fresh_intervals_ms(live, t_load, load_to)
        duration = load_to - t_load
        print(f"{args.clients} clients for {duration:.1f} s during herding (mission phase at the end: {phase}); "
              f"load average {load_average()}\n")
        print("| route | requests | throughput | p50 | p99 | non-2xx |")
        print("|---|---|---|---|---|---|")
        for route, rows in latencies.items():
            lat = np.array([t for t, _ in rows]) * 1e3
            bad = sum(1 for _, code in rows if code >= 300)
            p50, p99 = np.percentile(lat, [50, 99]) if len(lat) else (float("nan"), float("nan"))
            print(f"| {route} | {len(rows)} | {len(rows) / duration:.1f} /s | {p50:.1f} ms | {p99:.1f} ms | {bad} |")
        print("\n| setpoint interval at the vehicle | p50 | p99 | max | target |")
        print("|---|---|---|---|---|")
        for label, values in (("no load (peer)", quiet), ("under load", loaded)):
            p50, p99 = np.percentile(values, [50, 99])
            print(f"| {label} | {p50:.1f} ms | {p99:.1f} ms | {values.max():.1f} ms | p99 <= 25 ms |")
        ratio = np.percentile(loaded, 99) / np.percentile(quiet, 99)
        print(f"\nratio of p99 intervals, loaded / unloaded: {ratio:.2f}")
    finally:
        await asyncio.to_thread(live.stop)


# -- the flood ------------------------------------------------------------------------------------

def big_scenario(width_m: float, length_m: float, resolution_m: float, jitter: float = 0.0) -> dict:
    """The thesis scenario on a bigger floor (its sheets where they are): a big grid to plan and to serve."""
    scenario = json.loads(json.dumps(THESIS))
    scenario["arena"] = {"width_m": width_m, "length_m": length_m, "resolution_m": resolution_m}
    scenario["goal"]["y_m"] = scenario["goal"]["y_m"] + jitter
    return scenario


def flood_gets(big: int, flown: int, mission: int) -> list[str]:
    """Every GET route, with the big plan's heavy ones and the running mission's."""
    return ["/health", "/vehicle", "/mocap", "/site", "/metrics", "/plans", f"/plans/{big}",
            f"/plans/{big}/cost_map?format=binary", f"/plans/{big}/cost_map", f"/plans/{big}/plot.png",
            f"/plans/{flown}", f"/plans/{flown}/cost_map", f"/plans/{flown}/plot.png", "/missions",
            f"/missions/{mission}", f"/missions/{mission}/score", f"/missions/{mission}/samples?every_s=0.1",
            f"/missions/{mission}/telemetry?format=csv", f"/missions/{mission}/telemetry?format=parquet",
            f"/missions/{mission}/plot.png"]


def only_routes(gets: list[str], only: list[str] | None) -> list[str]:
    """The GET routes containing any of ``only`` (all of them without it): to find which route costs."""
    chosen = [g for g in gets if not only or any(o in g for o in only)]
    if not chosen:
        raise SystemExit(f"--only {only}: no GET route matches; the routes are {gets}")
    return chosen


def run_flood(url: str, token: str, gets: list[str], getters: int, posters: int, streams: int, stop_file: str,
              results) -> None:
    """In a process of its own until ``stop_file`` exists: getters over every GET route, posters of 4 M-cell
    plans, stream holders; puts per-route (count, statuses, p50 ms, p99 ms) on ``results``."""
    import websockets

    async def go() -> dict:
        latencies: dict[str, list[tuple[float, int]]] = {}
        headers = {"Authorization": f"Bearer {token}"}
        stop = Path(stop_file)

        async def getter(k: int) -> None:
            rng = random.Random(k)
            async with httpx.AsyncClient(base_url=url + "/api/v1", headers=headers, timeout=120) as client:
                while not stop.exists():
                    path = rng.choice(gets)
                    t0 = time.perf_counter()
                    try:
                        r = await client.get(path)
                        await r.aread()
                        status = r.status_code
                    except httpx.HTTPError:
                        status = 0
                    latencies.setdefault("GET " + path.split("?")[0], []).append((time.perf_counter() - t0, status))

        async def poster(k: int) -> None:
            async with httpx.AsyncClient(base_url=url + "/api/v1", headers=headers, timeout=300) as client:
                n = 0
                while not stop.exists():
                    n += 1
                    body = {"scenario": big_scenario(100.0, 100.0, 0.05, jitter=0.01 * (n % 50))}  # 4 M cells
                    t0 = time.perf_counter()
                    try:
                        status = (await client.post("/plans", json=body)).status_code
                    except httpx.HTTPError:
                        status = 0
                    latencies.setdefault("POST /plans (4 M cells)", []).append((time.perf_counter() - t0, status))

        async def stream_holder() -> None:
            ws_url = url.replace("http", "ws", 1) + f"/api/v1/stream?token={token}"
            messages = 0
            async with websockets.connect(ws_url, max_size=None) as ws:
                while not stop.exists():
                    try:
                        await asyncio.wait_for(ws.recv(), 1.0)
                        messages += 1
                    except TimeoutError:
                        pass
            latencies.setdefault("WS /stream (messages)", []).append((0.0, messages))

        await asyncio.gather(*(getter(k) for k in range(getters)), *(poster(k) for k in range(posters)),
                             *(stream_holder() for _ in range(streams)))
        return latencies

    results.put(asyncio.run(go()))


@dataclass
class MissionRun:
    seed: int
    flooded: bool
    outcome: str = ""
    rms_m: float | None = None
    complete: bool | None = None
    final_m: float | None = None
    vehicle: dict = field(default_factory=dict)  # sim.setpoint_timing summary over herding
    handed: tuple[float | None, int] = (None, 0)  # the service side: largest interval handed to MAVSDK, gaps
    latency_ms: tuple[float, float] | None = None  # p50, p99
    frame_age_ms: tuple[float, float] | None = None
    rss_mb: dict[str, float] = field(default_factory=dict)
    base_rss_mb: float = 0.0
    requests: dict = field(default_factory=dict)
    load: str = ""
    cpu_s: float = 0.0
    herding_s: float = 0.0
    evicted: int = 0


def peak_rss_mb(pid: int | str = "self") -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def reset_peak_rss() -> None:
    """Linux: writing 5 to clear_refs resets the peak RSS (VmHWM), so each mission's peak is its own."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def mission_latency(live: LiveServer, mission_id: int, t_from: float, t_to: float):
    """(p50, p99) ms of the mission's control latency (setpoint instant to hand-off) and of the extrapolation's
    lead (setpoint instant minus the latest mocap sample's arrival), within the window."""
    record = live.app.state.service.missions[mission_id]
    pairs = np.array([p for p in list(record.mission.latency_log) if t_from <= p[1] <= t_to])
    if not len(pairs):
        return None, None
    latency = (pairs[:, 1] - pairs[:, 0]) * 1e3
    ages = getattr(record.mission, "frame_age_log", None)
    age = None
    if ages:
        a = np.array([x for t, x in list(ages) if t_from <= t <= t_to]) * 1e3
        age = tuple(float(v) for v in np.percentile(a, [50, 99])) if len(a) else None
    return tuple(float(v) for v in np.percentile(latency, [50, 99])), age


async def fly_one(seed: int, flooded: bool, args) -> MissionRun:
    run = MissionRun(seed, flooded)
    data_dir = Path(tempfile.mkdtemp(prefix="herd-bench-flood-"))
    live = await asyncio.to_thread(LiveServer(data_dir, simulator="process", seed=seed, settings={
        "rate_limits": LIFTED, "plan_store_max_bytes": FLOOD_PLAN_STORE_BYTES,
        "control_nice": args.control_nice,
        "control_realtime_priority": args.control_realtime}).start)
    if args.sim_nice is not None:  # PX4 and Motive have computers of their own; here they share two cores
        try:
            os.setpriority(os.PRIO_PROCESS, live.sim_process.pid, args.sim_nice)
        except OSError as exc:
            print(f"the simulator stays at nice 0 ({exc})")
    service = live.app.state.service
    try:
        async with httpx.AsyncClient(base_url=live.url + "/api/v1", timeout=600,
                                     headers={"Authorization": f"Bearer {live.token}"}) as admin:
            big = None
            if flooded:
                t0 = time.monotonic()
                made = await admin.post("/plans", json={"scenario": big_scenario(200.0, 200.0, 0.05)})  # 16 M cells
                made.raise_for_status()
                big = made.json()["id"]
                print(f"  the 16 M-cell plan made in {time.monotonic() - t0:.0f} s", flush=True)
            reset_peak_rss()
            run.base_rss_mb = peak_rss_mb()
            plan = (await admin.post("/plans", json={})).json()
            mission_id = (await admin.post("/missions", json={"plan_id": plan["id"]})).json()["id"]
            while (m := (await admin.get(f"/missions/{mission_id}")).json())["phase"] != "herding":
                if not m["running"]:
                    raise RuntimeError(f"the mission ended before herding: {m['outcome']}")
                await asyncio.sleep(0.05)
            herd_from = time.monotonic()
            cpu0 = time.process_time()
            worker = None
            stop_file = data_dir / "stop-flood"
            if flooded:
                ctx = multiprocessing.get_context("spawn")
                results = ctx.Queue()
                worker = ctx.Process(target=run_flood, args=(
                    live.url, live.token, only_routes(flood_gets(big, plan["id"], mission_id), args.only),
                    args.getters, args.posters,
                    args.streams, str(stop_file), results))
                worker.start()
            while (m := (await admin.get(f"/missions/{mission_id}")).json())["phase"] == "herding":
                await asyncio.sleep(0.05)
            herd_to = time.monotonic()
            run.cpu_s = time.process_time() - cpu0
            run.load = load_average()
            if worker is not None:
                stop_file.touch()
                run.requests = await asyncio.to_thread(results.get, True, 600)
                worker.join(30)
            run.rss_mb = {"service": peak_rss_mb()} | {
                f"{pool.name} {pid}": peak_rss_mb(pid) for pool in (service.planner.workers, service.renders)
                for pid in pool.pids()}
            run.evicted = service.plans.evicted
            while (m := (await admin.get(f"/missions/{mission_id}")).json())["running"]:
                await asyncio.sleep(0.2)
            run.outcome = m["outcome"]
            score = (await admin.get(f"/missions/{mission_id}/score")).json()["score"]
            run.rms_m, run.complete, run.final_m = score["rms_error_m"], score["complete"], \
                score["final_distance_to_goal_m"]
            run.handed = score["max_setpoint_gap_s"], score["setpoint_gaps"]
        run.herding_s = herd_to - herd_from
        run.vehicle = await UdpSimControl(live.control_port).setpoint_timing(herd_from, herd_to)
        run.latency_ms, run.frame_age_ms = mission_latency(live, mission_id, herd_from, herd_to)
    finally:
        await asyncio.to_thread(live.stop)
    return run


def ms(v: float | None) -> str:
    return "-" if v is None else f"{1e3 * v:.1f}"


def print_flood(runs: list[MissionRun]) -> None:
    # Both ends of the stream: a gap at the vehicle with none where the service hands setpoints to MAVSDK is
    # the simulator's process (or the wire) late, not the control loop; on a shared 2-core machine the flood's
    # clients take CPU from both.
    print("\n| mission | load avg | setpoint interval at the vehicle p50 / p99 / p99.9 / max (ms) | gaps > 50 ms "
          "| handed to MAVSDK: max interval (ms), gaps > 50 ms | control latency p50 / p99 (ms) "
          "| extrapolation lead p50 / p99 (ms) | outcome | RMS m | complete | service CPU s / herding s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in runs:
        v = r.vehicle
        lat = "-" if r.latency_ms is None else f"{r.latency_ms[0]:.2f} / {r.latency_ms[1]:.2f}"
        age = "-" if r.frame_age_ms is None else f"{r.frame_age_ms[0]:.2f} / {r.frame_age_ms[1]:.2f}"
        print(f"| {'flood' if r.flooded else 'quiet'} seed {r.seed} | {r.load} | {ms(v.get('p50_s'))} / "
              f"{ms(v.get('p99_s'))} / {ms(v.get('p999_s'))} / {ms(v.get('max_s'))} (n = {v.get('n')}) | "
              f"{v.get('gaps')} | {ms(r.handed[0])}, {r.handed[1]} | {lat} | {age} | {r.outcome} | {r.rms_m:.3f} | "
              f"{r.complete} | {r.cpu_s:.1f} / {r.herding_s:.1f} |")
    for r in runs:
        if not r.flooded:
            continue
        print(f"\nflood seed {r.seed}: requests during herding ({r.herding_s:.1f} s)")
        print("| route | requests | statuses | p50 ms | p99 ms |")
        print("|---|---|---|---|---|")
        for route, rows in sorted(r.requests.items()):
            if route.startswith("WS"):
                print(f"| {route} | {len(rows)} streams | {sum(n for _, n in rows)} messages | - | - |")
                continue
            lat = np.array([t for t, _ in rows]) * 1e3
            statuses: dict[int, int] = {}
            for _, code in rows:
                statuses[code] = statuses.get(code, 0) + 1
            p50, p99 = np.percentile(lat, [50, 99])
            print(f"| {route} | {len(rows)} | {statuses} | {p50:.0f} | {p99:.0f} |")
        bound = FLOOD_PLAN_STORE_BYTES / 2 ** 20
        workers = ", ".join(f"{k} {v:.0f} MB" for k, v in r.rss_mb.items() if k != "service")
        print(f"peak RSS: service process {r.rss_mb['service']:.0f} MB (before the mission {r.base_rss_mb:.0f} MB; "
              f"the plan store's bound {bound:.0f} MB, kept on disk); workers: {workers}; plans evicted: {r.evicted}")
    quiet = [r.rms_m for r in runs if not r.flooded and r.rms_m is not None]
    flooded = [r for r in runs if r.flooded]
    if quiet and flooded:
        lo, hi = min(quiet), max(quiet)
        for r in flooded:
            inside = r.rms_m is not None and lo - 0.01 <= r.rms_m <= hi + 0.01
            print(f"\nflood seed {r.seed}: RMS {r.rms_m:.3f} m against the quiet missions' {lo:.3f}-{hi:.3f} m "
                  f"(seeds {[x.seed for x in runs if not x.flooded]}): {'within' if inside else 'OUTSIDE'} the spread"
                  f" (+-0.01 m); p99.9 {ms(r.vehicle.get('p999_s'))} ms (goal <= 25), max {ms(r.vehicle.get('max_s'))} "
                  f"ms (goal <= 50)")
        peers = [r.vehicle.get("p99_s") for r in runs if not r.flooded and r.vehicle.get("p99_s")]
        for r in flooded:
            if peers and r.vehicle.get("p99_s"):
                print(f"ratio of p99 intervals at the vehicle, flood / quiet (median of seeds): "
                      f"{r.vehicle['p99_s'] / float(np.median(peers)):.2f}")


async def flood(args) -> None:
    runs = []
    for seed in args.seeds:
        print(f"quiet mission, seed {seed} (load average {load_average()})", flush=True)
        runs.append(await fly_one(seed, False, args))
    for seed in args.flood_seeds:
        print(f"flooded mission, seed {seed} (load average {load_average()})", flush=True)
        runs.append(await fly_one(seed, True, args))
    print(f"\nCPU: {os.cpu_count()} cores; this process's own peak RSS over the run "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB; control_nice {args.control_nice}, "
          f"control_realtime_priority {args.control_realtime}, simulator nice {args.sim_nice}")
    print_flood(runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clients", type=int, default=8, help="concurrent HTTP clients (default load)")
    ap.add_argument("--seconds", type=float, default=8.0, help="load duration, seconds (default load)")
    ap.add_argument("--flood", action="store_true", help="the flood of issue 13 (see above)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="quiet missions' simulator seeds")
    ap.add_argument("--flood-seeds", type=int, nargs="+", default=[0], help="flooded missions' seeds")
    ap.add_argument("--getters", type=int, default=4, help="flood: clients looping over every GET route")
    ap.add_argument("--posters", type=int, default=1, help="flood: clients posting 4 M-cell plans")
    ap.add_argument("--streams", type=int, default=3, help="flood: live streams held open")
    ap.add_argument("--only", action="append", default=None, metavar="SUBSTRING",
                    help="flood: only the GET routes containing this (repeatable), to find the costly one")
    ap.add_argument("--control-nice", type=int, default=None,
                    help="the service's control_nice (e.g. -10: its threads ahead of the flood's clients, which in "
                         "a lab run on other computers; needs root or CAP_SYS_NICE)")
    ap.add_argument("--control-realtime", type=int, default=None,
                    help="the service's control_realtime_priority (SCHED_FIFO for the control thread, e.g. 10)")
    ap.add_argument("--sim-nice", type=int, default=None,
                    help="the simulator process's niceness (e.g. -10: as PX4 and Motive on computers of their own)")
    args = ap.parse_args()
    asyncio.run(flood(args) if args.flood else default_load(args))


if __name__ == "__main__":
    main()
