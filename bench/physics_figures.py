"""The simulator's herding figures, per physics profile: the tables of docs/simulator-physics.md section 3.

Measured on the model-level simulator (compiled kernel), a hovering herder and one sheet, for the
``realistic`` profile against its peer, ``nominal`` (the model the controller was tuned on):

1. the break-free ring and the sliding reach of a nominal sheet, mean flow, at each ``--height``
   (default 0.6 m, the default herding height, and 1.0 m; 5 mm grid);
2. how far a hovering herder disturbs a resting sheet once gusts and jitter are on: the share of
   runs (3 s of hover, ``--seeds`` seeds) in which the sheet moved more than 2 mm, per distance,
   for nominal sheets and for +-30 % sheets, at each ``--height``; "disturbance radius" = the largest
   distance at which at least 5 % of runs moved it;
3. the share of +-30 % sheets that did not move at all with the herder hovering 2 s at 0.55 m or
   0.50 m behind them, at h = 0.6, 1.0 and 1.5 m (``--spread-seeds`` seeds);
4. the herder's hover jitter (horizontal RMS about its setpoint, 60 s).

    .venv/bin/python bench/physics_figures.py [--seeds 40] [--spread-seeds 300]     # about two minutes
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from planning.scenario import Scenario  # noqa: E402
from sim.airflow import pressure_load_n, wall_jet_speed_m_s  # noqa: E402
from sim.model import run_model  # noqa: E402
from sim.physics import PROFILE_NAMES, physics_profile  # noqa: E402
from sim.quadrotor import Setpoint  # noqa: E402
from sim.world import World  # noqa: E402

G = 9.80665


def one_sheet(height_m: float = 1.0) -> Scenario:
    return Scenario.model_validate({
        "name": "one-sheet", "arena": {"width_m": 4.0, "length_m": 4.0, "resolution_m": 0.1},
        "target": {"name": "sheet", "x_m": 2.0, "y_m": 2.0}, "goal": {"x_m": 2.0, "y_m": 3.8},
        "desired_time_s": 10.0, "herder": {"flight_height_m": height_m},
    })


def ring_and_reach(profile: str, height_m: float = 1.0) -> tuple[float, float, float, float]:
    """(ring inner, ring outer, sliding reach, push margin) for the profile's nominal sheet, mean flow,
    the herder hovering ``height_m`` over the floor."""
    prof = physics_profile(profile)
    sheet, calm = prof.sheet, replace(prof.airflow, turbulence_intensity=0.0)
    radii = np.round(np.arange(0.30, 0.90001, 0.005), 3)
    free = []
    for r in radii:
        sc = one_sheet(height_m).model_copy(update={"target": one_sheet().target.model_copy(update={"y_m": 1.0 + r})})
        w = World(sc, airflow=calm, sheet_params=sheet)
        for _ in range(5):
            w.step(0.002, np.array([2.0, 1.0, -height_m]), np.zeros(3), 0.5 * G)
        if w.target().position_ned[1] > 1.0 + r:
            free.append(r)

    def push(r: float, mu: float) -> float:
        u = float(wall_jet_speed_m_s(r, 0.5 * G, height_m, calm))
        load = float(pressure_load_n(r, 0.5 * G, height_m, sheet.footprint_area_m2, sheet.footprint_s2_m2, calm))
        return 0.5 * calm.air_density_kg_m3 * sheet.area_eff_m2 * u * u / (mu * (sheet.mass_kg * G + load))

    fine = np.arange(0.3, 1.0, 0.0005)
    reach = max(r for r in fine if push(r, sheet.mu_kinetic) > 1.0)
    margin = max(push(r, sheet.mu_static) for r in fine)
    return min(free), max(free), reach, margin


def moved_share(profile: str, distance_m: float, seeds, spread: float, seconds: float, height_m: float = 1.0,
                threshold_m: float = 0.002) -> float:
    sc = one_sheet(height_m)
    herder = (2.0, 2.0 - distance_m)
    hold = Setpoint(np.array([herder[0], herder[1], -height_m]))
    moved = 0
    for seed in seeds:
        run = run_model(sc, lambda obs: hold, seed=seed, spread=spread, duration_s=seconds, physics=profile,
                        herder_start_ne=herder, sample_rate_hz=10.0)
        moved += run.max_displacement_m("sheet") > threshold_m
    return moved / len(seeds)


def hover_rms(profile: str, seeds) -> float:
    sc = one_sheet()
    hold = Setpoint(np.array([0.5, 0.5, -1.0]))
    out = []
    for seed in seeds:
        run = run_model(sc, lambda obs: hold, seed=seed, duration_s=60.0, physics=profile, herder_start_ne=(0.5, 0.5))
        e = run.herder_position_ned[run.time_s >= 5.0, :2] - (0.5, 0.5)
        out.append(float(np.sqrt(np.mean(np.sum(e * e, axis=1)))))
    return float(np.mean(out))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=40, help="seeds per distance (disturbance radius)")
    ap.add_argument("--spread-seeds", type=int, default=300, help="seeds per cell of the did-not-move table")
    ap.add_argument("--height", type=float, action="append",
                    help="herder height over the floor for sections 1 and 2, repeatable (default: 0.6 and 1.0 m)")
    args = ap.parse_args()
    args.height = args.height or [0.6, 1.0]
    profiles = PROFILE_NAMES

    print("1. nominal sheet, mean flow, T = 4.9 N")
    for h in args.height:
        for p in profiles:
            lo, hi, reach, margin = ring_and_reach(p, h)
            s_eff = physics_profile(p).sheet.area_eff_m2 * 1e3
            print(f"   h = {h:.1f} m  {p:<9}  S_eff {s_eff:.2f}e-3 m^2: breaks free for r in "
                  f"{lo:.3f}-{hi:.3f} m, slides out to {reach:.3f} m, push margin {margin:.2f}")
    print("   (documented, h = 1 m: 0.4-0.65 m, 0.75 m, 1.3-1.7)")

    distances = np.round(np.arange(0.60, 1.2001, 0.05), 2)
    seeds = range(args.seeds)
    print(f"\n2. share of runs in which a resting sheet moved > 2 mm, herder hovering 3 s at distance d "
          f"({args.seeds} seeds)")
    print("   " + " " * 32 + "  ".join(f"{d:5.2f}" for d in distances))
    for h in args.height:
        radius = {}
        for p in profiles:
            for spread in (0.0, 0.3):
                shares = [moved_share(p, float(d), seeds, spread, 3.0, h) for d in distances]
                radius[p, spread] = max((float(d) for d, s in zip(distances, shares, strict=True) if s >= 0.05),
                                        default=float("nan"))
                label = f"h = {h:.1f} m {p}, {'nominal sheets' if spread == 0 else '+-30 % sheets'}"
                print(f"   {label:<32}" + "  ".join(f"{s:5.2f}" for s in shares))
        for spread in (0.0, 0.3):
            n, r = radius["nominal", spread], radius["realistic", spread]
            print(f"   h = {h:.1f} m disturbance radius ({'nominal' if spread == 0 else '+-30 %'} sheets): "
                  f"realistic {r:.2f} m, peer nominal {n:.2f} m, ratio {r / n:.2f}")

    heights = (0.6, 1.0, 1.5)
    spread_seeds = range(args.spread_seeds)
    print(f"\n3. share of +-30 % sheets that did not move at all, herder hovering 2 s behind them "
          f"({args.spread_seeds} seeds)")
    print("   " + " " * 27 + "  ".join(f"h = {h:.1f} m" for h in heights))
    for p in profiles:
        for d in (0.55, 0.50):
            cells = [1.0 - moved_share(p, d, spread_seeds, 0.3, 2.0, h, threshold_m=0.0) for h in heights]
            print(f"   {p:<9} herder {d:.2f} m behind " + "  ".join(f"{c:8.1%}" for c in cells))

    print("\n4. hover jitter, horizontal RMS about the setpoint (4 seeds, 60 s)")
    for p in profiles:
        print(f"   {p:<9} {hover_rms(p, range(4)) * 100:.2f} cm")


if __name__ == "__main__":
    main()
