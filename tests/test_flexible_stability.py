"""Stability of the flexible vehicle's loops with slosh and bending: the slope-blending
sensor filter (analytic), frozen-time closed-loop eigenvalues over the perturbation
corners of section 3.5.2 (and instability without the filter), stated margins, and a
simulated run whose slosh and bending oscillations decay."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc.analysis import (
    classical_margins,
    closed_loop_poles,
    loop_response,
    perturbed_loop_matrices,
)
from jaxfc.components import slope_blending_filter
from jaxfc.config import ConfigError, build_closed_loop, load_config
from jaxfc.sim import Status
from jaxfc.studies import SECTION_3_5_2_RANGES, corner_values, simulate_config
from jaxfc.vehicles import perturb

RANGES = SECTION_3_5_2_RANGES
CORNERS = corner_values(RANGES)
FROZEN_TIMES = (20.0, 50.0, 90.0)


def _config(root, *overrides):
    return load_config(root / "configs" / "runs" / "ch3_design.toml", list(overrides))


def _filter_matrices(filt, t):
    """``(A_f, B_f, C_f, D_f)`` of the (linear) filter at frozen time ``t``."""
    x0, y0 = filt.init(), jnp.zeros(2)
    a = jax.jacfwd(filt.derivative, argnums=1)(t, x0, y0)
    b = jax.jacfwd(filt.derivative, argnums=2)(t, x0, y0)
    c = jax.jacfwd(filt.output, argnums=1)(t, x0, y0)
    d = jax.jacfwd(filt.output, argnums=2)(t, x0, y0)
    return (np.asarray(m, float) for m in (a, b, c, d))


@pytest.mark.parametrize("slope_factor", [1.0, 2.0, -1.0, 0.3])
def test_the_blend_passes_the_rigid_body_and_cancels_the_sensed_bending(vehicle, slope_factor):
    t, tau, eps = 50.0, 0.02, 0.05
    filt = slope_blending_filter(vehicle, jnp.arange(0.0, 101.0, 5.0), tau, eps)
    a, b, c, d = _filter_matrices(filt, t)
    co = vehicle.flexible_coefficients(t)
    s_pos = slope_factor * float(co.slope_at_attitude_sensor)
    s_r = slope_factor * float(co.slope_at_rate_sensor)
    blend = float(co.slope_at_rate_sensor) / float(
        co.slope_at_rate_sensor - co.slope_at_attitude_sensor
    )
    for w in (0.3, 3.0, 16.5, 40.0):
        s = 1j * w
        h = c @ np.linalg.solve(s * np.eye(3) - a, b) + d  # (2 out, 2 in)
        rigid = h @ np.array([1.0, s])  # y1 = theta, y2 = s theta
        assert rigid[0] == pytest.approx(1.0, abs=1e-5)
        assert rigid[1] == pytest.approx(s / (tau * s + 1.0), rel=1e-5)
        bending = h @ np.array([s_pos, s_r * s])  # y1 = s_pos q, y2 = s_r s q
        assert abs(bending[1]) < 1e-6 * abs(s_r * s)
        want = (1.0 - blend) * (s_pos - s_r) * eps / (s + eps)
        assert bending[0] == pytest.approx(want, rel=1e-4, abs=1e-9)


@pytest.fixture(scope="module")
def corner_matrices(root):
    """``{design: {t: (A, B, C)}}`` of every corner and the nominal vehicle (last)."""
    out = {}
    for design, extra in (("blended", []), ("unfiltered", ["filter.kind=none"])):
        loop = build_closed_loop(_config(root, *extra))
        nominal = loop.plant.vehicle
        vehicles = [perturb(nominal, **c) for c in CORNERS] + [nominal]
        mats = perturbed_loop_matrices(loop, vehicles, FROZEN_TIMES)
        out[design] = dict(zip(FROZEN_TIMES, mats, strict=True))
    return out


def _max_real(a, b, c):
    return np.max(np.real(closed_loop_poles(a, b, c)), axis=-1)


@pytest.mark.parametrize("t", FROZEN_TIMES)
def test_every_corner_is_strictly_stable_with_the_blend(corner_matrices, t):
    worst = _max_real(*corner_matrices["blended"][t])
    assert worst.shape == (len(CORNERS) + 1,)
    # Slosh (zeta_p = 0.01 at 4-6 rad/s) is the slowest mode: it decays, slowly.
    assert np.all(worst < -0.015), CORNERS[int(np.argmax(worst))]


@pytest.mark.parametrize("t", FROZEN_TIMES)
def test_without_the_blend_the_reversed_bending_slope_destabilises_the_loop(corner_matrices, t):
    worst = _max_real(*corner_matrices["unfiltered"][t])
    reversed_ = np.array([c["sensor_slope"] == -2.0 for c in CORNERS] + [False])
    assert np.all(worst[reversed_] > 1.0)  # the bending mode, pumped by the autopilot


@pytest.mark.parametrize("t", FROZEN_TIMES)
def test_the_chapter3_design_meets_its_stated_margins(corner_matrices, t):
    a, b, c = (m[-1] for m in corner_matrices["blended"][t])  # the nominal vehicle
    w = np.logspace(-2, 2.5, 4000)
    m = classical_margins(w, loop_response(a, b, c, w))
    assert m.lower_gain_margin_db <= -6.0
    assert m.upper_gain_margin_db >= 6.0
    assert m.phase_margin_deg >= 30.0


def _oscillation_envelope(h, key, period, lo, hi):
    """``max |x - mean_period(x)|`` over ``[lo, hi)``: the oscillation about the
    quasi-static deflection (the trim deflection bends the vehicle and tilts the slosh
    pendulum; that part follows the trim and is not an oscillation)."""
    t, x = np.asarray(h["t"]), np.asarray(h[key])
    n = int(round(period / (t[1] - t[0])))
    mean = np.convolve(x, np.ones(n) / n, mode="valid")  # centred on t[n//2 : n//2 + len]
    osc = x[n // 2 : n // 2 + mean.size] - mean
    tc = t[n // 2 : n // 2 + mean.size]
    return float(np.max(np.abs(osc[(tc >= lo) & (tc < hi)])))


STEP = [
    "command.time_s=[0.0, 7.0, 9.0, 40.0]",
    "command.attitude_deg=[0.0, 0.0, 1.5, 1.5]",
    "sensors.rate_noise_deg_s=0.0",
    "perturbation.sensor_slope=-2.0",
    "perturbation.aero=0.3",
]


def test_slosh_and_bending_envelopes_decay_after_the_pitch_over(root):
    cfg = _config(root, "run.t_final_s=40.0", *STEP)
    _, result = simulate_config(cfg)
    assert int(result.status) == Status.OK
    h = result.history
    # Two periods of each mode: bending 16-20 rad/s, slosh 4-6 rad/s.
    for key, period, factor in (("bending", 0.8, 0.2), ("slosh", 2.7, 0.5)):
        early = _oscillation_envelope(h, key, period, 9.0, 19.0)
        late = _oscillation_envelope(h, key, period, 28.0, 38.0)
        assert early > 1e-3 and late < factor * early, (key, early, late)


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["vehicle.plant=rigid"], r"filter.kind = 'slope_blending'.*vehicle.plant = 'rigid'"),
        (
            [
                "estimator.kind=ekf",
                "estimator.process_noise_si=[0,0,0,0,0,0]",
                "estimator.initial_std_si=[1,1,1,1,1,1]",
            ],
            r"estimator.kind = 'ekf': the autopilot sees one of them",
        ),
        (["filter.rate_lag_s=0.005"], r"filter.rate_lag_s = 0.005: must be at least 10"),
        (["filter.crossover_rad_s=-1"], r"filter.crossover_rad_s = -1"),
    ],
)
def test_filter_settings_are_validated_before_building(root, overrides, match):
    with pytest.raises(ConfigError, match=match):
        _config(root, *overrides)
