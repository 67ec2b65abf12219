"""Physical world and sim settings (part of the scenario). Owner: the sim service."""

from __future__ import annotations

from enum import Enum

from pydantic import Field, model_validator

from .base import Model


class PhysicsBackend(str, Enum):
    pybullet = "pybullet"
    vectorized = "vectorized"


class Traffic(str, Enum):
    """How missions are generated from the seed (docs/metrics.md, "Traffic")."""

    corridor = "corridor"  # every UAV west → east along one corridor (the original generator, bit for bit)
    mixed = "mixed"  # both directions on shared lanes, a crossing north-south corridor, lane/altitude changes


class NoFlyZone(Model):
    """A static vertical cylinder from the ground up to ``height_m``."""

    center_xy_m: tuple[float, float]
    radius_m: float = Field(gt=0)
    height_m: float = Field(default=300.0, gt=0)


class Mission(Model):
    """An explicit transit mission (instead of a generated one)."""

    origin_m: tuple[float, float, float]
    target_m: tuple[float, float, float]


class SimConfig(Model):
    backend: PhysicsBackend = Field(default=PhysicsBackend.pybullet, description="Physics backend.")
    physics_hz: int = Field(default=240, gt=0, description="Physics integration rate.")
    decision_hz: int = Field(default=20, gt=0, description="Decision rate = 1/T_fast.")
    airspace_m: tuple[float, float, float] = Field(default=(1000.0, 1000.0, 300.0), description="x, y, z extent.")
    no_fly_zones: list[NoFlyZone] = Field(
        default_factory=lambda: [NoFlyZone(center_xy_m=(500.0, 500.0), radius_m=60.0, height_m=300.0)]
    )
    d_safe_m: float = Field(default=5.0, gt=0, description="Minimum separation; closer pairs count as collisions.")
    perception_radius_m: float = Field(default=60.0, gt=0, description="Neighbours within this range are observed.")
    altitude_band_m: tuple[float, float] = Field(default=(100.0, 300.0), description="Corridor altitudes.")
    target_radius_m: float = Field(default=10.0, gt=0, description="A mission completes within this distance.")
    position_noise_std_m: float = Field(default=0.5, ge=0)
    velocity_noise_std_mps: float = Field(default=0.1, ge=0)
    attitude_noise_std_rad: float = Field(default=0.005, ge=0)
    rate_noise_std_radps: float = Field(default=0.01, ge=0)
    rpm_noise_std: float = Field(default=5.0, ge=0)
    corridor_width_m: float = Field(
        default=300.0, gt=0, description="Width (y) of the highway corridor, centred on the airspace's mid-line y."
    )
    spawn_margin_m: float = Field(
        default=150.0,
        ge=0,
        description="Distance of the spawn/target boxes from the x edges; 150 m: missions of 480-743 m (seeds 0-49).",
    )
    spawn_depth_m: float = Field(
        default=120.0, gt=0, description="Along-corridor (x) depth of the origin box (west end) and target box (east)."
    )
    spawn_spacing_m: float = Field(
        default=15.0, gt=0, description="Lattice pitch of origin/target slots; must exceed 2·d_safe_m."
    )
    crash_distance_m: float = Field(
        default=1.0, gt=0, description="Pairs closer than this touch physically: both crash and leave the episode."
    )
    pybullet_force_hz: int = Field(
        default=80,
        gt=0,
        description="PyBullet backend: rotor forces are re-applied at this rate (body-frame, held in between) while "
        "PyBullet integrates at physics_hz; must divide physics_hz and be a multiple of decision_hz.",
    )
    drone_model: str = Field(default="default", pattern=r"^[A-Za-z0-9_.-]{1,64}$", description="Drone parameters file.")
    missions: list[Mission] | None = Field(
        default=None, description="Explicit missions, one per UAV (None: generated from the seed)."
    )
    traffic: Traffic = Field(
        default=Traffic.corridor,
        description="Generated missions: 'corridor' = all west → east in the x corridor (the original generator); "
        "'mixed' = both directions on lanes shared by the two directions, a north-south corridor crossing it "
        "(crossing_share of the UAVs), and lane changes with altitude changes between origin and target.",
    )
    lanes_per_corridor: int = Field(
        default=3,
        ge=1,
        le=32,
        description="Traffic 'mixed': lanes per corridor, each at its own lateral offset and altitude and flown in "
        "both directions; a UAV starts on one lane and ends on a lane drawn independently (so it may change lane "
        "and altitude). Fewer lanes: more head-on conflicts.",
    )
    crossing_share: float = Field(
        default=0.5,
        ge=0.0,
        le=1.0,
        description="Traffic 'mixed': fraction of the UAVs (rounded) on the north-south corridor, centred on x = X/2, "
        "corridor_width_m wide, crossing the east-west one.",
    )
    record_uav_series: bool = Field(
        default=False,
        description="Write runs/<episode>/uav_series.csv: one row per UAV per tick (position, attitude, body rates, "
        "serving node, SINR, rate, distance to target; docs/metrics.md). Off: nothing is recorded.",
    )

    @model_validator(mode="after")
    def _substeps_integral(self) -> SimConfig:
        if self.physics_hz % self.decision_hz:
            raise ValueError(f"physics_hz ({self.physics_hz}) must be a multiple of decision_hz ({self.decision_hz})")
        return self

    @property
    def tick_s(self) -> float:
        return 1.0 / self.decision_hz

    @property
    def substeps(self) -> int:
        return self.physics_hz // self.decision_hz
