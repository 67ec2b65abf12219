"""Physical world: the drone model the sim publishes, world state, per-UAV observations."""

from __future__ import annotations

from pydantic import Field

from .base import Message, Model, NodeId, TickMessage, UavId, Vec3, Vec4


class DroneModel(Message):
    """Physical parameters of the quadrotor, published by the sim at episode start.

    The motion decoder (the paper's G) needs these to map thrust/torque demands to RPMs;
    it receives them through the contract instead of importing sim code.
    """

    name: str = Field(description="Model name, e.g. 'skylane-quad-1.5kg'.")
    mass_kg: float = Field(gt=0)
    arm_length_m: float = Field(gt=0, description="Centre to rotor axis.")
    inertia_kgm2: Vec3 = Field(description="Principal moments (Ixx, Iyy, Izz).")
    kf_n_per_rpm2: float = Field(gt=0, description="Thrust per rotor = kf·P², P in RPM.")
    km_nm_per_rpm2: float = Field(gt=0, description="Yaw moment per rotor = km·P².")
    prop_radius_m: float = Field(gt=0)
    rpm_min: float = Field(ge=0)
    rpm_max: float = Field(gt=0)
    drag_coeff_n_s_per_m: Vec3 = Field(description="Diagonal linear drag D (body axes), force = −D·v.")
    ground_effect_coeff: float = Field(ge=0, description="k_G in G_k = k_G·kF·(r_P/(4h))²·P².")
    ground_effect_max_gain: float = Field(
        default=1.0, ge=0, description="Cap on G_k/F_k so the model stays finite as h → 0."
    )
    body_half_extents_m: Vec3 = Field(
        default=(0.31, 0.31, 0.06), description="Collision box half sizes (frame + propeller discs)."
    )
    gravity_mps2: float = Field(default=9.81, gt=0)
    rotor_spin: Vec4 = Field(
        default=(1.0, -1.0, 1.0, -1.0), description="Yaw-moment sign per rotor: τz = Σ spin_k·km·P_k²."
    )


class UavKinematics(Model):
    """True (noise-free) kinematic state of one UAV."""

    position_m: Vec3
    velocity_mps: Vec3
    euler_rad: Vec3 = Field(description="Roll, pitch, yaw.")
    angular_velocity_radps: Vec3 = Field(description="Body rates p, q, r.")
    rpm: Vec4


class WorldState(TickMessage):
    """The physical world at tick k (ground truth; for the channel, the recorder and metrics, never for agents)."""

    sim_time_s: float = Field(ge=0)
    uavs: list[UavKinematics]
    targets_m: list[Vec3] = Field(description="Mission destination per UAV.")
    active: list[bool] = Field(description="False once a UAV finished its mission or left the game.")
    collisions: list[tuple[UavId, UavId]] = Field(default_factory=list, description="Pairs closer than d_safe.")
    no_fly_entries: list[UavId] = Field(default_factory=list)
    out_of_airspace: list[UavId] = Field(default_factory=list)
    ground_contacts: list[UavId] = Field(default_factory=list)
    completed: list[UavId] = Field(default_factory=list, description="UAVs that reached their target this tick.")


class Neighbour(Model):
    """Another UAV within the perception radius, relative to the observer."""

    uav_id: UavId
    rel_position_m: Vec3
    rel_velocity_mps: Vec3


class UavObservation(TickMessage):
    """The paper's o^m_t: noisy own kinematics, neighbours, and the telecom state. Only this UAV's view."""

    uav_id: UavId
    position_m: Vec3
    velocity_mps: Vec3
    euler_rad: Vec3
    angular_velocity_radps: Vec3
    rpm: Vec4
    neighbours: list[Neighbour] = Field(default_factory=list)
    target_m: Vec3 = Field(description="This UAV's mission destination.")
    serving_node: NodeId | None = Field(description="None = outage (no node could take it).")
    serving_distance_m: float | None = Field(default=None, ge=0)
    sinr_db: float | None = None
    rate_bps: float | None = Field(default=None, ge=0)
    weighted_rate_bps: float | None = Field(default=None, ge=0)
    haps_directive: str | None = Field(
        default=None, description="'offload' or 'recall' if the HAPS directive of this HAPS tick names this UAV."
    )
    last_reward: list[float] | None = Field(
        default=None, description="Reward vector of the previous tick [R_tran, R_tele, -C_safe, -C_HO]."
    )
    llm_tick: bool = Field(default=False, description="True when the semantic directive must be refreshed now.")
    haps_tick: bool = Field(default=False)
