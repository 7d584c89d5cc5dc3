"""Frozen-time margins of the gain-scheduled loops, checked against closed-loop roots."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc.analysis import gain_scheduled_margins
from jaxfc.controllers import design_gain_schedule

WA, ZA = 50.0, 0.7  # actuator


def _polys(vehicle, gs, t):
    c = vehicle.coefficients(t)
    mu_a, mu_c = float(c.mu_alpha), float(c.mu_c)
    ka, kr, ki = (float(s(t)) for s in (gs.forward_gain, gs.rate_gain, gs.integral_gain))
    # L = num / den with s-polynomials (highest power first); a PD has no integrator pole.
    controller_num, controller_den = ([kr, 1.0, ki], [1.0, 0.0]) if ki else ([kr, 1.0], [1.0])
    num = np.polymul(ka * np.array(controller_num), [WA**2 * mu_c])
    den = np.polymul(np.polymul(controller_den, [1.0, 2 * ZA * WA, WA**2]), [1.0, 0.0, -mu_a])
    return num, den, mu_a, ka, mu_c


def _max_real_root(num, den, gain):
    return np.max(np.real(np.roots(np.polyadd(den, gain * num))))


@pytest.mark.parametrize("pole", [None, 3.5], ids=["pd", "pid"])
@pytest.mark.parametrize("t", [30.0, 50.0, 70.0])
def test_margins_are_where_closed_loop_roots_cross_the_axis(vehicle, pole, t):
    gs = design_gain_schedule(vehicle, jnp.arange(0.0, 101.0, 1.0), 3.5, 0.7, pole)
    m = gain_scheduled_margins(vehicle, gs, t, WA, ZA)
    num, den, mu_a, ka, mu_c = _polys(vehicle, gs, t)
    assert _max_real_root(num, den, 1.0) < 0  # nominal loop stable
    g_lo, g_hi = 10 ** (m.lower_gain_margin_db / 20), 10 ** (m.upper_gain_margin_db / 20)
    assert g_lo < 1.0 < g_hi
    for g in (g_lo, g_hi):
        assert abs(_max_real_root(num, den, g)) < 2e-3 * max(1.0, m.upper_gain_frequency)
    assert _max_real_root(num, den, 0.95 * g_lo) > 0
    assert _max_real_root(num, den, 1.05 * g_hi) > 0
    assert _max_real_root(num, den, 1.05 * g_lo) < 0
    if pole is None:  # PD: the gain reduction margin is mu_alpha / (mu_c K_A), at w = 0
        assert g_lo == pytest.approx(mu_a / (mu_c * ka), rel=1e-3)
    # Phase margin: |L| = 1 and angle = -180 + PM at the crossover.
    s = 1j * m.crossover_frequency
    loop = np.polyval(num, s) / np.polyval(den, s)
    assert abs(loop) == pytest.approx(1.0, rel=1e-3)
    assert (np.degrees(np.angle(loop)) + 180.0) % 360.0 == pytest.approx(
        m.phase_margin_deg, abs=0.1
    )
    assert 30.0 < m.phase_margin_deg < 80.0


def _loop(plant, kind, extra=()):
    from jaxfc.config import build_closed_loop, load_config

    root = __import__("pathlib").Path(__file__).resolve().parent.parent
    over = [
        f"vehicle.plant={plant}",
        f"controller.kind={kind}",
        "controller.integral_pole_rad_s=3.5",
        *extra,
    ]
    return build_closed_loop(load_config(root / "configs" / "runs" / "ch2_guidance.toml", over))


def test_jacfwd_loop_margins_equal_the_analytic_rigid_loop():
    from jaxfc.analysis import gain_scheduled_margins, loop_margins

    loop = _loop("simplified", "gain_scheduled_pid")
    for t in (30.0, 50.0):
        ours = loop_margins(loop, t)
        ref = gain_scheduled_margins(loop.plant.vehicle, loop.controller, t, 50.0, 0.7)
        assert ours.lower_gain_margin_db == pytest.approx(ref.lower_gain_margin_db, abs=1e-4)
        assert ours.upper_gain_margin_db == pytest.approx(ref.upper_gain_margin_db, abs=1e-4)
        assert ours.phase_margin_deg == pytest.approx(ref.phase_margin_deg, abs=1e-3)


@pytest.mark.parametrize(
    "plant, extra",
    [("simplified", []), ("flexible", []), ("flexible", ["filter.kind=slope_blending"])],
    ids=["simplified", "flexible", "flexible-blended"],
)
def test_flexible_loop_margins_are_where_the_linear_closed_loop_loses_stability(plant, extra):
    """Independent check by eigenvalues: scaling the loop by the gain margins puts a
    closed-loop pole of A + g B C on the imaginary axis, and just beyond them it is unstable
    (with the slope-blending filter's states part of A)."""
    from jaxfc.analysis import actuator_loop, classical_margins

    loop = _loop(
        plant,
        "adaptive_pid",
        ["controller.zero_lag_reference=true", "controller.gamma=[1e4,1e4,1e4,1e4]", *extra],
    )
    w, resp, (a, b, c) = actuator_loop(loop, 50.0)
    m = classical_margins(w, resp)

    # Adapted gains are frozen; the reference model is uncontrollable from the loop and stable.
    def max_real(g):
        return np.max(np.real(np.linalg.eigvals(a + g * np.outer(b, c))))

    assert max_real(1.0) < 0
    g_hi = 10 ** (m.upper_gain_margin_db / 20)
    g_lo = 10 ** (m.lower_gain_margin_db / 20)
    assert abs(max_real(g_hi)) < 1e-3 * m.upper_gain_frequency
    assert max_real(1.02 * g_hi) > 0 and max_real(0.98 * g_lo) > 0
    assert max_real(0.98 * g_hi) < 0
