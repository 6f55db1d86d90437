"""The physics profiles (sim/physics.py) and the keyed draws (sim/seeding.py): what each profile puts
in a run, measured on the simulator where it is a behaviour (hover jitter, mocap latency)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from planning.scenario import Scenario
from sim.airflow import AirflowParams
from sim.model import run_model
from sim.physics import PROFILE_NAMES, PROFILES, physics_profile
from sim.quadrotor import QuadrotorParams, Setpoint
from sim.seeding import layout_key
from sim.world import SheetParams, World

ROOT = Path(__file__).resolve().parents[2]


def thesis() -> Scenario:
    return Scenario.model_validate_json((ROOT / "scenarios" / "thesis_experiment.json").read_text())


def layout(obstacles, goal=(2.0, 3.5), target=(1.0, 1.0)) -> Scenario:
    return Scenario.model_validate({
        "name": "layout", "arena": {"width_m": 4.0, "length_m": 4.0, "resolution_m": 0.1},
        "target": {"name": "target", "x_m": target[0], "y_m": target[1]},
        "obstacles": [{"name": name, "x_m": x, "y_m": y} for name, (x, y) in obstacles],
        "goal": {"x_m": goal[0], "y_m": goal[1]}, "desired_time_s": 10.0,
    })


def test_the_profiles_are_named_and_an_unknown_name_says_which_exist():
    assert tuple(PROFILES) == PROFILE_NAMES == ("nominal", "realistic")
    assert physics_profile("realistic") is PROFILES["realistic"]
    with pytest.raises(ValueError, match="nominal, realistic"):
        physics_profile("lab")


def test_nominal_is_the_model_the_controller_was_tuned_on_for_every_seed():
    for seed in (0, 5, 123):
        d = physics_profile("nominal").draw(seed, thesis())
        assert d.airflow == AirflowParams() and d.sheet == SheetParams() and d.quadrotor == QuadrotorParams()
        assert not d.jitter.on and d.mocap_noise_m == 0.0 and d.mocap_latency_s == 0.0 and not d.estimated_velocity
    a = AirflowParams()
    assert (a.turbulence_time_s, a.turbulence_clip, SheetParams().gust_response) == (0.05, 3.5, 0.5)


def test_realistic_draws_thrust_and_flow_constants_within_their_spread_per_seed_and_layout():
    prof, sc = physics_profile("realistic"), thesis()
    draws = [prof.draw(seed, sc) for seed in range(300)]
    mass = np.array([d.quadrotor.mass_kg for d in draws])
    assert np.all(np.abs(mass / 0.5 - 1.0) <= 0.10) and mass.std() > 0.02  # hover thrust +-10 %
    c = np.array([d.airflow.wall_jet_coeff for d in draws])
    assert np.all(np.abs(c / 1.3 - 1.0) <= 0.10) and c.std() > 0.05
    exp = np.array([d.airflow.wall_jet_decay_exp for d in draws])
    assert 1.05 - 1e-9 <= exp.min() < 1.06 and 1.14 < exp.max() <= 1.15 + 1e-9
    for name, nominal in (("stagnation_spread", 0.094), ("wall_jet_onset", 1.35)):
        v = np.array([getattr(d.airflow, name) for d in draws])
        assert np.all(np.abs(v / nominal - 1.0) <= 0.10 + 1e-12) and v.std() > 0.03 * nominal
    latency = np.array([d.mocap_latency_s for d in draws])
    assert 0.005 <= latency.min() < 0.006 and 0.014 < latency.max() <= 0.015
    assert all(d.mocap_noise_m == 0.001 and d.estimated_velocity and d.jitter.on for d in draws)
    assert all(d.airflow.turbulence_clip is None and d.airflow.turbulence_time_s == 0.15 for d in draws)
    assert all(d.sheet.gust_response == 1.0 and d.sheet.area_eff_m2 == 2.25e-3 for d in draws)
    # The same seed and layout, the same world; another layout, another draw.
    assert prof.draw(7, sc) == prof.draw(7, sc)
    other = sc.model_copy(update={"target": sc.target.model_copy(update={"x_m": sc.target.x_m + 0.1})})
    assert prof.draw(7, other).factors != prof.draw(7, sc).factors


def test_each_sheet_is_drawn_from_its_layout_and_name_not_its_place_in_the_list():
    a = layout([("sheet1", (3.0, 3.0)), ("sheet2", (1.0, 3.0))])
    b = layout([("sheet1", (2.5, 1.5)), ("sheet2", (1.0, 3.0))])
    params = {name: [World(sc, seed=4, spread=0.3).sheet(name).params for sc in (a, b)]
              for name in ("target", "sheet1", "sheet2")}
    for name, (in_a, in_b) in params.items():
        assert in_a != in_b, f"{name} is the same sheet in two layouts"
    # Reordering the list, or another goal, is the same room: every sheet keeps its draw.
    reordered = layout([("sheet2", (1.0, 3.0)), ("sheet1", (3.0, 3.0))])
    moved_goal = layout([("sheet1", (3.0, 3.0)), ("sheet2", (1.0, 3.0))], goal=(3.0, 3.5))
    assert layout_key(a) == layout_key(reordered) == layout_key(moved_goal) != layout_key(b)
    for sc in (reordered, moved_goal):
        w = World(sc, seed=4, spread=0.3)
        assert [w.sheet(n).params for n in ("target", "sheet1", "sheet2")] == [params[n][0] for n in params]


def _hover_rms(physics: str, seeds, seconds: float = 60.0) -> tuple[list[float], list[float]]:
    sc = thesis()
    start, height = np.array([0.5, 5.5]), sc.herder.flight_height_m  # the model starts it at that height
    hold = Setpoint(np.array([start[0], start[1], -height]))
    xy, z = [], []
    for seed in seeds:
        run = run_model(sc, lambda obs: hold, seed=seed, duration_s=seconds, physics=physics, herder_start_ne=start)
        settled = run.time_s >= 5.0
        e = run.herder_position_ned[settled, :2] - start
        xy.append(float(np.sqrt(np.mean(np.sum(e * e, axis=1)))))
        z.append(float(np.sqrt(np.mean((run.herder_position_ned[settled, 2] + height) ** 2))))
    return xy, z


def test_the_realistic_herder_hovers_to_2_to_3_cm_and_the_nominal_one_perfectly():
    xy, z = _hover_rms("realistic", range(4))
    assert 0.020 <= float(np.mean(xy)) <= 0.030, xy  # horizontal RMS about the setpoint
    assert all(0.015 <= v <= 0.035 for v in xy), xy
    assert float(np.mean(z)) < 0.02
    xy, z = _hover_rms("nominal", [0], seconds=10.0)
    assert xy[0] < 1e-9 and z[0] < 1e-9


def test_mocap_latency_is_applied_and_the_frame_is_the_state_it_was_taken_from():
    sc = thesis()
    seen = []

    def controller(obs):
        seen.append((obs.time_s, obs.mocap_time_s, obs.herder.position_ned.copy()))
        return Setpoint(np.array([1.5, 3.0, -1.0]))  # the herder flies: its frames differ

    latency = 0.011
    run = run_model(sc, controller, seed=1, duration_s=2.0, physics="realistic", mocap_noise_m=0.0,
                    mocap_latency_s=latency, sample_rate_hz=500.0, herder_start_ne=(1.5, 1.0))
    assert run.mocap_latency_s == latency
    ages = np.array([t - ft for t, ft, _ in seen[1:]])
    # At least the latency; at most the latency plus one frame period and one 2 ms step (frames fall on steps).
    assert np.all(ages >= latency - 1e-9) and np.all(ages <= latency + 1.0 / 120 + 0.002 + 1e-9)
    by_time = {round(t, 9): p for t, p in zip(run.time_s, run.herder_position_ned, strict=True)}
    for _, ft, p in seen[1:]:
        assert np.array_equal(p, by_time[round(ft, 9)])  # the herder as it was when the frame was taken
    # The profile's own latency lies in 5-15 ms; the default run uses it.
    drawn = run_model(sc, controller, seed=1, duration_s=0.1, physics="realistic")
    assert 0.005 <= drawn.mocap_latency_s <= 0.015
    assert drawn.mocap_latency_s == physics_profile("realistic").draw(1, sc).mocap_latency_s


def test_mocap_noise_is_about_a_millimetre_on_realistic():
    sc = thesis()
    seen = []
    run_model(sc, lambda obs: seen.append(obs.target.position_ned.copy()) or Setpoint(np.array([0.3, 5.8, -1.0])),
              seed=2, duration_s=3.0, physics="realistic", herder_start_ne=(0.3, 5.8))
    err = np.array(seen) - np.array([sc.target.x_m, sc.target.y_m, 0.0])
    assert 0.0007 < float(np.std(err)) < 0.0013
    assert math.isclose(float(np.mean(err)), 0.0, abs_tol=3e-4)
