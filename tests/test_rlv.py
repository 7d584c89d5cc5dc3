"""HL-20 6-DoF plant, trim and linearisation against truth (float64 throughout)."""

import math
from pathlib import Path

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc.analysis import (
    FLIGHT_STATE_NAMES,
    flight_model,
    lateral_directional_model,
    linearise,
    longitudinal_model,
    short_period_model,
    trim,
)
from jaxfc.plants import STATE_NAMES, RLVPlant, Wind, body_from_ned
from jaxfc.vehicles import load_reentry_vehicle

TOML = Path(__file__).resolve().parent.parent / "configs" / "vehicles" / "hl20.toml"
DEG = math.pi / 180.0
LONGITUDINAL = ("V", "alpha", "q", "theta")
LATERAL = ("phi", "beta", "p_s", "r_s")


# Compiled once per module: eager op-by-op evaluation of the plant is slow.
derivative = eqx.filter_jit(lambda plant, x, e: plant.derivative(0.0, x, e))
aero_at = eqx.filter_jit(lambda aero, a, v, e: aero(a, 0.0, jnp.zeros(3), v, e))
air_data = eqx.filter_jit(lambda plant, x, wind: jnp.stack(plant.air_data(x, wind)))
aero_loads = eqx.filter_jit(lambda plant, x, e, wind: plant.aero_forces_moments(x, e, wind))


@pytest.fixture(scope="module", autouse=True)
def x64():
    with jax.enable_x64(True):
        yield


@pytest.fixture(scope="module")
def plant(x64):
    return RLVPlant.icao(load_reentry_vehicle(TOML))


@pytest.fixture(scope="module")
def point(plant):
    return trim(plant)  # 3000 m, 150 m/s, equilibrium glide


def _flight_condition(plant, point):
    aero = plant.vehicle.aero
    qbar = 0.5 * plant.atmosphere.density(point.altitude) * point.airspeed**2
    return float(qbar), float(aero.reference_area), float(aero.chord), float(aero.span)


def test_trim_gives_zero_accelerations(plant, point):
    xdot = derivative(plant, point.state, point.effectors)
    np.testing.assert_allclose(xdot[:9], 0.0, atol=1e-10)  # u v w p q r phi theta psi
    np.testing.assert_allclose(point.residual, 0.0, atol=1e-10)
    # The glide: the velocity points along gamma, and the force balance is L/D = -1/tan(gamma).
    north_dot, _, h_dot = np.asarray(xdot[9:])
    gamma = float(point.flight_path_angle)
    np.testing.assert_allclose(math.atan2(h_dot, north_dot), gamma, rtol=1e-12)
    np.testing.assert_allclose(float(point.theta - point.alpha), gamma, rtol=1e-12)
    c = aero_at(plant.vehicle.aero, point.alpha, point.airspeed, point.effectors)
    cl, cd = float(c.lift(point.alpha)), float(c.drag(point.alpha))
    np.testing.assert_allclose(cl / cd, -1.0 / math.tan(gamma), rtol=1e-10)
    qbar, s, _, _ = _flight_condition(plant, point)
    weight = float(plant.vehicle.mass * plant.gravity)
    np.testing.assert_allclose(qbar * s * cl, weight * math.cos(gamma), rtol=1e-10)
    np.testing.assert_allclose(float(c.Cm), 0.0, atol=1e-14)
    assert 5.0 < float(point.alpha) / DEG < 12.0 and -25.0 < gamma / DEG < -15.0
    assert 0.0 < float(point.elevon) / DEG < 10.0


def test_trim_on_a_steeper_glide_opens_the_speed_brake(plant, point):
    same = trim(plant, flight_path_angle=point.flight_path_angle)
    np.testing.assert_allclose(float(same.speed_brake), 0.0, atol=1e-10)
    np.testing.assert_allclose(float(same.alpha), float(point.alpha), rtol=1e-10)
    steep = trim(plant, flight_path_angle=point.flight_path_angle - 1.0 * DEG)
    np.testing.assert_allclose(steep.residual, 0.0, atol=1e-10)
    assert float(steep.speed_brake) > 1.0 * DEG
    effectors = np.asarray(steep.effectors)  # lower flaps +s, upper -s, no differential
    np.testing.assert_allclose(effectors[3:], [steep.speed_brake, -steep.speed_brake, 0.0])
    with pytest.raises(ValueError, match=r"speed brake must be >= 0"):
        trim(plant, flight_path_angle=point.flight_path_angle + 1.0 * DEG)


def _central_differences(f, x, scale):
    cols = []
    for i in range(x.size):
        h = 1e-6 * scale[i]
        e = jnp.zeros_like(x).at[i].set(h)
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.stack([np.asarray(c) for c in cols], axis=1)


def test_linearisation_matches_central_finite_differences(plant):
    # 3050 m: between the atmosphere table's 100 m knots (at a knot the density slope is
    # one-sided, and a central difference averages the two sides).
    point = trim(plant, altitude=3050.0)
    model = linearise(plant, point)
    f_x = jax.jit(lambda x: plant.derivative(0.0, x, point.mixer.effectors(point.demand)))
    f_u = jax.jit(lambda u: plant.derivative(0.0, point.state, point.mixer.effectors(u)))
    x_scale = np.array([150, 150, 150, 1, 1, 1, 1, 1, 1, 1000, 1000, 1000], dtype=float)
    a_fd = _central_differences(f_x, point.state, x_scale)
    b_fd = _central_differences(f_u, point.demand, np.ones(3))
    assert model.a.shape == (12, 12) and model.b.shape == (12, 3)
    np.testing.assert_allclose(model.a, a_fd, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(model.b, b_fd, rtol=1e-6, atol=1e-8)
    assert model.state_names == STATE_NAMES


def test_longitudinal_and_lateral_sets_decouple(plant, point):
    full = flight_model(plant, point)
    lon = [FLIGHT_STATE_NAMES.index(s) for s in LONGITUDINAL]
    lat = [FLIGHT_STATE_NAMES.index(s) for s in LATERAL]
    a, b = np.asarray(full.a), np.asarray(full.b)
    np.testing.assert_allclose(a[np.ix_(lon, lat)], 0.0, atol=1e-12)
    np.testing.assert_allclose(a[np.ix_(lat, lon)], 0.0, atol=1e-12)
    np.testing.assert_allclose(b[np.ix_(lon, [0, 2])], 0.0, atol=1e-12)  # ail, rud -> lon
    np.testing.assert_allclose(b[np.ix_(lat, [1])], 0.0, atol=1e-12)  # elevon -> lat


def test_longitudinal_model_has_the_structure_of_4_10(plant, point):
    lon = longitudinal_model(plant, point)
    assert lon.state_names == LONGITUDINAL and lon.input_names == ("delta_e",)
    g, v0, gamma = float(plant.gravity), float(point.airspeed), float(point.flight_path_angle)
    np.testing.assert_allclose(lon.entry("V", "q"), 0.0, atol=1e-12)
    np.testing.assert_allclose(lon.entry("V", "theta"), -g * math.cos(gamma), rtol=1e-10)
    np.testing.assert_allclose(lon.entry("alpha", "theta"), -g * math.sin(gamma) / v0, rtol=1e-9)
    np.testing.assert_allclose(lon.entry("q", "theta"), 0.0, atol=1e-12)
    np.testing.assert_allclose(lon.a[3], [0.0, 0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(lon.b[3], 0.0, atol=1e-12)
    assert float(lon.entry("V", "V")) < 0.0  # drag grows with speed


def test_short_period_has_the_structure_and_derivatives_of_4_11(plant, point):
    sp = short_period_model(plant, point)
    assert sp.state_names == ("alpha", "q") and sp.input_names == ("delta_e",)
    qbar, s, c, _ = _flight_condition(plant, point)
    v = plant.vehicle
    m, iyy, v0 = float(v.mass), float(v.iyy), float(point.airspeed)
    gamma, g = float(point.flight_path_angle), float(plant.gravity)

    @jax.jit
    def derivatives(alpha, elevon):
        def coeffs(a, d):
            e = point.mixer.effectors(jnp.stack([0.0, d, 0.0]))
            return v.aero(a, 0.0, jnp.zeros(3), point.airspeed, e)

        return (
            jax.grad(lambda a: coeffs(a, elevon).Cm)(alpha),
            jax.grad(lambda a: coeffs(a, elevon).lift(a))(alpha),
            jax.grad(lambda d: coeffs(alpha, d).Cm)(elevon),
            jax.grad(lambda d: coeffs(alpha, d).lift(alpha))(elevon),
        )

    cm_alpha, cl_alpha, cm_de, cl_de = derivatives(point.alpha, point.elevon)
    alpha_deg = float(point.alpha) / DEG
    cmq = np.interp(alpha_deg, np.asarray(v.aero.damping_alpha_deg), np.asarray(v.aero.damping[0]))
    # 1 + Z_q/V0 = 1: the model has no CZ_q term.
    np.testing.assert_allclose(sp.entry("alpha", "q"), 1.0, rtol=1e-12)
    # Z_alpha/V0 = -qbar S CL_alpha/(m V0) + g sin(gamma)/V0 (gravity along the rotated path).
    z_alpha = -qbar * s * float(cl_alpha) / (m * v0) + g * math.sin(gamma) / v0
    np.testing.assert_allclose(sp.entry("alpha", "alpha"), z_alpha, rtol=1e-9)
    np.testing.assert_allclose(
        sp.entry("q", "alpha"), qbar * s * c * float(cm_alpha) / iyy, rtol=1e-9
    )
    np.testing.assert_allclose(
        sp.entry("q", "q"), qbar * s * c * c * cmq / (2 * v0 * iyy), rtol=1e-9
    )
    np.testing.assert_allclose(
        sp.entry("q", "delta_e"), qbar * s * c * float(cm_de) / iyy, rtol=1e-9
    )
    np.testing.assert_allclose(
        sp.entry("alpha", "delta_e"), -qbar * s * float(cl_de) / (m * v0), rtol=1e-9
    )
    # Signs: statically stable (M_alpha < 0), damped (M_q < 0), trailing edge down pitches down.
    assert sp.entry("q", "alpha") < 0 and sp.entry("q", "q") < 0 and sp.entry("alpha", "alpha") < 0
    assert sp.entry("q", "delta_e") < 0 and sp.entry("alpha", "delta_e") < 0
    ((lam, wn, zeta),) = sp.modes()
    assert lam.imag > 0 and 0.0 < zeta < 1.0 and 1.0 < wn < 4.0  # a stable oscillatory mode


def test_lateral_model_has_the_structure_of_4_23(plant, point):
    lat = lateral_directional_model(plant, point)
    assert lat.state_names == LATERAL and lat.input_names == ("delta_ail", "delta_rud")
    theta, gamma = float(point.theta), float(point.flight_path_angle)
    g, v0 = float(plant.gravity), float(point.airspeed)
    a = np.asarray(lat.a)
    np.testing.assert_allclose(a[0, :2], 0.0, atol=1e-12)
    np.testing.assert_allclose(a[0, 2], math.cos(gamma) / math.cos(theta), rtol=1e-12)
    np.testing.assert_allclose(a[0, 3], math.sin(gamma) / math.cos(theta), rtol=1e-12)
    np.testing.assert_allclose(a[1, 0], g * math.cos(theta) / v0, rtol=1e-10)
    np.testing.assert_allclose(a[1, 2], 0.0, atol=1e-12)  # Y_p = 0 (no CY_p in the model)
    np.testing.assert_allclose(a[1, 3], -1.0, rtol=1e-12)  # Y_r/V0 - 1 with Y_r = 0
    np.testing.assert_allclose(a[2:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(lat.b[0], 0.0, atol=1e-12)
    qbar, s, _, _ = _flight_condition(plant, point)
    cy_beta = float(plant.vehicle.aero.side_force_beta) / DEG
    np.testing.assert_allclose(
        a[1, 1], qbar * s * cy_beta / (float(plant.vehicle.mass) * v0), rtol=1e-9
    )
    # Signs: side force opposes sideslip, dihedral effect, weathercock stability, damping.
    assert a[1, 1] < 0 and lat.entry("p_s", "beta") < 0 and lat.entry("r_s", "beta") > 0
    assert lat.entry("p_s", "p_s") < 0 and lat.entry("r_s", "r_s") < 0
    assert lat.entry("p_s", "delta_ail") > 0 and lat.entry("r_s", "delta_rud") < 0
    assert all(m[0].real < 0 for m in lat.modes())


def _simulate(plant, x0, t1=20.0):
    term = diffrax.ODETerm(lambda t, x, args: plant.derivative(t, x, jnp.zeros(6)))
    ts = jnp.linspace(0.0, t1, 201)
    sol = diffrax.diffeqsolve(
        term,
        diffrax.Tsit5(),
        0.0,
        t1,
        0.01,
        x0,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=1e-11, atol=1e-11),
        max_steps=100_000,
    )
    return ts, sol.ys


def _tumbling_state():
    # Mostly about z (largest moment), so the motion stays clear of theta = +-90 deg.
    return jnp.array([140.0, 8.0, 20.0, 0.4, 0.3, 1.2, 0.1, 0.05, 0.0, 0.0, 0.0, 3000.0])


def test_torque_free_body_conserves_energy_and_angular_momentum(plant):
    free = RLVPlant(plant.vehicle, plant.atmosphere, include_aero=False, include_gravity=False)
    free = eqx.tree_at(lambda p: p.vehicle.ixz, free, jnp.array(2000.0))  # exercise Ixz
    x0 = _tumbling_state()
    ts, xs = _simulate(free, x0)
    energy = jax.vmap(free.energy)(xs)
    momentum = jax.vmap(free.angular_momentum_ned)(xs)
    assert np.ptp(np.asarray(xs[:, 7])) > 5 * DEG  # it does tumble
    np.testing.assert_allclose(energy, energy[0], rtol=1e-9)
    np.testing.assert_allclose(
        momentum,
        np.broadcast_to(momentum[0], momentum.shape),
        atol=1e-9 * float(jnp.linalg.norm(momentum[0])),
    )
    # No force: the CG moves in a straight line at the initial NED velocity.
    v_ned = body_from_ned(*x0[6:9]).T @ x0[0:3]
    expect = x0[9:] + ts[:, None] * jnp.array([v_ned[0], v_ned[1], -v_ned[2]])
    np.testing.assert_allclose(xs[:, 9:], expect, rtol=1e-9, atol=1e-6)


def test_gravity_only_conserves_mechanical_energy(plant):
    falling = RLVPlant(plant.vehicle, plant.atmosphere, include_aero=False)
    x0 = _tumbling_state()
    ts, xs = _simulate(falling, x0)
    energy = jax.vmap(falling.energy)(xs)
    np.testing.assert_allclose(energy, energy[0], rtol=1e-9)
    # Free fall: h(t) = h0 + hdot0 t - g t^2 / 2.
    hdot0 = -(body_from_ned(*x0[6:9]).T @ x0[0:3])[2]
    expect = x0[11] + hdot0 * ts - 0.5 * float(plant.gravity) * ts**2
    np.testing.assert_allclose(xs[:, 11], expect, rtol=1e-9)


def test_wind_is_air_mass_motion_and_gusts_add_to_the_angles(plant, point):
    x = point.state.at[6].set(0.2).at[8].set(0.7)  # banked, heading off north
    wind_ned = jnp.array([-12.0, 5.0, 2.0])
    wind = Wind(wind_ned, jnp.array(0.0), jnp.array(0.0))
    still = x.at[0:3].add(-body_from_ned(*x[6:9]) @ wind_ned)  # same air-relative velocity
    calm = Wind.calm()
    np.testing.assert_allclose(air_data(plant, x, wind), air_data(plant, still, calm), rtol=1e-12)
    force_w, moment_w = aero_loads(plant, x, point.effectors, wind)
    force_s, moment_s = aero_loads(plant, still, point.effectors, calm)
    np.testing.assert_allclose(force_w, force_s, rtol=1e-12)
    np.testing.assert_allclose(moment_w, moment_s, rtol=1e-12)
    gust = Wind(jnp.zeros(3), jnp.array(2.0 * DEG), jnp.array(-1.0 * DEG))
    v_g, a_g, b_g = air_data(plant, point.state, gust)
    v_0, a_0, b_0 = air_data(plant, point.state, calm)
    np.testing.assert_allclose([v_g, a_g, b_g], [v_0, a_0 + 2.0 * DEG, b_0 - 1.0 * DEG])
