"""The flexible vehicle (slosh + first bending mode) and its plant, eq. (3.16)-(3.17)."""

import tomllib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc.plants import FlexiblePitchPlant, RigidPitchPlant, SimplifiedPitchPlant
from jaxfc.vehicles import BendingMode, SloshModel, load_launch_vehicle, perturb

AUTOPILOT_BANDWIDTH = 3.5  # rad/s, the chapter-2 design bandwidth
EPS = 1e-6  # relative slack for float32 tables at the ends of a range


def _within(values, lo, hi):
    values = np.asarray(values, dtype=float)
    return lo * (1 - EPS) <= values.min() and values.max() <= hi * (1 + EPS)


T_GRID = jnp.linspace(0.0, 100.0, 201)


@pytest.fixture(scope="module")
def source(root):
    return root / "configs" / "vehicles" / "slv_generic.toml"


@pytest.fixture(scope="module")
def tables(source):
    return tomllib.loads(source.read_text())


def _write(tmp_path, source, edit, name="veh.toml"):
    import tomli_w

    data = tomllib.loads(source.read_text())
    edit(data)
    path = tmp_path / name
    path.write_text(tomli_w.dumps(data))
    return path


def _rigid_only(d):
    del d["slosh"], d["bending"]
    del d["geometry"]["attitude_sensor_station_m"], d["geometry"]["rate_sensor_station_m"]


def _rk4(f, x0, t0, dt, n):
    """Classical RK4 of ``x' = f(t, x)``; returns the states at ``t0 + k dt``, k = 0..n."""

    def step(x, k):
        t = t0 + k * dt
        k1 = f(t, x)
        k2 = f(t + dt / 2, x + dt / 2 * k1)
        k3 = f(t + dt / 2, x + dt / 2 * k2)
        k4 = f(t + dt, x + dt * k3)
        x_next = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x_next, x_next

    _, xs = jax.lax.scan(step, x0, jnp.arange(n, dtype=float))
    return jnp.concatenate([x0[None], xs])


@eqx.filter_jit
def _frozen_free_response(plant, t_frozen, x0, dt, n):
    """RK4 of the plant frozen at ``t_frozen`` with no deflection and no wind."""
    return _rk4(lambda t, x: plant.derivative(t_frozen, x, 0.0, 0.0), x0, 0.0, dt, n)


def _decoupled(vehicle):
    """No slosh mass and no mode shape: nothing couples back into theta."""
    return perturb(vehicle, slosh_mass=-1.0, mode_shape=-1.0)


# --- the vehicle description -------------------------------------------------------------------
def test_vehicle_loads_with_and_without_flexible_sections(vehicle, tmp_path, source):
    assert isinstance(vehicle.slosh, SloshModel) and isinstance(vehicle.bending, BendingMode)
    assert float(vehicle.bending.attitude_sensor_station) == pytest.approx(12.0)
    assert float(vehicle.bending.rate_sensor_station) == pytest.approx(25.4)

    rigid = load_launch_vehicle(_write(tmp_path, source, _rigid_only))
    assert rigid.slosh is None and rigid.bending is None
    for t in (10.0, 50.0):
        a, b = rigid.coefficients(t), vehicle.coefficients(t)
        assert float(a.mu_alpha) == float(b.mu_alpha) and float(a.mu_c) == float(b.mu_c)
    RigidPitchPlant(rigid), SimplifiedPitchPlant(rigid)  # rigid plants need no flexible data
    with pytest.raises(ValueError, match=r"no \[slosh\] section"):
        FlexiblePitchPlant(rigid)
    with pytest.raises(ValueError, match=r"no \[slosh\] section"):
        rigid.flexible_coefficients(10.0)
    with pytest.raises(ValueError, match=r"'mode_shape' needs a vehicle with a \[bending\]"):
        perturb(rigid, mode_shape=0.5)

    def no_bending(d):
        del d["bending"]

    with pytest.raises(ValueError, match=r"no \[bending\] section"):
        FlexiblePitchPlant(load_launch_vehicle(_write(tmp_path, source, no_bending, "b.toml")))


def test_bad_flexible_tables_are_rejected(tmp_path, source):
    def setter(section, key, index, value):
        def edit(d):
            d[section][key][index] = value

        return edit

    def delete(section, key):
        def edit(d):
            del d[section][key]

        return edit

    def truncate(d):
        d["slosh"]["damping"] = d["slosh"]["damping"][:-1]

    def not_numbers(d):
        d["bending"]["frequency_rad_s"] = "fast"

    cases = [
        (setter("slosh", "mass_kg", 3, -1.0), r"slosh\.mass_kg\[3\] = -1\.0; it must be > 0"),
        (setter("slosh", "length_m", 0, 0.0), r"slosh\.length_m\[0\] = 0\.0; it must be > 0"),
        (
            setter("bending", "generalised_mass_kg", 7, 0.0),
            r"bending\.generalised_mass_kg\[7\] = 0\.0; it must be > 0",
        ),
        (setter("bending", "time_s", 4, 2.0), r"bending\.time_s.*strictly increasing"),
        (
            setter("bending", "slope_at_rate_sensor_per_m", 1, float("nan")),
            r"slope_at_rate_sensor_per_m: value at knot 1 is not finite",
        ),
        (
            setter("bending", "damping", 2, 1.5),
            r"bending\.damping\[2\] = 1\.5; a damping ratio must be in \[0, 1\)",
        ),
        (setter("slosh", "damping", 0, -0.01), r"slosh\.damping\[0\] = -0\.01"),
        (delete("slosh", "hinge_station_m"), r"\[slosh\] is missing 'hinge_station_m'"),
        (delete("geometry", "rate_sensor_station_m"), r"needs geometry\.rate_sensor_station_m"),
        (truncate, r"slosh\.time_s / damping: has 101 knots but 100 values"),
        (not_numbers, r"bending\.frequency_rad_s must be numbers"),
    ]
    for edit, match in cases:
        with pytest.raises(ValueError, match=match):
            load_launch_vehicle(_write(tmp_path, source, edit))


def test_slosh_frequency_is_sqrt_of_axial_acceleration_over_length(vehicle, tables):
    c = jax.vmap(vehicle.flexible_coefficients)(T_GRID)
    t = np.asarray(T_GRID)
    # a_x = (T_T - D) / m rebuilt from the file's tables and the flight condition
    prop, mp, aero, sl = (
        tables[k] for k in ("propulsion", "mass_properties", "aerodynamics", "slosh")
    )
    _, mach, q = jax.vmap(vehicle.flight_condition)(T_GRID)
    drag = (
        np.asarray(q)
        * tables["geometry"]["reference_area_m2"]
        * np.interp(np.asarray(mach), aero["mach"], aero["axial_force_coefficient"])
    )
    thrust = np.interp(
        t, prop["time_s"], np.add(prop["gimballed_thrust_N"], prop["fixed_thrust_N"])
    )
    a_x = (thrust - drag) / np.interp(t, mp["time_s"], mp["mass_kg"])
    omega = np.sqrt(a_x / np.interp(t, sl["time_s"], sl["length_m"]))
    np.testing.assert_allclose(np.asarray(c.slosh_frequency), omega, rtol=1e-5)
    # the frequency follows the physics: more thrust, higher frequency; its factor acts on L
    up = jax.vmap(perturb(vehicle, thrust=0.1).flexible_coefficients)(T_GRID)
    assert np.all(np.asarray(up.slosh_frequency) > np.asarray(c.slosh_frequency))
    f = jax.vmap(perturb(vehicle, slosh_frequency=-0.15).flexible_coefficients)(T_GRID)
    np.testing.assert_allclose(np.asarray(f.slosh_frequency), 0.85 * omega, rtol=1e-5)
    np.testing.assert_allclose(
        np.asarray(f.slosh_length), np.asarray(c.slosh_length) / 0.85**2, rtol=1e-6
    )


def test_slosh_and_bending_magnitudes_are_realistic_and_near_the_autopilot(vehicle, tables):
    c = jax.vmap(vehicle.flexible_coefficients)(T_GRID)
    omega_s = np.asarray(c.slosh_frequency)
    assert 3.0 <= omega_s.min() and omega_s.max() <= 8.0
    assert AUTOPILOT_BANDWIDTH <= omega_s.min() and omega_s.max() <= 2.5 * AUTOPILOT_BANDWIDTH
    assert _within(c.slosh_damping, 0.005, 0.02)
    sl = tables["slosh"]
    fraction = np.asarray(sl["mass_kg"]) / np.asarray(sl["liquid_mass_kg"])
    assert 0.02 <= fraction.min() and fraction.max() <= 0.15  # a few % of the LOX
    assert np.all(np.diff(sl["mass_kg"]) <= 0)
    # hinge in the LOX tank (13.5-25.0 m at lift-off, draining from the top), ahead of the CG
    assert np.all(
        (np.asarray(sl["hinge_station_m"]) > 13.5) & (np.asarray(sl["hinge_station_m"]) < 25.0)
    )
    assert float(c.slosh_arm.min()) > 0 and float(c.mu_p.min()) > 0

    omega_b = np.asarray(c.bending_frequency)
    assert 15.0 <= omega_b.min() and omega_b.max() <= 25.0
    assert np.all(np.diff(omega_b) > 0)  # rising as propellant burns
    assert _within(c.bending_damping, 0.005, 0.01)
    assert float(c.generalised_mass.min()) > 0


# --- the plant -----------------------------------------------------------------------------------
def test_decoupled_flexible_plant_reproduces_the_simplified_plant(vehicle):
    v = _decoupled(vehicle)
    flex, rigid = FlexiblePitchPlant(v), SimplifiedPitchPlant(v)

    def inputs(t):
        return 0.01 * jnp.sin(3.0 * t), 0.02 * jnp.sin(0.7 * t)

    def f_flex(t, x):
        return flex.derivative(t, x, *inputs(t))

    def f_rigid(t, x):
        return rigid.derivative(t, x, *inputs(t))

    # slosh and bending start excited: they must not leak into theta
    x0 = jnp.array([0.01, -0.005, 0.02, 0.1, 0.005, -0.05])
    xs_flex = _rk4(f_flex, x0, 40.0, 1e-3, 4000)
    xs_rigid = _rk4(f_rigid, x0[:2], 40.0, 1e-3, 4000)
    # identical equations; only float32 round-off of the fused arithmetic differs
    np.testing.assert_allclose(
        np.asarray(xs_flex[:, :2]), np.asarray(xs_rigid), rtol=1e-6, atol=1e-9
    )
    assert np.abs(np.asarray(xs_flex[:, 2])).max() > 0.01  # the pendulum did swing
    theta_m, rate_m = flex.sensed(45.0, xs_flex[-1])
    assert float(theta_m) == float(xs_flex[-1, 0]) and float(rate_m) == float(xs_flex[-1, 1])


@pytest.mark.parametrize("mode_shape", [0.0, -1.0])
def test_free_bending_mode_is_the_analytic_damped_oscillation(vehicle, mode_shape):
    v = perturb(vehicle, mode_shape=mode_shape)  # factor 1 (nominal) and 0 (no coupling)
    plant, t_frozen = FlexiblePitchPlant(v), 50.0
    c = v.flexible_coefficients(t_frozen)
    q0, dt, n = 0.01, 1e-3, 4000
    xs = _frozen_free_response(plant, t_frozen, jnp.zeros(6).at[4].set(q0), dt, n)
    omega, zeta = float(c.bending_frequency), float(c.bending_damping)
    # the thrust's follower force shifts the stiffness: omega_eff^2 = omega^2 - T_c sigma phi / M
    stiff = float(c.control_thrust * c.slope_at_gimbal * c.shape_at_gimbal / c.generalised_mass)
    if mode_shape == -1.0:
        assert stiff == 0.0 and omega == float(vehicle.table("bending.frequency")(t_frozen))
    sigma = zeta * omega
    omega_d = np.sqrt(omega**2 - stiff - sigma**2)
    t = np.arange(n + 1) * dt
    q = q0 * np.exp(-sigma * t) * (np.cos(omega_d * t) + sigma / omega_d * np.sin(omega_d * t))
    q_dot = -q0 * (omega_d + sigma**2 / omega_d) * np.exp(-sigma * t) * np.sin(omega_d * t)
    np.testing.assert_allclose(np.asarray(xs[:, 4]), q, atol=2e-4 * q0)
    np.testing.assert_allclose(np.asarray(xs[:, 5]), q_dot, atol=2e-4 * q0 * omega)
    assert _within(omega_d, 15.0, 25.0) and _within(zeta, 0.005, 0.01)


def test_frozen_linear_model_eigenvalues(vehicle):
    def nearest(eig, target):
        return eig[np.argmin(np.abs(eig - target))]

    def pair(omega, zeta):
        return complex(-zeta * omega, omega * np.sqrt(1 - zeta**2))

    for t in (20.0, 50.0, 80.0):
        v = _decoupled(vehicle)
        c = v.flexible_coefficients(t)
        eig = np.linalg.eigvals(np.asarray(FlexiblePitchPlant(v).matrices(t)[0], dtype=float))
        root = np.sqrt(float(c.rigid.mu_alpha))
        omega_s = np.sqrt(float(c.axial_accel / vehicle.table("slosh.length")(t)))
        expected = [
            root,
            -root,
            pair(omega_s, float(c.slosh_damping)),
            pair(float(vehicle.table("bending.frequency")(t)), float(c.bending_damping)),
        ]
        for e in expected:
            np.testing.assert_allclose(nearest(eig, e), e, rtol=1e-4)
        # nominal coupling: the bending row is decoupled from theta and tau, so its pair is
        # exact with the thrust-stiffened frequency; the rigid and slosh roots move a little
        cn = vehicle.flexible_coefficients(t)
        eig_n = np.linalg.eigvals(
            np.asarray(FlexiblePitchPlant(vehicle).matrices(t)[0], dtype=float)
        )
        stiff = float(
            cn.control_thrust * cn.slope_at_gimbal * cn.shape_at_gimbal / cn.generalised_mass
        )
        w2 = float(cn.bending_frequency) ** 2 - stiff
        b = pair(np.sqrt(w2), float(cn.bending_damping * cn.bending_frequency) / np.sqrt(w2))
        np.testing.assert_allclose(nearest(eig_n, b), b, rtol=1e-4)
        for e in expected[:3]:
            moved = abs(nearest(eig_n, e) - e) / abs(e)
            assert 1e-4 < moved < 0.1


@pytest.mark.parametrize(
    "fractions",
    [
        {},
        dict(
            thrust=0.1,
            mass=-0.15,
            slosh_frequency=-0.15,
            bending_frequency=0.15,
            mode_shape=1.0,
            sensor_slope=-2.0,
        ),
    ],
)
def test_matrices_are_the_jacobian_of_the_derivative(vehicle, fractions):
    plant = FlexiblePitchPlant(perturb(vehicle, **fractions))
    x = jnp.array([0.02, -0.01, 0.03, 0.05, 0.004, -0.02])
    for t in (5.0, 45.0, 80.0):
        jac = jax.jacfwd(plant.derivative, argnums=(1, 2, 3))(t, x, 0.01, -0.02)
        a, b, e = plant.matrices(t)
        np.testing.assert_allclose(np.asarray(jac[0]), np.asarray(a), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(np.asarray(jac[1]), np.asarray(b[:, 0]), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(np.asarray(jac[2]), np.asarray(e[:, 0]), rtol=1e-5, atol=1e-6)
        # linear in x: the derivative is exactly A x + B delta + E alpha_w
        lin = a @ x + b[:, 0] * 0.01 + e[:, 0] * -0.02
        np.testing.assert_allclose(
            np.asarray(plant.derivative(t, x, 0.01, -0.02)), np.asarray(lin), rtol=1e-5, atol=1e-6
        )
        c_jac = jax.jacfwd(lambda x, t=t: jnp.stack(plant.sensed(t, x)))(x)
        np.testing.assert_allclose(np.asarray(c_jac), np.asarray(plant.output_matrix(t)), rtol=1e-6)


def test_sensed_outputs_include_the_mode_slopes(vehicle, tables):
    k, t = 50, 50.0  # a table knot: the slopes are the file's numbers
    be = tables["bending"]
    x = jnp.array([0.02, -0.01, 0.03, 0.05, 0.004, -0.02])
    theta_m, rate_m = FlexiblePitchPlant(vehicle).sensed(t, x)
    np.testing.assert_allclose(
        float(theta_m), 0.02 + be["slope_at_attitude_sensor_per_m"][k] * 0.004, rtol=1e-6
    )
    np.testing.assert_allclose(
        float(rate_m), -0.01 + be["slope_at_rate_sensor_per_m"][k] * -0.02, rtol=1e-6
    )
    for key in ("mode_shape", "sensor_slope"):  # -2.0: factor -1, the slope terms reversed
        th, r = FlexiblePitchPlant(perturb(vehicle, **{key: -2.0})).sensed(t, x)
        np.testing.assert_allclose(float(th) - 0.02, -(float(theta_m) - 0.02), rtol=1e-5)
        np.testing.assert_allclose(float(r) + 0.01, -(float(rate_m) + 0.01), rtol=1e-5)
    for plant in (RigidPitchPlant(vehicle), SimplifiedPitchPlant(vehicle)):
        y = plant.init() + jnp.arange(1.0, plant.init().size + 1)
        assert tuple(map(float, plant.sensed(t, y))) == (1.0, 2.0)


def test_mode_shape_sign_is_a_relabelling_but_the_sensor_slope_sign_is_not(vehicle):
    """Reversing every shape and slope maps q -> -q: the sensed response to the deflection is
    unchanged. Reversing the sensor slopes alone flips the bending part of it."""
    t = 50.0

    def response(v, omega):
        plant = FlexiblePitchPlant(v)
        a, b, _ = plant.matrices(t)
        g = plant.output_matrix(t) @ np.linalg.solve(
            1j * omega * np.eye(6) - np.asarray(a), np.asarray(b)
        )
        return np.asarray(g)[:, 0]

    omega_b = float(vehicle.flexible_coefficients(t).bending_frequency)
    nominal = response(vehicle, omega_b)
    np.testing.assert_allclose(
        response(perturb(vehicle, mode_shape=-2.0), omega_b), nominal, rtol=1e-4
    )
    rigid_part = response(_decoupled(vehicle), omega_b)
    flipped = response(perturb(vehicle, sensor_slope=-2.0), omega_b)
    assert np.all(
        np.abs(nominal - rigid_part) > 10 * np.abs(rigid_part)
    )  # bending dominates at omega_b
    np.testing.assert_allclose(flipped - rigid_part, -(nominal - rigid_part), rtol=0.05)


def test_closed_loop_measures_what_the_flexible_plant_senses(vehicle, tmp_path):
    from jaxfc.config import build_closed_loop, load_config

    cfg_path = tmp_path / "run.toml"
    cfg_path.write_text(
        '[vehicle]\nfile = "slv_generic"\n[controller]\nkind = "gain_scheduled_pid"\n'
    )
    loop = build_closed_loop(load_config(cfg_path, []))
    loop = eqx.tree_at(lambda lp: lp.plant, loop, FlexiblePitchPlant(loop.plant.vehicle))
    y = loop.init()
    y["plant"] = jnp.array([0.02, -0.01, 0.03, 0.05, 0.004, -0.02])
    meas = loop.measure(30.0, y, jnp.zeros(2))
    np.testing.assert_allclose(
        np.asarray(meas), np.asarray(jnp.stack(loop.plant.sensed(30.0, y["plant"])))
    )
    assert abs(float(meas[1]) - (-0.01)) > 1e-4  # the rate gyro sees the bending


def test_flexible_parameters_figure_is_written(vehicle, tmp_path):
    from jaxfc.studies import flexible_parameters_figure

    (path,) = flexible_parameters_figure(vehicle, tmp_path)
    assert path.name == "flexible_parameters.png" and path.stat().st_size > 10_000
