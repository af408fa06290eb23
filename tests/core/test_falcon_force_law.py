"""Force laws and the safety envelope, one evaluation at a time."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from telehaptic.core import ForceLawConfig, ForceLawKind, SafetyEnvelope, evaluate_force_law


def law(kind: ForceLawKind, **fields: object) -> ForceLawConfig:
    config = ForceLawConfig()
    config.kind = kind
    for name, value in fields.items():
        setattr(config, name, value)
    return config


def test_zero_law_is_zero() -> None:
    assert np.array_equal(evaluate_force_law(ForceLawConfig(), [0.01, 0.0, 0.12]), np.zeros(3))


def test_spring_damper() -> None:
    spring = law(ForceLawKind.SPRING_DAMPER, anchor_m=(0.0, 0.0, 0.11), stiffness_n_per_m=100.0,
                 damping_n_s_per_m=2.0)
    force = evaluate_force_law(spring, [0.01, -0.02, 0.11], [0.0, 0.5, 0.0])
    assert force == pytest.approx([-1.0, 2.0 - 1.0, 0.0])


def test_wall_pushes_out_and_never_pulls() -> None:
    wall = law(ForceLawKind.PLANAR_WALL, wall_point_m=(0.0, 0.0, 0.12), wall_normal=(0, 0, 1),
               stiffness_n_per_m=500.0, damping_n_s_per_m=10.0)
    assert evaluate_force_law(wall, [0, 0, 0.118])[2] == pytest.approx(1.0)  # 2 mm inside
    assert evaluate_force_law(wall, [0, 0, 0.121]).tolist() == [0.0, 0.0, 0.0]
    # Leaving the wall fast: the damping term would pull; the wall clamps at zero instead.
    assert evaluate_force_law(wall, [0, 0, 0.1199], [0, 0, 1.0]).tolist() == [0.0, 0.0, 0.0]


def test_grasp_feedback_eq7_on_z_only() -> None:
    grasp = law(ForceLawKind.GRASP_FEEDBACK, grasp_gain=0.8, grasp_direction=-1.0)
    force = evaluate_force_law(grasp, [0.01, 0.0, 0.12], grasp_force_n=5.0, grasp_age_s=0.01)
    assert force.tolist() == pytest.approx([0.0, 0.0, -4.0])
    stale = evaluate_force_law(grasp, [0.01, 0.0, 0.12], grasp_force_n=5.0, grasp_age_s=0.2)
    assert stale.tolist() == [0.0, 0.0, 0.0]
    never = evaluate_force_law(grasp, [0, 0, 0.11], grasp_force_n=5.0, grasp_age_s=math.inf)
    assert never.tolist() == [0.0, 0.0, 0.0]


def test_invalid_config_is_named() -> None:
    with pytest.raises(ValueError, match="damping_n_s_per_m"):
        law(ForceLawKind.SPRING_DAMPER, damping_n_s_per_m=50.0).validate()
    with pytest.raises(ValueError, match="grasp_timeout_s"):
        evaluate_force_law(law(ForceLawKind.GRASP_FEEDBACK, grasp_timeout_s=0.0), [0, 0, 0.11])


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)),
        min_size=1, max_size=30,
    ),
)
def test_envelope_bounds_magnitude_and_slew_for_any_input(forces) -> None:
    envelope = SafetyEnvelope(max_force_n=5.0, max_force_rate_n_per_s=1000.0)
    last = np.zeros(3)
    for f in forces:
        out = envelope.apply(np.array(f), 0.001)
        assert np.linalg.norm(out) <= 5.0 + 1e-9
        assert np.linalg.norm(out - last) <= 1.0 + 1e-9  # 1000 N/s over 1 ms
        last = out
    nan = envelope.apply(np.array([math.nan, 0.0, 0.0]), 0.001)
    assert np.all(np.isfinite(nan)) and envelope.limited
