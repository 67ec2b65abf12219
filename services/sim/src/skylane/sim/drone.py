"""The quadrotor model: parameters stored as data (``data/<name>.yaml``) and the single-body URDF built from them.

Rotor geometry follows the paper's X-configuration torque equations: with ``a = L/√2`` the rotors sit at
``r_1 = (−a, +a)``, ``r_2 = (−a, −a)``, ``r_3 = (+a, −a)``, ``r_4 = (+a, +a)`` in body axes (x forward,
y left, z up), which is exactly what makes ``τx = a(F1 − F2 − F3 + F4)`` and ``τy = a(F1 + F2 − F3 − F4)``.
"""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import numpy as np
import yaml

from skylane.schemas import DroneModel

DATA_DIR = Path(__file__).parent / "data"
_ALIASES = {"default": "skylane-quad-1.5kg"}


def available_models() -> list[str]:
    return sorted(p.stem for p in DATA_DIR.glob("*.yaml"))


@cache
def load_drone_model(name: str = "default") -> DroneModel:
    """Load a drone parameters file by name ('default' = the 1.5 kg Iris-class quadrotor)."""
    stem = _ALIASES.get(name, name)
    path = DATA_DIR / f"{stem}.yaml"
    if not path.is_file():
        raise ValueError(f"unknown drone model {name!r}: choose one of {['default', *available_models()]}")
    return DroneModel.model_validate(yaml.safe_load(path.read_text()))


def rotor_positions_m(drone: DroneModel) -> np.ndarray:
    """Rotor hub positions in body axes, shape (4, 3), ordered as the paper's motors 1..4."""
    a = drone.arm_length_m / math.sqrt(2.0)
    return np.array([[-a, a, 0.0], [-a, -a, 0.0], [a, -a, 0.0], [a, a, 0.0]])


def hover_rpm(drone: DroneModel) -> float:
    """RPM at which four rotors carry the weight (no ground effect)."""
    return math.sqrt(drone.mass_kg * drone.gravity_mps2 / (4.0 * drone.kf_n_per_rpm2))


def thrust_to_weight(drone: DroneModel) -> float:
    return 4.0 * drone.kf_n_per_rpm2 * drone.rpm_max**2 / (drone.mass_kg * drone.gravity_mps2)


def urdf_text(drone: DroneModel) -> str:
    """A single-link URDF (no massless fixed links): mass, principal inertia and the collision box."""
    ixx, iyy, izz = drone.inertia_kgm2
    hx, hy, hz = drone.body_half_extents_m
    return f"""<?xml version="1.0"?>
<robot name="{drone.name}">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="{drone.mass_kg}"/>
      <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="{2 * hx} {2 * hy} {2 * hz}"/></geometry>
    </collision>
  </link>
</robot>
"""
