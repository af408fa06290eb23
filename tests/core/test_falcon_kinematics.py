"""FalconKinematics from Python: the API, the reference facts, and the Jacobian by finite
differences (of our own inverse kinematics and forward kinematics)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from telehaptic.core import FalconKinematics

CENTRE = np.array([0.0, 0.0, 0.11])
box = st.tuples(
    st.floats(-0.03, 0.03), st.floats(-0.03, 0.03), st.floats(0.095, 0.155)
).map(np.array)


def ticks_of(theta_rad: np.ndarray) -> np.ndarray:
    # Reference: theta_deg = ticks * 0.0364347 + 35
    return (np.degrees(theta_rad) - 35.0) / 0.0364347


def test_centre_reads_about_minus_516_ticks() -> None:
    k = FalconKinematics()
    theta = k.inverse(CENTRE)
    assert theta.shape == (3,)
    assert np.allclose(ticks_of(theta), -516, atol=1.0)
    assert np.allclose(k.forward([-516, -516, -516]), CENTRE, atol=5e-5)


def test_forward_returns_metres_and_warm_starts() -> None:
    k = FalconKinematics()
    target = np.array([0.02, -0.01, 0.13])
    ticks = np.round(ticks_of(k.inverse(target))).astype(int)
    position = k.forward(ticks)
    # One tick is about 0.1 mm of grip travel here.
    assert np.linalg.norm(position - target) < 3e-4
    detail = k.forward_detail(k.inverse(target), target + 1e-4)
    assert detail["converged"] and detail["iterations"] <= 3


@settings(max_examples=200, deadline=None)
@given(box)
def test_forward_inverts_inverse(point: np.ndarray) -> None:
    k = FalconKinematics()
    detail = k.forward_detail(k.inverse(point))
    assert detail["converged"]
    assert np.linalg.norm(detail["position_m"] - point) < 1e-9


@settings(max_examples=100, deadline=None)
@given(box)
def test_jacobian_matches_finite_differences_of_forward(point: np.ndarray) -> None:
    k = FalconKinematics()
    j = k.jacobian(point)
    theta = k.inverse(point)
    h = 1e-6
    for arm in range(3):
        step = np.zeros(3)
        step[arm] = h
        plus = k.forward_detail(theta + step, point)["position_m"]
        minus = k.forward_detail(theta - step, point)["position_m"]
        assert np.allclose(j[:, arm], (plus - minus) / (2 * h), atol=1e-6)
    # and its inverse is dtheta/dX, by finite differences of inverse kinematics
    numeric = np.column_stack([
        (k.inverse(point + e * h) - k.inverse(point - e * h)) / (2 * h) for e in np.eye(3)
    ])
    assert np.allclose(j @ numeric, np.eye(3), atol=1e-5)


def test_motor_commands_are_jt_f_scaled_and_clamped() -> None:
    k = FalconKinematics()
    point = np.array([0.01, 0.0, 0.12])
    force = np.array([0.5, -1.0, 2.0])
    command = k.motor_commands(point, force)
    torque = k.jacobian(point).T @ force
    assert np.allclose(command.torque_nm, torque)
    assert command.counts == tuple(round(-10000 * t) for t in torque)
    assert not command.force_limited and not command.counts_clamped
    strong = k.motor_commands(point, [0.0, 0.0, 20.0])
    assert strong.force_limited
    assert np.linalg.norm(strong.force_applied_n) == pytest.approx(8.0)
    hot = FalconKinematics(counts_per_newton_metre=-1e6).motor_commands(point, [0, 0, 8.0])
    assert hot.counts_clamped
    assert all(c in (-32768, 32767) for c in hot.counts)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda k: k.inverse([0.0, 0.0, 0.5]), "outside the Falcon's workspace"),
        (lambda k: k.inverse([math.nan, 0.0, 0.11]), "finite"),
        (lambda k: k.jacobian([0.3, 0.0, 0.11]), "outside the workspace"),
        (lambda k: k.forward([40000, 0, 0]), "int16"),
        (lambda k: k.forward([1, 2]), "expected 3"),
        (lambda k: k.forward([30000, -30000, 30000]), "did not converge"),
        (lambda k: k.motor_commands(CENTRE, [math.inf, 0, 0]), "finite"),
    ],
)
def test_bad_input_is_named(call, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        call(FalconKinematics())


def test_constructor_limits_are_checked() -> None:
    with pytest.raises(ValueError, match="max_force_n"):
        FalconKinematics(max_force_n=20.0)
    with pytest.raises(ValueError, match="counts_per_newton_metre"):
        FalconKinematics(counts_per_newton_metre=0.0)
