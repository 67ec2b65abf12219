"""The 1.5 kg drone model: parameters from data, derived figures, and the URDF PyBullet loads."""

from __future__ import annotations

import math

import pybullet as p
import pytest

from skylane.sim.drone import hover_rpm, load_drone_model, rotor_positions_m, thrust_to_weight, urdf_text


def test_default_model_is_the_documented_1p5kg_quad() -> None:
    d = load_drone_model()
    assert d.name == "skylane-quad-1.5kg"
    assert d.mass_kg == 1.5
    # motorConstant 5.84e-6 N/(rad/s)^2 converted to RPM
    assert d.kf_n_per_rpm2 == pytest.approx(5.84e-6 * (2 * math.pi / 60) ** 2, rel=1e-4)
    assert d.km_nm_per_rpm2 / d.kf_n_per_rpm2 == pytest.approx(0.06, rel=1e-3)
    assert 1.8 < thrust_to_weight(d) < 2.0
    assert d.rpm_min < hover_rpm(d) < d.rpm_max
    assert hover_rpm(d) == pytest.approx(7579, abs=2)


def test_unknown_model_is_refused_with_the_choices() -> None:
    with pytest.raises(ValueError, match=r"unknown drone model 'nope'.*default"):
        load_drone_model("nope")


def test_rotor_geometry_reproduces_the_paper_torque_rows() -> None:
    d = load_drone_model()
    r = rotor_positions_m(d)
    a = d.arm_length_m / math.sqrt(2)
    # τ = r × (0, 0, F): τx = y·F, τy = −x·F
    assert list(r[:, 1] / a) == [1, -1, -1, 1]
    assert list(-r[:, 0] / a) == [1, 1, -1, -1]


def test_urdf_is_a_single_body_with_the_model_mass_and_inertia(tmp_path) -> None:
    d = load_drone_model()
    path = tmp_path / "q.urdf"
    path.write_text(urdf_text(d))
    cid = p.connect(p.DIRECT)
    try:
        uid = p.loadURDF(str(path), flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        assert p.getNumJoints(uid, physicsClientId=cid) == 0
        info = p.getDynamicsInfo(uid, -1, physicsClientId=cid)
        assert info[0] == pytest.approx(1.5)
        assert info[2] == pytest.approx(d.inertia_kgm2)
    finally:
        p.disconnect(cid)
