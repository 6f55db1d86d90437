"""Service configuration: profiles (sim, sitl, lab) in a TOML file, with environment overrides.

Where settings come from, highest first:

1. environment variables ``HERD_...`` (nested with ``__``): ``HERD_PROFILE=sitl``,
   ``HERD_PROFILES__LAB__VEHICLE__URL=serial:///dev/ttyACM0:921600``, ``HERD_API_TOKEN=...``;
2. the TOML file named by ``HERD_CONFIG``, else ``./herd.toml`` when it exists;
3. the defaults below (``sim``: the embedded simulator on loopback; ``sitl``: PX4 SITL's
   offboard link, ``udpin://0.0.0.0:14540``; ``lab``: a MAVSDK URL you set, mocap forwarded to PX4).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict, TomlConfigSettingsSource

from telemetry.mocap.client import MocapSettings

ProfileName = Literal["sim", "sitl", "lab"]
# PX4's own default home (Zurich) at altitude 0: any point will do indoors; altitude 0 leaves a PX4 that was
# given no origin before with its local height unchanged (docs/vehicle-link.md, section 4).
INDOOR_ORIGIN = (47.397742, 8.545594, 0.0)


class VehicleLinkSettings(BaseModel):
    """How the service reaches the autopilot through MAVSDK."""

    model_config = ConfigDict(extra="forbid")

    url: str = Field(description="MAVSDK connection URL, e.g. udpin://127.0.0.1:14540 or serial:///dev/ttyACM0:921600")
    connect_timeout_s: float = Field(default=10.0, gt=0)
    command_timeout_s: float = Field(default=5.0, gt=0, description="Give up on an action after this long.")
    setpoint_rate_hz: float = Field(default=50.0, gt=2, le=200)
    prestream_s: float = Field(default=1.0, ge=0.5, description="Setpoints streamed before offboard start.")
    watchdog_timeout_s: float = Field(
        default=0.35, gt=0, description="No fresh setpoint this long: the watchdog holds (and lands after "
                                        "hold_before_land_s). At least WATCHDOG_AFTER_MOCAP_S more than the mocap "
                                        "hold (staleness.hold_after_s), which decides first when frames stop.")
    hold_before_land_s: float = Field(default=2.0, ge=0, description="The watchdog's hold before its LAND.")
    takeoff_tolerance_m: float = Field(
        default=0.3, gt=0, le=1.0, description="Take-off is done once the height has settled within this of the "
                                               "herding height (or PX4 reports it complete); offboard then flies "
                                               "the exact height.")
    forward_mocap: bool = Field(default=False, description=(
        "Send the herder's mocap pose to PX4 (indoor flight). Off when `herd relay` forwards it instead."))
    relay_url: str | None = Field(default=None, description=(
        "`herd relay`'s own MAVSDK URL to the same vehicle: a link apart from `url`, so that the mocap reaches "
        "PX4 when the service is down (sitl: PX4's onboard-payload link; lab: a second telemetry port or a "
        "MAVLink router endpoint)."))
    mocap_forward_message: Literal["odometry", "vision_position_estimate"] = Field(
        default="odometry", description="odometry: ODOMETRY in LOCAL_NED with velocity (what PX4's EKF2 fuses best); "
                                        "vision_position_estimate: position and attitude only.")
    mocap_forward_rate_hz: float = Field(default=40.0, ge=30, le=50)
    mocap_position_sd_m: float = Field(default=0.003, gt=0, description="Forwarded pose's position standard deviation.")
    mocap_attitude_sd_rad: float = Field(default=0.02, gt=0)
    mocap_velocity_sd_m_s: float = Field(default=0.03, gt=0)
    global_origin: tuple[float, float, float] | None = Field(
        default=None, description="(lat deg, lon deg, alt m) given to PX4's estimator when it has no global origin "
                                  "(indoors: no GPS), before mocap is forwarded; None: leave it to the lab.")


class MocapStaleness(BaseModel):
    model_config = ConfigDict(extra="forbid")

    hold_after_s: float = Field(default=0.25, gt=0, description="No frame, or herder or target unseen, this "
                                                                 "long: the mission's failsafe holds.")
    land_after_s: float = Field(default=1.0, gt=0, description="Unseen this long: the held vehicle lands.")

    @model_validator(mode="after")
    def _land_after_hold(self) -> MocapStaleness:
        if self.land_after_s <= self.hold_after_s:
            raise ValueError(f"staleness.land_after_s ({self.land_after_s:g} s) must be longer than "
                             f"staleness.hold_after_s ({self.hold_after_s:g} s): the vehicle holds first, then lands")
        return self


WATCHDOG_AFTER_MOCAP_S = 0.1  # the watchdog waits at least this much longer than the mocap hold


class RateLimits(BaseModel):
    """Per client (its address), a token bucket for each class of request: a burst, refilled at a rate.
    Beyond it the API answers 429 with ``Retry-After``."""

    model_config = ConfigDict(extra="forbid")

    plans_per_minute: float = Field(default=30.0, gt=0, description="POST /plans (each one is a search).")
    plans_burst: int = Field(default=5, ge=1)
    heavy_per_minute: float = Field(default=120.0, gt=0, description=(
        "Heavy reads: cost maps, plots, exports, replays, scores."))
    heavy_burst: int = Field(default=20, ge=1)


class Profile(BaseModel):
    model_config = ConfigDict(extra="forbid")

    vehicle: VehicleLinkSettings
    mocap: MocapSettings = Field(default_factory=MocapSettings)
    staleness: MocapStaleness = Field(default_factory=MocapStaleness)

    @model_validator(mode="after")
    def _watchdog_after_mocap_hold(self) -> Profile:
        """When mocap frames stop, setpoints stop too: the mission's mocap failsafe must decide (and say
        "mocap lost") before the watchdog would call the same silence a stalled control loop."""
        watchdog_s, hold_s = self.vehicle.watchdog_timeout_s, self.staleness.hold_after_s
        if watchdog_s < hold_s + WATCHDOG_AFTER_MOCAP_S - 1e-9:
            raise ValueError(f"vehicle.watchdog_timeout_s ({watchdog_s:g} s) must be at least "
                             f"{WATCHDOG_AFTER_MOCAP_S:g} s longer than staleness.hold_after_s ({hold_s:g} s), so "
                             "that a mocap outage is reported as mocap lost, not as a stalled control loop")
        return self


def _default_profiles() -> dict[str, Profile]:
    return {
        "sim": Profile(vehicle=VehicleLinkSettings(url="udpin://127.0.0.1:14540")),
        "sitl": Profile(vehicle=VehicleLinkSettings(url="udpin://0.0.0.0:14540", connect_timeout_s=30.0,
                                                    forward_mocap=True, global_origin=INDOOR_ORIGIN,
                                                    relay_url="udpin://0.0.0.0:14030")),
        "lab": Profile(vehicle=VehicleLinkSettings(url="serial:///dev/ttyACM0:921600", forward_mocap=True,
                                                   global_origin=INDOOR_ORIGIN)),
    }


class ServiceSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="HERD_", env_nested_delimiter="__", extra="forbid")

    profile: ProfileName = "sim"
    scenario: Path = Field(default=Path("scenarios/thesis_experiment.json"),
                           description="The site: arena, rigid-body names, default goal and time.")
    profiles: dict[str, Profile] = Field(default_factory=_default_profiles)
    data_dir: Path = Path("data")
    mission_timeout_s: float = Field(default=120.0, gt=0)
    herder_body: str = Field(default="herder", description="Mocap rigid body forwarded to PX4 between missions.")
    plan_stale_after_m: float = Field(
        default=0.15, gt=0, description="A mission is refused at its start when its target or a sheet has moved "
                                        "more than this from where its plan has it (or a tracked sheet is not in "
                                        "the plan), and held and stopped when a sheet moves this far, or appears, "
                                        "while the herder flies.")
    api_host: str = "127.0.0.1"
    api_port: int = Field(default=8000, ge=1, le=65535)
    api_token: str | None = Field(default=None, repr=False)
    api_read_token: str | None = Field(default=None, repr=False, description=(
        "A token that reads (mocap, plans, cost maps, missions, the stream) but changes nothing; the control "
        "token reads too."))
    plan_store_max_bytes: int = Field(default=2 * 1024 ** 3, ge=1024 ** 2, description=(
        "The plan store's bound: every plan's JSON, grids and rendered responses; the oldest plans no mission "
        "holds are evicted beyond it."))
    rate_limits: RateLimits = Field(default_factory=RateLimits)
    plan_cache_dir: Path | None = Field(default=None, description=(
        "Where plans keep their grids and rendered responses (default: <data_dir>/plan-cache). Elsewhere when the "
        "data directory's disk is small: they take room the telemetry store's space rule counts on."))
    control_nice: int | None = Field(default=None, ge=-20, le=19, description=(
        "The service's threads' niceness while its control loop runs (e.g. -10: ahead of other processes on a "
        "busy machine; needs root or CAP_SYS_NICE). Unset: left alone."))
    control_realtime_priority: int | None = Field(default=None, ge=1, le=99, description=(
        "Run the control thread alone under SCHED_FIFO at this priority (Linux; root or CAP_SYS_NICE). Unset: not."))
    cors_origins: list[str] = Field(default_factory=list)

    @field_validator("profiles", mode="before")
    @classmethod
    def _merge_with_default_profiles(cls, given):
        """An override (environment or file) changes only what it names; the other built-in
        profiles and fields stay as they are."""
        if not isinstance(given, dict):
            return given
        merged = {name: p.model_dump() for name, p in _default_profiles().items()}
        for name, value in given.items():
            value = value.model_dump() if isinstance(value, BaseModel) else value
            merged[name] = _deep_merge(merged.get(name, {}), value) if isinstance(value, dict) else value
        return merged

    @classmethod
    def settings_customise_sources(cls, settings_cls, init_settings, env_settings, dotenv_settings,
                                   file_secret_settings) -> tuple[PydanticBaseSettingsSource, ...]:
        path = config_path()
        sources: list[PydanticBaseSettingsSource] = [init_settings, env_settings]
        if path is not None:
            sources.append(TomlConfigSettingsSource(settings_cls, toml_file=path))
        return tuple(sources)

    @property
    def plan_cache_root(self) -> Path:
        return self.data_dir / "plan-cache" if self.plan_cache_dir is None else self.plan_cache_dir

    @property
    def active(self) -> Profile:
        try:
            return self.profiles[self.profile]
        except KeyError:
            raise ValueError(f"profile {self.profile!r} is not defined; have {sorted(self.profiles)}") from None


def _deep_merge(base: dict, override: dict) -> dict:
    out = dict(base)
    for key, value in override.items():
        out[key] = _deep_merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def config_path() -> Path | None:
    """The TOML file in force: ``$HERD_CONFIG``, else ``./herd.toml`` if present."""
    named = os.environ.get("HERD_CONFIG")
    if named:
        path = Path(named)
        if not path.is_file():
            raise FileNotFoundError(f"HERD_CONFIG names {path}, which does not exist")
        return path
    local = Path("herd.toml")
    return local if local.is_file() else None
