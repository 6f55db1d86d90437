"""The scenario file: one herding problem, validated.

A scenario is JSON (see docs/scenarios.md and scenarios/*.json). Coordinates are
arena metres with the origin at one corner of the floor: ``x_m`` runs across the
arena's width and ``y_m`` along its length. Inside the service the arena frame
*is* the horizontal part of NED (north = x_m, east = y_m, down = -height), so
no conversion is needed between a scenario and the service's NED frame.

This module only validates; reading the file is the caller's business
(``Scenario.model_validate_json(path.read_text())``), which keeps ``planning``
free of I/O.
"""
from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

CostModelName = Literal["none", "thesis", "inflation", "herder"]
CurveKind = Literal["bezier", "cubic"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class ArenaSpec(_Strict):
    width_m: float = Field(gt=0, le=1000, description="Extent along x, metres.")
    length_m: float = Field(gt=0, le=1000, description="Extent along y, metres.")
    resolution_m: float = Field(gt=0, le=10, description="Grid cell size, metres.")


class PointSpec(_Strict):
    x_m: float
    y_m: float


class SheetSpec(PointSpec):
    """A paper sheet on the floor: the target or an untargeted one (an obstacle)."""

    name: str = Field(min_length=1, description="Rigid-body name in the mocap stream.")
    radius_m: float = Field(default=0.1, gt=0, le=10, description="Physical radius of the sheet.")


class GoalSpec(PointSpec):
    tolerance_m: float = Field(default=0.5, gt=0, description="Mission completes inside this radius.")


class CostSpec(_Strict):
    """Which cost model A* uses, and its parameters (see planning.costs)."""

    model: CostModelName = "herder"
    d_corr_m: float = Field(default=0.4, gt=0, description="No target path within this of an obstacle.")
    k_weight: float = Field(default=1.0e4, gt=0, description="Thesis equation (1) weight.")
    inflation_gain: float = Field(default=1.0, ge=0, description="Peak proximity penalty just outside d_corr.")
    inflation_decay_m: float = Field(default=0.25, gt=0, description="e-folding distance of the penalty.")
    herder_gain: float = Field(default=4.0, ge=0, description="Peak of the herder-room penalty.")


# The herding height: the lowest the reference study's figures cover (0.6-1.5 m). Lower, the jet lands
# closer under the herder's tilt and sooner, and its gusts reach less far: on the tuning layouts 0.6 m
# against 1.0 m completed more runs and moved sheets in half as many, on both physics profiles
# (docs/herding-physics.md, "The herding height").
DEFAULT_FLIGHT_HEIGHT_M = 0.6


class HerderSpec(_Strict):
    name: str = Field(default="herder", min_length=1)
    flight_height_m: float = Field(default=DEFAULT_FLIGHT_HEIGHT_M, gt=0, le=10,
                                   description="Herding height of the rotors over the floor.")
    standoff_m: float = Field(default=0.55, gt=0, le=5, description="Herder distance behind the target.")
    disturbance_radius_m: float = Field(
        default=0.8, gt=0, le=5, description="An untargeted sheet closer than this to the herder moves."
    )
    takeoff: PointSpec | None = Field(
        default=None,
        description="Where the herder stands before take-off (its pad), arena metres. Unset: the live mission "
                    "takes off wherever the vehicle stands; the model-level simulator starts it behind the target.",
    )
    landing: PointSpec | None = Field(
        default=None,
        description="Where the herder lands after herding, arena metres. Unset: the point of the floor nearest "
                    "the herder whose downwash reaches no sheet (the keep-out from each, the target included).",
    )


# The herder cannot push a sheet faster than it slides with the herder at its smallest standoff: about
# 1.0 m/s for a nominal sheet 0.40 m ahead (docs/controller.md, section 1, the push-speed table).
TARGET_SPEED_LIMIT_M_S = 1.0


class PlannerSpec(_Strict):
    any_angle: bool = True
    curve: CurveKind = "cubic"
    corner_cut: bool = False
    max_speed_m_s: float | None = Field(
        default=TARGET_SPEED_LIMIT_M_S, gt=0,
        description="The target's planned speed at most this: a desired time that needs more is refused "
                    "(desired_time_infeasible, with the shortest feasible time). The default is the steady push "
                    "speed at the smallest standoff (docs/herding-physics.md); null: no limit.")
    max_acc_m_s2: float | None = Field(default=None, gt=0)
    turn_acc_m_s2: float | None = Field(
        default=None, gt=0, description="On a bend of curvature k the desired point goes at most sqrt(turn_acc / k) "
                                        "(m/s^2; unset: no bend limit); it makes up the time on the straights.")


class Scenario(_Strict):
    name: str
    description: str = ""
    arena: ArenaSpec
    target: SheetSpec
    obstacles: list[SheetSpec] = Field(default_factory=list)
    goal: GoalSpec
    desired_time_s: float = Field(gt=0, le=3600, description="Time for the target to reach the goal.")
    cost: CostSpec = Field(default_factory=CostSpec)
    herder: HerderSpec = Field(default_factory=HerderSpec)
    planner: PlannerSpec = Field(default_factory=PlannerSpec)

    @model_validator(mode="after")
    def _names_and_bounds(self) -> "Scenario":
        names = [self.herder.name, self.target.name, *(o.name for o in self.obstacles)]
        if len(set(names)) != len(names):
            raise ValueError(f"rigid-body names must be unique, got {names}")
        points: list[tuple[str, PointSpec]] = [("target", self.target), ("goal", self.goal),
                                               *((o.name, o) for o in self.obstacles)]
        if self.herder.takeoff is not None:
            points.append(("herder take-off pad", self.herder.takeoff))
        if self.herder.landing is not None:
            points.append(("herder landing spot", self.herder.landing))
        for label, p in points:
            if not (0 <= p.x_m <= self.arena.width_m and 0 <= p.y_m <= self.arena.length_m):
                raise ValueError(
                    f"{label} at ({p.x_m}, {p.y_m}) m lies outside the "
                    f"{self.arena.width_m} x {self.arena.length_m} m arena"
                )
        return self
