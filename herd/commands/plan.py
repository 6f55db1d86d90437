"""``herd plan SCENARIO``: plan the target's path only; write plan.json and plan.png."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from herd.commands.scenario import ScenarioArg, load_scenario
from planning.errors import PlanningError
from planning.planner import Plan, plan_scenario
from planning.scenario import CostModelName, CurveKind


def write_plan(plan: Plan, out_dir: Path) -> tuple[Path, Path]:
    from gcs.plots import plan_figure

    out_dir.mkdir(parents=True, exist_ok=True)
    json_path = out_dir / "plan.json"
    json_path.write_text(json.dumps(plan.to_dict(), indent=1))
    png_path = plan_figure(plan, out_dir / "plan.png")
    return json_path, png_path


def describe_plan(plan: Plan) -> str:
    cc, hc = plan.curve_clearance, plan.herder_clearance
    lines = [
        f"plan {plan.name}: cost {plan.options.cost.model}, {plan.grid.n_rows} x {plan.grid.n_cols} nodes "
        f"(n_total {plan.grid.n_total}), {len(plan.node_cells)} A* nodes, {len(plan.waypoint_index)} waypoints",
        f"  path {plan.trajectory.length_m:.2f} m in {plan.trajectory.duration_s:g} s "
        f"({plan.trajectory.time_law.cruise_m_s:.3f} m/s), search expanded {plan.expanded} nodes",
        f"  curve clearance {cc.min_distance_m:.3f} m (d_corr {cc.required_m} m) at {cc.obstacle}",
    ]
    if hc is not None:
        lines.append(f"  herder clearance {hc.min_distance_m:.3f} m (required {hc.required_m:.2f} m: the disturbance "
                     f"radius and the plan's margin) at {hc.obstacle}, t = {hc.at_t_s:.1f} s: "
                     f"{'ok' if hc.ok else 'TOO CLOSE'}")
    lines.append("  timings " + ", ".join(f"{k} {v:.2f}" for k, v in plan.timings_ms.items()))
    lines += [f"  warning: {w}" for w in plan.warnings]
    return "\n".join(lines)


def plan(
    scenario: ScenarioArg,
    cost: Annotated[Optional[CostModelName], typer.Option(
        help="Cost model: none (ignore obstacles), thesis (equation 1), inflation (costmap-style "
             "proximity penalty), herder (inflation plus room for the herder). Default: the scenario's.")] = None,
    any_angle: Annotated[Optional[bool], typer.Option(
        "--any-angle/--grid-angles",
        help="Shortcut the 45-degree grid path by line of sight (same clearance). Default: the scenario's.")] = None,
    curve: Annotated[Optional[CurveKind], typer.Option(
        help="bezier: one Bezier through all nodes (thesis eq. 2); cubic: C2 chain of cubic Beziers. "
             "Default: the scenario's.")] = None,
    desired_time: Annotated[Optional[float], typer.Option(
        "--desired-time", help="Time for the target to reach the goal, seconds. Default: the scenario's.")] = None,
    out: Annotated[Path, typer.Option(help="Directory for plan.json and plan.png.")] = Path("out/plan"),
) -> None:
    """Plan the target's path for a scenario; write plan.json and plan.png."""
    sc = load_scenario(scenario)
    overrides: dict = {}
    if cost is not None:
        overrides["cost_model"] = cost
    if any_angle is not None:
        overrides["any_angle"] = any_angle
    if curve is not None:
        overrides["curve"] = curve
    if desired_time is not None:
        overrides["desired_time_s"] = desired_time
    try:
        result = plan_scenario(sc, **overrides)
    except PlanningError as exc:
        typer.secho(f"cannot plan {scenario}: {exc.message} [{exc.code}]", err=True, fg="red")
        raise typer.Exit(2) from None
    json_path, png_path = write_plan(result, out)
    typer.echo(describe_plan(result))
    typer.echo(f"wrote {json_path} and {png_path}")
