"""The aiding of failed frames (systems/inertial_aiding.py) against hand-computed values."""

import math

import numpy as np
import pytest

from systems.inertial_aiding import drag_aided, drag_offset, drag_velocity, floor_aided


def test_drag_velocity_and_offset_by_hand():
    # k/m = 0.25 1/s: 0.4 m/s forward drags -0.1 m/s^2; an offset of 0.05 reads -0.05
    np.testing.assert_allclose(drag_velocity([-0.05, 0.02], [0.05, 0.0], 0.25), [0.4, -0.08])
    np.testing.assert_allclose(drag_offset([-0.05, 0.02], [0.4, -0.08, 0.3], 0.25), [0.05, 0.0])


def test_drag_aided_pulls_x_and_y_only_and_never_past_the_target():
    v = drag_aided([0.0, 1.0, 0.3], [0.3, 0.0], dt=0.1, tau=1.0)
    np.testing.assert_allclose(v, [0.03, 0.9, 0.3])
    np.testing.assert_allclose(drag_aided([0.0, 1.0, 0.3], [0.3, 0.0], dt=2.0, tau=1.0), [0.3, 0.0, 0.3])


def test_floor_filter_one_step_by_hand():
    """b_f 0.2 removed first: v_z 0.12 - 0.1 * 0.2 = 0.1 down for 0.1 s; d_hat 1.0:
    predicted 0.99; measured 1.0: e = 0.01; w = 1: d_hat 0.99 + 3 * 0.1 * 0.01,
    b_f 0.2 + 0.1 * 0.01, v_z 0.1 - 3 * 0.1 * 0.01."""
    v_z, d_hat, b_f = floor_aided(0.12, 1.0, 1.0, 0.2, 0.1, 1.0, 0.1)
    assert b_f == pytest.approx(0.201)
    assert d_hat == pytest.approx(0.99 + 0.003)
    assert v_z == pytest.approx(0.1 - 0.003)


def test_floor_filter_references_and_ignores_what_it_cannot_use():
    assert floor_aided(0.1, float("nan"), 1.0, 0.2, 0.1, 1.0, 0.1) == (0.1, 1.0, 0.2)
    # not referenced yet, or a jump of 0.5 m (another surface): (re-)referenced, the
    # known bias still removed (0.1 - 0.1 * 0.2), no correction
    assert floor_aided(0.1, 1.0, float("nan"), 0.2, 0.1, 1.0, 0.1) == pytest.approx((0.08, 1.0, 0.2))
    assert floor_aided(0.1, 0.5, 1.0, 0.2, 0.1, 1.0, 0.1) == pytest.approx((0.08, 0.5, 0.2))


def test_floor_filter_removes_a_constant_acceleration_bias():
    """Hover at constant depth with the velocity propagated under a 0.1 m/s^2 bias: the
    third-order filter drives v_z back to 0 (a second-order one would keep 2 a / w)."""
    dt, w, v_z, d_hat, b_f = 1 / 30, 1.5, 0.0, float("nan"), 0.0
    for _ in range(300):  # 10 s
        v_z += 0.1 * dt
        v_z, d_hat, b_f = floor_aided(v_z, 1.0, d_hat, b_f, dt, w, 0.1)
    assert abs(v_z) < 1e-3
    assert b_f == pytest.approx(0.1, rel=0.02)
    assert d_hat == pytest.approx(1.0, abs=1e-3)
    assert math.isfinite(v_z)
