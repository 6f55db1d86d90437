"""Golden series of the herding controller: every call of a few whole model missions, inputs and outputs.

The controller's law is fixed by ``docs/controller.md``; its code may be rewritten for speed. This
module pins the law down numerically: :func:`record` flies a few fixed model missions
(``herd.model_mission``: take-off, approach, herding, landing), captures every call the mission makes
to the controller (``approach``, ``ready_to_herd``, ``update``, ``transit``) with its inputs, in
order, and then replays those inputs through a controller built from the stored plan and gains,
keeping the outputs. :func:`replay` runs the same calls through the controller of today;
``tests/controller/test_controller_golden.py`` asserts that it gives the recorded outputs (to 1e-9).

The replay is open loop (the recorded observations, not a simulator), and each fixture stores its
own trajectory (the curve's control points, the time law) and every gain, so the golden series
does not move when the planner, the simulator or the gains' defaults change; only a change of the
controller's law moves it. After an *intended* change of the law, record again::

    .venv/bin/python tests/support/controller_golden.py   # rewrites tests/controller/golden/controller_golden.npz

Inputs are stored as float32 (the outputs are those of the float32-rounded inputs: the recording
replays them too), outputs as float64.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "controller" / "golden" / "controller_golden.npz"

# (name, scenario file, seed, spread, physics): the thesis layout, and generated layouts (``herd layouts
# generate``, standard seeds 1, 8 and 13) where the herder works at the sheets' keep-out disks: one where the
# reference brakes, a run that ends stuck with the wanted position projected out of a disk for hundreds of
# ticks, and six sheets.
MISSIONS = (
    ("thesis-realistic", "scenarios/thesis_experiment.json", 0, 0.3, "realistic"),
    ("layout1-realistic", "tests/controller/golden/golden_layout_1.json", 0, 0.3, "realistic"),
    ("layout8-nominal", "tests/controller/golden/golden_layout_8.json", 0, 0.3, "nominal"),
    ("layout13-realistic", "tests/controller/golden/golden_layout_13.json", 0, 0.3, "realistic"),
)
SYNTHETIC = "synthetic-cluster"  # plus wild random observations among overlapping disks (no simulator)

APPROACH, READY, UPDATE, TRANSIT = 0, 1, 2, 3
PHASES = ("reposition", "creep", "transit", "arrived")
# Input row of a call: t, herder xy, target xy, target velocity xy, herder velocity xy, goal xy,
# extra disk (x, y, r), then the obstacles' xy (NaN where a call has no such input).
_T, _H, _P, _V, _HV, _GOAL, _DISK, _OBS = 0, 1, 3, 5, 7, 9, 11, 14
# Output row: position xy, velocity xy, then for update: desired target xy, desired herder xy, target speed
# command, standoff, reach, push gain, along and cross errors, stuck; for approach/transit: the phase code;
# for ready_to_herd: 1 or 0.
OUTPUT_WIDTH = 15


@dataclass
class Call:
    kind: int
    inputs: np.ndarray  # one input row (float64, from the float32 stored)


def _trajectory_spec(trajectory) -> dict:
    return {"duration_s": trajectory.duration_s, "goal_tolerance_m": trajectory.goal_tolerance_m,
            "max_acc_m_s2": trajectory.time_law.accel_m_s2}


def build_controller(spec: dict, control: np.ndarray):
    """The controller a fixture was recorded with: its curve, time law, height, gains and limits."""
    from gcs.controller import ControllerGains, HerdingController
    from planning.curves import Curve
    from planning.route import Bounds
    from planning.trajectory import Trajectory

    t = spec["trajectory"]
    trajectory = Trajectory(Curve(spec["curve_kind"], control), t["duration_s"], max_acc_m_s2=t["max_acc_m_s2"],
                            goal_tolerance_m=t["goal_tolerance_m"])
    return HerdingController(trajectory, flight_height_m=spec["flight_height_m"],
                             gains=ControllerGains(**spec["gains"]), route_bounds=Bounds(*spec["route_bounds"]),
                             disturbance_radius_m=spec["disturbance_radius_m"])


def replay(ctl, kinds: np.ndarray, inputs: np.ndarray, n_obstacles: int) -> np.ndarray:
    """Every call in order through ``ctl``, each kind threading its own state as the mission does."""
    from planning.route import Disk

    out = np.full((len(kinds), OUTPUT_WIDTH), np.nan)
    herding, approach, route = ctl.initial_state(), ctl.initial_approach_state(), ctl.initial_route_state()
    for i, (kind, row) in enumerate(zip(kinds.tolist(), inputs.astype(float), strict=True)):
        t = float(row[_T])
        herder, target = row[_H:_H + 2], row[_P:_P + 2]
        obstacles = [row[_OBS + 2 * j:_OBS + 2 * j + 2] for j in range(n_obstacles)]
        if kind == READY:
            out[i, 0] = float(ctl.ready_to_herd(herder, row[_HV:_HV + 2], target))
        elif kind == UPDATE:
            herding, cmd = ctl.update(herding, t, target, row[_V:_V + 2], herder, obstacles)
            out[i] = [*cmd.position_ned[:2], *cmd.velocity_ned[:2], *cmd.desired_target_xy, *cmd.desired_herder_xy,
                      cmd.target_speed_cmd_m_s, cmd.standoff_m, cmd.push_reach_m, cmd.push_gain, cmd.along_error_m,
                      cmd.cross_error_m, float(cmd.stuck)]
        else:
            if kind == APPROACH:
                approach, command = ctl.approach(approach, t, herder, target, obstacles)
            else:
                disk = row[_DISK:_DISK + 3]
                route, command = ctl.transit(route, t, herder, row[_GOAL:_GOAL + 2], obstacles,
                                             [Disk(float(disk[0]), float(disk[1]), float(disk[2]), "the target")])
            out[i, :5] = [*command.position_ned[:2], *command.velocity_ned[:2], PHASES.index(command.phase)]
    return out


def load(path: Path = GOLDEN) -> list[dict]:
    """The fixtures: per mission its name, spec, curve, call kinds, inputs and recorded outputs."""
    data = np.load(path)
    meta = json.loads(str(data["meta"]))
    return [{**m, "control": data[f"{m['name']}/control"], "kinds": data[f"{m['name']}/kinds"],
             "inputs": data[f"{m['name']}/inputs"].astype(float), "outputs": data[f"{m['name']}/outputs"]}
            for m in meta]


def _capture(scenario, plan, seed: int, spread: float, physics: str, gains) -> tuple[list[Call], dict]:
    """Fly one model mission and capture the calls it makes to its controller, in order."""
    import herd.model_mission as mm

    calls: list[Call] = []
    made: dict = {}
    n = len(scenario.obstacles)

    def row(t=np.nan, herder=(np.nan,) * 2, target=(np.nan,) * 2, velocity=(np.nan,) * 2,
            herder_velocity=(np.nan,) * 2, goal=(np.nan,) * 2, disk=(np.nan,) * 3, obstacles=()) -> np.ndarray:
        obs = np.array([tuple(o)[:2] for o in obstacles], dtype=float).reshape(-1, 2)  # of 2-D or 3-D positions
        assert len(obs) in (0, n)
        flat = obs.reshape(-1) if len(obs) else np.full(2 * n, np.nan)
        r = np.concatenate(([t], np.asarray(herder, float)[:2], np.asarray(target, float)[:2],
                            np.asarray(velocity, float)[:2], np.asarray(herder_velocity, float)[:2],
                            np.asarray(goal, float)[:2], np.asarray(disk, float), flat))
        return r.astype(np.float32).astype(float)  # what the fixture stores

    class Recording(mm.HerdingController):
        inner = 0  # approach() calls transit() itself: only the mission's own calls are recorded

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.update(kwargs, controller=self)

        def approach(self, state, t_s, herder_xy, target_xy, obstacles_xy=()):
            calls.append(Call(APPROACH, row(t_s, herder_xy, target_xy, obstacles=obstacles_xy)))
            self.inner += 1
            try:
                return super().approach(state, t_s, herder_xy, target_xy, obstacles_xy)
            finally:
                self.inner -= 1

        def ready_to_herd(self, herder_xy, herder_velocity_xy, target_xy):
            calls.append(Call(READY, row(herder=herder_xy, target=target_xy, herder_velocity=herder_velocity_xy)))
            return super().ready_to_herd(herder_xy, herder_velocity_xy, target_xy)

        def update(self, state, t_s, target_xy, target_velocity_xy, herder_xy, obstacles_xy=()):
            calls.append(Call(UPDATE, row(t_s, herder_xy, target_xy, target_velocity_xy, obstacles=obstacles_xy)))
            return super().update(state, t_s, target_xy, target_velocity_xy, herder_xy, obstacles_xy)

        def transit(self, state, t_s, herder_xy, goal_xy, obstacles_xy=(), extra_disks=()):
            if not self.inner:
                (d,) = extra_disks
                calls.append(Call(TRANSIT, row(t_s, herder_xy, goal=goal_xy, disk=(d.x_m, d.y_m, d.radius_m),
                                               obstacles=obstacles_xy)))
            return super().transit(state, t_s, herder_xy, goal_xy, obstacles_xy, extra_disks)

    saved = mm.HerdingController
    mm.HerdingController = Recording  # type: ignore[misc]
    try:
        mm.fly_model_mission(scenario, plan, seed=seed, spread=spread, physics=physics, gains=gains)
    finally:
        mm.HerdingController = saved  # type: ignore[misc]
    ctl = made["controller"]
    b = ctl.route_bounds
    spec = {"curve_kind": plan.curve.kind, "trajectory": _trajectory_spec(plan.trajectory),
            "flight_height_m": ctl.flight_height_m, "gains": dataclasses.asdict(ctl.gains),
            "route_bounds": [b.x_min_m, b.y_min_m, b.x_max_m, b.y_max_m],
            "disturbance_radius_m": made["disturbance_radius_m"], "n_obstacles": n}
    return calls, spec


def _synthetic(n_calls: int = 400, seed: int = 14) -> tuple[np.ndarray, np.ndarray, dict, np.ndarray]:
    """Random observations around a cluster of four sheets whose disks overlap beside a bent path: the keep-out
    filter's intersections of two circles, its fallback, the brake and the rim's velocity filter, on every tick."""
    from gcs.controller import ControllerGains

    rng = np.random.default_rng(seed)
    control = np.array([[1.0, 1.0], [2.5, 3.0], [1.0, 5.0]])
    sheets = np.array([[1.2, 2.6], [1.9, 2.9], [1.5, 3.5], [0.4, 3.1]])
    n = len(sheets)
    kinds, rows = [], []
    target = control[0].copy()
    herder = np.array([0.5, 0.4])
    for i in range(n_calls):
        t = 0.02 * i
        target = target + rng.normal(0.0, 0.03, 2) + np.array([0.0, 0.012])
        herder = herder + rng.normal(0.0, 0.15, 2) if i % 7 else target + rng.normal(0.0, 0.5, 2)
        velocity = rng.normal(0.0, 0.4, 2)
        obstacles = sheets + rng.normal(0.0, 0.002, sheets.shape)
        kind = TRANSIT if i % 50 < 6 else (UPDATE if i < n_calls - 40 else APPROACH)
        goal = sheets[i % n] + rng.normal(0.0, 0.9, 2)
        row = np.concatenate(([t], herder, target, velocity, rng.normal(0.0, 0.1, 2), goal,
                              (*(target + rng.normal(0.0, 0.05, 2)), 0.95), obstacles.reshape(-1)))
        kinds.append(kind)
        rows.append(row.astype(np.float32).astype(float))
    spec = {"curve_kind": "bezier", "trajectory": {"duration_s": 8.0, "goal_tolerance_m": 0.3, "max_acc_m_s2": 0.5},
            "flight_height_m": 1.0, "gains": dataclasses.asdict(ControllerGains()),
            "route_bounds": [-1.0, -1.0, 4.0, 7.0], "disturbance_radius_m": None, "n_obstacles": n}
    return np.array(kinds, dtype=np.int8), np.array(rows), spec, control


def record(path: Path = GOLDEN) -> None:
    """Fly :data:`MISSIONS` with the controller of today and write the fixture file."""
    from gcs.controller import ControllerGains
    from planning.planner import plan_scenario
    from planning.scenario import Scenario

    arrays: dict[str, np.ndarray] = {}
    meta = []
    for name, file, seed, spread, physics in MISSIONS:
        scenario = Scenario.model_validate_json((ROOT / file).read_text())
        plan = plan_scenario(scenario)
        calls, spec = _capture(scenario, plan, seed, spread, physics, ControllerGains())
        control = np.asarray(plan.curve.control, dtype=float)
        ctl = build_controller(spec, control)
        assert np.array_equal(ctl.trajectory.curve_points(), plan.trajectory.curve_points())
        kinds = np.array([c.kind for c in calls], dtype=np.int8)
        inputs = np.array([c.inputs for c in calls])
        outputs = replay(ctl, kinds, inputs, spec["n_obstacles"])
        arrays.update({f"{name}/control": control, f"{name}/kinds": kinds,
                       f"{name}/inputs": inputs.astype(np.float32), f"{name}/outputs": outputs})
        meta.append({"name": name, "scenario": file, "seed": seed, "spread": spread, "physics": physics, **spec})
        counts = {k: int((kinds == code).sum()) for k, code in (("approach", APPROACH), ("ready", READY),
                                                               ("update", UPDATE), ("transit", TRANSIT))}
        print(f"{name}: {len(calls)} calls {counts}")
    kinds, inputs, spec, control = _synthetic()
    outputs = replay(build_controller(spec, control), kinds, inputs, spec["n_obstacles"])
    arrays.update({f"{SYNTHETIC}/control": control, f"{SYNTHETIC}/kinds": kinds,
                   f"{SYNTHETIC}/inputs": inputs.astype(np.float32), f"{SYNTHETIC}/outputs": outputs})
    meta.append({"name": SYNTHETIC, **spec})
    print(f"{SYNTHETIC}: {len(kinds)} calls")
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")


if __name__ == "__main__":
    import sys

    sys.path.insert(0, str(ROOT))
    record()
