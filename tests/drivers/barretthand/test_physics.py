"""The emulated hand's contact physics: strain follows the Hunt-Crossley model of each object."""

import math

import pytest
from telehaptic.drivers.barretthand import OBJECTS, Emulator, get_object
from telehaptic.drivers.barretthand.models import BH8_262, BH8_280
from telehaptic.drivers.barretthand.physics import (
    FINGER_LENGTH_M,
    KNUCKLE_OFFSET_M,
    STALL_FORCE_N,
    HandPhysics,
)


def test_presets_are_the_five_seed_objects_over_two_orders_of_magnitude():
    assert list(OBJECTS) == ["sponge", "foam", "tennis_ball", "rubber", "tin_box"]
    stiffness = {name: o.effective_stiffness_n_per_m() for name, o in OBJECTS.items()}
    assert stiffness["tin_box"] / stiffness["sponge"] >= 100.0
    assert stiffness["sponge"] < stiffness["foam"] < stiffness["tennis_ball"]
    assert get_object("Tennis-Ball") is OBJECTS["tennis_ball"]
    with pytest.raises(ValueError, match="unknown object 'brick'"):
        get_object("brick")


@pytest.mark.parametrize("name", list(OBJECTS))
def test_hunt_crossley_force(name):
    obj = OBJECTS[name]
    x, xdot = 0.004, 0.02
    assert obj.force_n(x, xdot) == pytest.approx(obj.k * x**obj.n + obj.lam * x**obj.n * xdot)
    assert obj.force_n(-0.001, 1.0) == 0.0  # no contact, no force
    assert obj.force_n(0.001, -100.0) == 0.0  # separating fast: never pulls
    assert obj.static_force_n(obj.penetration_for_force_m(7.0)) == pytest.approx(7.0)


@pytest.mark.parametrize("model", [BH8_262, BH8_280])
@pytest.mark.parametrize("name", ["sponge", "tennis_ball", "tin_box"])
def test_strain_reads_the_contact_force_while_closing(model, name):
    obj = OBJECTS[name]
    physics = HandPhysics(model, obj)
    finger = physics.motors[1]
    # Start just short of contact: sin(theta_c) = (a - R) / L.
    theta_contact = math.asin((KNUCKLE_OFFSET_M - obj.half_width_m) / FINGER_LENGTH_M)
    finger.position_counts = theta_contact / model.rad_per_count(1) - 50
    finger.velocity_counts_per_s = finger.command_counts_per_s = 0.05 / model.rad_per_count(1)
    seen_contact = False
    for _ in range(400):
        physics.step(0.002)
        theta = physics.angle_rad(1)
        x = obj.half_width_m - KNUCKLE_OFFSET_M + FINGER_LENGTH_M * math.sin(theta)
        theta_dot = finger.velocity_counts_per_s * model.rad_per_count(1)
        xdot = FINGER_LENGTH_M * math.cos(theta) * theta_dot
        expected_force = obj.force_n(x, xdot)
        assert finger.contact_force_n == pytest.approx(expected_force, abs=1e-9)
        expected_strain = (physics.strain_zero_counts[1]
                           + expected_force / physics.strain_gain_n_per_count[1])
        assert abs(physics.strain_counts(1) - min(expected_strain, model.strain_counts_max)) <= 0.5
        seen_contact |= expected_force > 0.5
    assert seen_contact


def test_closing_finger_stalls_at_the_force_limit():
    physics = HandPhysics(BH8_280, OBJECTS["tin_box"])
    finger = physics.motors[2]
    finger.position_counts = 0.0
    finger.command_counts_per_s = 40000.0
    physics.step(2.0)
    assert finger.stalled
    assert finger.contact_force_n == pytest.approx(STALL_FORCE_N, rel=1e-6)
    # Stiffer object -> smaller penetration at the same force.
    soft = HandPhysics(BH8_280, OBJECTS["sponge"])
    soft.motors[2].position_counts = 0.0
    soft.motors[2].command_counts_per_s = 40000.0
    soft.step(4.0)
    assert soft.motors[2].penetration_m > 20 * finger.penetration_m


def test_no_object_no_force_and_joint_limits_hold():
    physics = HandPhysics(BH8_262, None)
    physics.motors[1].command_counts_per_s = 1e6
    physics.motors[4].command_counts_per_s = -1e6
    physics.step(1.0)
    assert physics.motors[1].position_counts == BH8_262.finger_counts_max
    assert physics.motors[4].position_counts == 0.0
    assert physics.motors[1].contact_force_n == 0.0
    assert physics.strain_counts(1) == physics.strain_zero_counts[1]


def test_swapping_the_object_between_grasps_changes_the_contact():
    emulator = Emulator("sponge", "bh8-280")
    emulator.handle_bytes(b"HI\r")
    emulator.handle_bytes(b"GC\r")
    sponge = emulator.truth()
    assert sponge.object_name == "sponge"
    assert all(f == pytest.approx(STALL_FORCE_N, rel=1e-3)
               for f in sponge.contact_forces_n.values())
    emulator.handle_bytes(b"GO\r")
    emulator.set_object("tin_box")
    assert emulator.truth().contact_forces_n == {1: 0.0, 2: 0.0, 3: 0.0}
    emulator.handle_bytes(b"GC\r")
    tin = emulator.truth()
    assert tin.penetrations_m[1] < sponge.penetrations_m[1] / 20
    # 0.6 mm into the tin box against 60 mm into the sponge: the tin box stops the finger sooner.
    assert tin.positions_counts[1] < sponge.positions_counts[1]


def test_strain_noise_is_seeded():
    a = HandPhysics(BH8_280, None, strain_noise_counts=2.0, seed=5)
    b = HandPhysics(BH8_280, None, strain_noise_counts=2.0, seed=5)
    readings_a = [a.strain_counts(1) for _ in range(50)]
    assert readings_a == [b.strain_counts(1) for _ in range(50)]
    assert len(set(readings_a)) > 1
