"""State estimators (thesis 3.4, eq. 3.74-3.81) against linear-Gaussian truth.

The test model is a rigid, aerodynamically unstable pitch plane with one lightly damped
bending mode, ``x = [theta, theta_dot, q, q_dot]``, measured like a launch vehicle's
attitude and rate sensors, whose readings include the mode slopes:
``z = [theta + sigma_pos q, theta_dot + sigma_r q_dot] + v``. The truth is propagated by
the exact discretisation of the linear SDE (matrix exponential, Van Loan), so any bias of
the filter's own RK4 propagation would show in the statistics.
"""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sla
import scipy.stats as st

from jaxfc.components import EstimatorState, ExtendedKalmanFilter, PassThrough

MU_ALPHA, MU_C = 2.0, 3.0  # 1/s^2
MODE_FREQUENCY, MODE_DAMPING = 2 * np.pi * 2.0, 0.01  # rad/s, lightly damped 2 Hz mode
MODE_TO_RIGID, DEFLECTION_TO_MODE = -0.5, 10.0  # bending moment on theta'', gimbal on q''
SLOPE_POSITION, SLOPE_RATE = 0.03, 0.03  # mode slopes at the sensors (rad per unit q)
SAMPLE_PERIOD = 0.01  # s, 100 Hz sensors
NUM_STATES = 4

A = np.array(
    [
        [0.0, 1.0, 0.0, 0.0],
        [MU_ALPHA, 0.0, MODE_TO_RIGID, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [0.0, 0.0, -(MODE_FREQUENCY**2), -2 * MODE_DAMPING * MODE_FREQUENCY],
    ]
)
B = np.array([0.0, MU_C, 0.0, -DEFLECTION_TO_MODE])
C = np.array([[1.0, 0.0, SLOPE_POSITION, 0.0], [0.0, 1.0, 0.0, SLOPE_RATE]])
Q_C = np.diag([0.0, 1e-6, 0.0, 1e-3])  # gust torque and modal forcing, spectral densities
R = np.diag([np.radians(0.01) ** 2, np.radians(0.05) ** 2])  # per-sample sensor noise
P0 = np.diag([np.radians(0.5) ** 2, np.radians(0.5) ** 2, 0.01**2, 0.05**2])
# A PD loop on the true rigid states (the input is known to the filter), sampled and held.
FEEDBACK = np.array([(9.0 + MU_ALPHA) / MU_C, 2 * 0.7 * 3.0 / MU_C, 0.0, 0.0])
NUM_RUNS, NUM_STEPS = 32, 800


def _exact_discretisation(dt):
    """``(Phi, Gamma_u, Q_d)`` of ``x' = A x + B u + w`` over ``dt`` with ``u`` held."""
    n = NUM_STATES
    van_loan = np.zeros((2 * n, 2 * n))
    van_loan[:n, :n], van_loan[:n, n:], van_loan[n:, n:] = -A, Q_C, A.T
    g = sla.expm(van_loan * dt)
    phi = g[n:, n:].T
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n] = A, B
    return phi, sla.expm(aug * dt)[:n, n], phi @ g[:n, n:]


def _filter(measurement_noise=R, substeps=2):
    a, b, c = jnp.asarray(A), jnp.asarray(B), jnp.asarray(C)
    return ExtendedKalmanFilter(
        dynamics=lambda t, x, u: a @ x + b * u,
        measurement=lambda t, x: c @ x,
        process_noise=jnp.asarray(Q_C),
        measurement_noise=jnp.asarray(measurement_noise),
        substeps=substeps,
    )


@eqx.filter_jit
def _monte_carlo(ekf, keys):
    """Per run and step: NEES, NIS, estimation error, rate-measurement error, true state."""
    phi, gamma_u, q_d = map(jnp.asarray, _exact_discretisation(SAMPLE_PERIOD))
    chol_q = jnp.linalg.cholesky(q_d + 1e-30 * jnp.eye(NUM_STATES))
    chol_r, chol_0 = jnp.linalg.cholesky(jnp.asarray(R)), jnp.linalg.cholesky(jnp.asarray(P0))
    c, feedback = jnp.asarray(C), jnp.asarray(FEEDBACK)

    def one_run(key):
        k0, kw, kv = jax.random.split(key, 3)
        x0 = chol_0 @ jax.random.normal(k0, (NUM_STATES,))
        w = jax.random.normal(kw, (NUM_STEPS, NUM_STATES)) @ chol_q.T
        v = jax.random.normal(kv, (NUM_STEPS, 2)) @ chol_r.T

        def step(carry, noise):
            x, belief, k = carry
            t = k * SAMPLE_PERIOD
            u = -feedback @ x
            belief = ekf.predict(belief, t, SAMPLE_PERIOD, u)
            x = phi @ x + gamma_u * u + noise[0]
            z = c @ x + noise[1]
            nu, s = ekf.innovation(belief, t + SAMPLE_PERIOD, z)
            belief = ekf.update(belief, t + SAMPLE_PERIOD, z)
            err = x - belief.mean
            nees = err @ jnp.linalg.solve(belief.covariance, err)
            nis = nu @ jnp.linalg.solve(s, nu)
            return (x, belief, k + 1), (nees, nis, err, z[1] - x[1], x)

        belief0 = ekf.init(jnp.zeros(NUM_STATES), jnp.asarray(P0))
        _, out = jax.lax.scan(step, (x0, belief0, 0), (w, v))
        return out

    return jax.vmap(one_run)(keys)


@pytest.fixture(scope="module")
def monte_carlo():
    with jax.enable_x64(True):
        keys = jax.random.split(jax.random.PRNGKey(42), NUM_RUNS)
        consistent = [np.asarray(a) for a in _monte_carlo(_filter(), keys)]
        overconfident = [np.asarray(a) for a in _monte_carlo(_filter(R / 4.0), keys)]
    return consistent, overconfident


def _nis_interval(samples, dof, level):
    lo, hi = st.chi2.ppf([(1 - level) / 2, (1 + level) / 2], samples * dof)
    return lo / samples, hi / samples


def test_ekf_errors_are_consistent_with_its_covariance(monte_carlo):
    """NEES averaged over 32 runs stays inside its two-sided 99 % chi-square interval at
    >= 95 % of the sample times, and the NIS (white for a consistent filter) averaged over
    all runs and times lies in its 99.9 % interval. A filter told the sensors are twice as
    good as they are fails the NIS test: the statistic has power."""
    (nees, nis, *_), (_, nis_bad, *_) = monte_carlo
    n_runs = nees.shape[0]
    lo, hi = st.chi2.ppf([0.005, 0.995], n_runs * NUM_STATES) / n_runs
    run_mean = nees.mean(axis=0)
    assert np.mean((run_mean > lo) & (run_mean < hi)) >= 0.95
    assert lo < run_mean.mean() < hi
    lo, hi = _nis_interval(nis.size, 2, 0.999)
    assert lo < nis.mean() < hi, (lo, nis.mean(), hi)
    assert nis_bad.mean() > 1.5 * hi


def test_ekf_rate_estimate_is_much_less_noisy_than_the_measurement(monte_carlo):
    """The rate gyro reads ``theta_dot + sigma_r q_dot + v``; the filter separates the
    bending contamination and the noise: its rate error is < 0.3 of the sensor's."""
    (_, _, err, rate_meas_err, x), _ = monte_carlo
    settle = int(1.0 / SAMPLE_PERIOD)
    ratio = err[:, settle:, 1].std() / rate_meas_err[:, settle:].std()
    assert ratio < 0.3, ratio
    # Not vacuous: the bending mode really contaminates the gyro well above its noise.
    assert SLOPE_RATE * x[:, settle:, 3].std() > 2.0 * np.sqrt(R[1, 1])


def test_ekf_prediction_is_the_exact_linear_propagation():
    """Over one sample period RK4 reproduces ``Phi m + Gamma_u u`` and
    ``Phi P Phi^T + Q_d`` (Van Loan); integrating :meth:`derivative` with diffrax agrees."""
    with jax.enable_x64(True):
        ekf = _filter(substeps=4)
        phi, gamma_u, q_d = _exact_discretisation(SAMPLE_PERIOD)
        mean = np.array([0.01, -0.02, 0.005, 0.1])
        belief = ekf.init(jnp.asarray(mean), jnp.asarray(P0))
        u = 0.03
        pred = ekf.predict(belief, 0.0, SAMPLE_PERIOD, u)
        exact_mean, exact_cov = phi @ mean + gamma_u * u, phi @ P0 @ phi.T + q_d
        assert np.abs(pred.mean - exact_mean).max() <= 1e-7 * np.abs(exact_mean).max()
        assert np.abs(pred.covariance - exact_cov).max() <= 1e-7 * np.abs(exact_cov).max()
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(lambda t, s, args: ekf.derivative(t, s, u)),
            diffrax.Tsit5(),
            0.0,
            SAMPLE_PERIOD,
            SAMPLE_PERIOD / 4,
            belief,
        )
        via_diffrax = jax.tree.map(lambda a: a[-1], sol.ys)
        diff = np.abs(via_diffrax.covariance - pred.covariance).max()
        assert diff <= 1e-7 * np.abs(exact_cov).max()


def test_ekf_update_is_the_information_form_and_linearises_nonlinear_models():
    """Measurement update: ``P+^-1 = P^-1 + H^T R^-1 H`` (the Joseph form is exact); the
    Jacobian of a nonlinear measurement (``h = [sin theta, theta_dot]``) is taken at the
    estimate."""
    with jax.enable_x64(True):
        theta = 0.4
        ekf = ExtendedKalmanFilter(
            dynamics=lambda t, x, u: jnp.stack([x[1], -jnp.sin(x[0]) + u]),
            measurement=lambda t, x: jnp.stack([jnp.sin(x[0]), x[1]]),
            process_noise=jnp.zeros((2, 2)),
            measurement_noise=jnp.diag(jnp.array([1e-4, 4e-4])),
        )
        p = np.array([[0.02, 0.003], [0.003, 0.01]])
        belief = ekf.init(jnp.array([theta, 0.1]), jnp.asarray(p))
        post = ekf.update(belief, 0.0, jnp.array([np.sin(theta) + 0.01, 0.08]))
        h = np.array([[np.cos(theta), 0.0], [0.0, 1.0]])
        info = np.linalg.inv(p) + h.T @ np.linalg.inv(np.diag([1e-4, 4e-4])) @ h
        assert np.allclose(np.linalg.inv(post.covariance), info, rtol=1e-9)
        f_x = np.array([[0.0, 1.0], [-np.cos(theta), 0.0]])
        rate = ekf.derivative(0.0, belief, 0.0).covariance
        assert np.allclose(rate, f_x @ p + p @ f_x.T, rtol=1e-12)


def test_pass_through_estimate_is_the_measurement():
    est = PassThrough()
    belief = est.init(jnp.zeros(2), jnp.eye(2))
    belief = est.predict(belief, 0.0, 0.01, 0.0)
    z = jnp.array([0.1, -0.2])
    assert np.array_equal(est.estimate(est.update(belief, 0.01, z)), z)
    deriv = est.derivative(0.0, belief, 0.0)
    assert isinstance(deriv, EstimatorState) and not np.any(deriv.mean)
    with pytest.raises(ValueError, match="measurement shape"):
        est.update(belief, 0.01, jnp.array([0.1]))
