"""Time-varying reference models omega_m(t), zeta_m(t) (section 3.5): interpolation,
frozen-time poles, matching, gradients to the knot values, config rules."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc import IntegralReference, SecondOrderReference
from jaxfc.config import (
    ConfigError,
    build_closed_loop,
    load_config,
    parse_config,
    resolve_vehicle_path,
)
from jaxfc.controllers import design_gain_schedule, matching_gains

KNOTS = jnp.array([0.0, 40.0, 60.0, 100.0])
OMEGA = jnp.array([3.5, 2.5, 2.0, 3.0])
ZETA = jnp.array([0.7, 0.8, 0.9, 0.7])
POLE = jnp.array([3.5, 2.0, 1.5, 3.0])


def _char_poly(w, z, p=None):
    """``(s^2 + 2 z w s + w^2)(s + p)``: the designed characteristic polynomial."""
    pair = [1.0, 2 * z * w, w**2]
    return np.array(pair if p is None else np.polymul(pair, [1.0, p]))


def _assert_poles(matrix_or_roots, want, rtol=1e-5):
    m = np.asarray(matrix_or_roots)
    got = np.real(np.poly(np.linalg.eigvals(m) if m.ndim == 2 else m))
    np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol)


@pytest.mark.parametrize("t", [0.0, 20.0, 40.0, 55.0, 100.0, 130.0])
def test_frozen_time_poles_follow_the_interpolated_schedule(t):
    w, z, p = (float(np.interp(t, KNOTS, v)) for v in (OMEGA, ZETA, POLE))
    second = SecondOrderReference(OMEGA, ZETA, KNOTS)
    a2, b2 = second.matrices(t)
    _assert_poles(a2, _char_poly(w, z))
    assert float(b2[1]) == pytest.approx(w**2, rel=1e-6)
    for zero_lag in (False, True):
        integral = IntegralReference(OMEGA, ZETA, POLE, zero_lag=zero_lag, knots=KNOTS)
        a3, b3 = integral.matrices(t)
        _assert_poles(a3, _char_poly(w, z, p))
        # Unit DC gain at every frozen time: theta_m = u_c in steady state.
        assert np.linalg.solve(np.asarray(a3), -np.asarray(b3))[0] == pytest.approx(1.0)


def test_scalar_values_mix_with_scheduled_ones_and_a_flat_schedule_is_the_constant_model():
    mixed = SecondOrderReference(OMEGA, jnp.array(0.7), KNOTS)
    a, _ = mixed.matrices(50.0)
    assert float(a[1, 1]) == pytest.approx(-2 * 0.7 * float(np.interp(50.0, KNOTS, OMEGA)))
    flat = IntegralReference(jnp.full(4, 3.5), jnp.full(4, 0.7), jnp.full(4, 3.5), True, KNOTS)
    const = IntegralReference(jnp.array(3.5), jnp.array(0.7), jnp.array(3.5), True)
    for t in (0.0, 33.3, 100.0):
        for x, y in zip(flat.matrices(t), const.matrices(t), strict=True):
            assert np.asarray(x).tobytes() == np.asarray(y).tobytes()


def test_matching_gains_match_the_model_at_the_design_time():
    mu_a, mu_c, t = 3.0, 4.0, 50.0
    ref = IntegralReference(OMEGA, ZETA, POLE, zero_lag=True, knots=KNOTS)
    k = np.asarray(matching_gains(mu_a, mu_c, ref, t))[:, 0]
    a_cl = np.array([[0, 1, 0], [mu_a + mu_c * k[0], mu_c * k[1], mu_c * k[2]], [1, 0, 0]])
    a_m, b_m = ref.matrices(t)
    np.testing.assert_allclose(a_cl, np.asarray(a_m), atol=1e-5)
    assert mu_c * k[3] == pytest.approx(float(b_m[1]), rel=1e-6)
    # and not the lift-off model
    assert not np.allclose(k, np.asarray(matching_gains(mu_a, mu_c, ref, 0.0))[:, 0])


def test_the_gradient_reaches_the_knot_values_with_the_interpolation_weights():
    def entry(omega, t):
        return SecondOrderReference(omega, jnp.array(0.7), KNOTS).matrices(t)[0][1, 0]

    t = 50.0  # halfway between knots 1 and 2: weights 1/2, 1/2
    g = np.asarray(jax.grad(entry)(OMEGA, t))
    w_t = 0.5 * (OMEGA[1] + OMEGA[2])
    np.testing.assert_allclose(g, [0.0, -w_t, -w_t, 0.0], rtol=1e-6)


def test_malformed_schedules_are_refused_at_construction():
    with pytest.raises(ValueError, match=r"omega has shape \(4,\) but no knots"):
        SecondOrderReference(OMEGA, jnp.array(0.7))
    with pytest.raises(ValueError, match=r"zeta has shape \(3,\).*one value per knot"):
        IntegralReference(OMEGA, ZETA[:3], POLE, knots=KNOTS)


def test_gain_schedule_places_the_scheduled_poles_at_every_design_time(vehicle):
    times = jnp.arange(0.0, 101.0, 10.0)
    w, z, p = (jnp.interp(times, KNOTS, v) for v in (OMEGA, ZETA, POLE))
    gs = design_gain_schedule(vehicle, times, w, z, p)
    for i, t in enumerate(np.asarray(times)):
        c = vehicle.coefficients(t)
        mu_a, mu_c = float(c.mu_alpha), float(c.mu_c)
        ka, kr, ki = (float(s(t)) for s in (gs.forward_gain, gs.rate_gain, gs.integral_gain))
        roots = np.roots([1.0, mu_c * ka * kr, mu_c * ka - mu_a, mu_c * ka * ki])
        _assert_poles(roots, _char_poly(float(w[i]), float(z[i]), float(p[i])), rtol=1e-4)


# --- configs ---------------------------------------------------------------------------

BASE = {
    "run": {"t_final_s": 2.0},
    "vehicle": {"file": str(resolve_vehicle_path("slv_generic"))},
    "command": {"kind": "ramp", "rate_deg_s": 0.5},
    "controller": {
        "kind": "adaptive_pid",
        "zero_lag_reference": True,
        "gamma": [1e4, 1e4, 1e4, 1e4],
        "integral_pole_rad_s": 3.5,
    },
}


def _cfg(**controller):
    data = {**BASE, "controller": {**BASE["controller"], **controller}}
    return parse_config(data, "t.toml")


def test_a_scheduled_config_builds_a_time_varying_model_and_round_trips():
    cfg = _cfg(omega_rad_s=[3.5, 2.5, 3.0], zeta=0.7, reference_time_s=[0.0, 50.0, 100.0])
    ref = build_closed_loop(cfg).controller.reference
    assert ref.omega.shape == (3,) and ref.zeta.shape == () and ref.knots.shape == (3,)
    w, _, _ = ref.parameters(25.0)
    assert float(w) == pytest.approx(3.0)
    assert parse_config(cfg.to_dict(), "resolved") == cfg


@pytest.mark.parametrize(
    "kind, extra", [("adaptive_pid", {}), ("gain_scheduled_pid", {"design_interval_s": 1.0})]
)
def test_a_flat_schedule_flies_exactly_like_the_constant_design(kind, extra):
    def loop(**c):
        data = {**BASE, "controller": {"kind": kind, "integral_pole_rad_s": 3.5, **extra, **c}}
        if kind == "adaptive_pid":
            data["controller"] |= {"zero_lag_reference": True, "gamma": [1e4] * 4}
        return build_closed_loop(parse_config(data, "t.toml"))

    const = loop(omega_rad_s=3.0, zeta=0.8)
    flat = loop(omega_rad_s=[3.0, 3.0], zeta=[0.8, 0.8], reference_time_s=[0.0, 100.0])
    y = jax.tree_util.tree_map(lambda v: v + 0.01, const.init())
    meas = jnp.array([0.01, 0.02])
    for t in (0.5, 1.5):
        a = jax.tree_util.tree_leaves(const.vector_field(t, y, meas))
        b = jax.tree_util.tree_leaves(flat.vector_field(t, y, meas))
        for x1, x2 in zip(a, b, strict=True):
            assert np.asarray(x1).tobytes() == np.asarray(x2).tobytes()


def test_the_lyapunov_matrix_follows_the_model(vehicle):
    cfg = _cfg(omega_rad_s=[3.5, 2.0], zeta=[0.7, 0.9], reference_time_s=[0.0, 100.0])
    mrac = build_closed_loop(cfg).controller
    for t in (0.0, 60.0):
        a_m, _ = mrac.reference.matrices(t)
        p = np.asarray(mrac.lyapunov_matrix(t))
        np.testing.assert_allclose(a_m.T @ p + p @ a_m, -np.eye(3), atol=1e-5)
    assert not np.allclose(mrac.lyapunov_matrix(0.0), mrac.lyapunov_matrix(60.0))


@pytest.mark.parametrize(
    "controller, match",
    [
        (
            {"omega_rad_s": [3.5, 2.5]},
            r"controller.omega_rad_s = \[3.5, 2.5\]: a list is a schedule.*needs controller.reference_time_s",
        ),
        (
            {"omega_rad_s": [3.5, 2.5], "reference_time_s": [0.0, 50.0, 100.0]},
            r"controller.omega_rad_s = \[3.5, 2.5\]: has 2 values but controller.reference_time_s has 3",
        ),
        (
            {"omega_rad_s": [3.5, 2.5], "reference_time_s": [50.0, 0.0]},
            r"controller.reference_time_s: must be strictly increasing",
        ),
        (
            {"zeta": [0.7, -0.1], "reference_time_s": [0.0, 100.0]},
            r"zeta=-0.1.*at reference_time_s\[1\] = 100.0 s: the reference model is not Hurwitz",
        ),
        (
            {"reference_time_s": [0.0, 100.0]},
            r"controller.reference_time_s = \[0.0, 100.0\]: none of",
        ),
        ({"omega_rad_s": [3.5, "fast"]}, r"controller.omega_rad_s"),
    ],
)
def test_bad_schedules_are_refused_naming_field_value_and_rule(controller, match):
    with pytest.raises(ConfigError, match=match):
        _cfg(**controller)


def test_a_schedule_can_be_set_by_overrides(tmp_path, root):
    cfg = load_config(
        root / "configs" / "runs" / "ch2_guidance.toml",
        ["controller.omega_rad_s=[3.5,2.5]", "controller.reference_time_s=[0,100]"],
    )
    assert cfg.controller.omega_rad_s == [3.5, 2.5]
