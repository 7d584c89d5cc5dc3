"""State estimators: a continuous-discrete extended Kalman filter and a pass-through.

The adaptive laws of chapter 3 feed back the full state, but a launch vehicle measures
only attitude and rate, both contaminated by the bending-mode slopes at the sensors and
by noise. The EKF (thesis section 3.4, eq. 3.74-3.81) estimates the state of

    ``x' = f(t, x, u) + w(t)``,   ``E[w(t) w(s)^T] = Q delta(t - s)``           (3.74, 3.76)
    ``z_k = h(t_k, x(t_k)) + v_k``,  ``v_k ~ N(0, R)``                           (3.75, 3.77)

where the sensors are sampled (every autopilot frame), so the filter is the
*continuous-discrete* form of (3.78)-(3.81): between samples the mean and covariance
follow

    ``x_hat' = f(t, x_hat, u)``, ``P' = F P + P F^T + Q``, ``F = df/dx |_x_hat`` (3.78, 3.80, 3.81)

(the Riccati ODE of (3.81) without its continuous measurement term), and at a sample

    ``H = dh/dx |_x_hat``,  ``S = H P H^T + R``,  ``K = P H^T S^-1``,
    ``x_hat <- x_hat + K (z - h(t, x_hat))``,
    ``P <- (I - K H) P (I - K H)^T + K R K^T``                        (Joseph form)

The continuous filter of (3.78)/(3.81) is the limit of this one with ``R = R_c / dt``.
Jacobians come from :func:`jax.jacfwd`, so ``f`` and ``h`` may be any JAX function or
Equinox module (a plant whose coefficients vary with ``t``, a measurement with mode
slopes ``z = [theta + sigma_pos q, theta_dot + sigma_r q_dot]``).

Covariance propagation: :meth:`ExtendedKalmanFilter.predict` integrates the mean and the
Riccati ODE jointly with classical RK4 (``substeps`` steps per call), which is exact to
O(dt^5) per step for smooth models, works for nonlinear ``f`` and is differentiable;
:meth:`ExtendedKalmanFilter.derivative` exposes the same vector field so the closed loop
may instead integrate the filter with the plant in one diffrax solve.

Example (rigid pitch plane, attitude and rate measured)::

    ekf = ExtendedKalmanFilter(
        dynamics=lambda t, x, u: jnp.array([x[1], 4.5 * x[0] + 3.6 * u]),
        measurement=lambda t, x: x,
        process_noise=jnp.diag(jnp.array([0.0, 1e-4])),
        measurement_noise=jnp.diag(jnp.array([1e-8, 1e-6])),
    )
    state = ekf.init(jnp.zeros(2), 1e-4 * jnp.eye(2))
    state = ekf.predict(state, t, dt, u)
    state = ekf.update(state, t + dt, z)
    x_hat = ekf.estimate(state)
"""

from __future__ import annotations

import abc
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..sim._linalg import matmul, matvec, solve_small

Scalar = Float[Array, ""]
Dynamics = Callable[[Scalar, Float[Array, " n"], Float[Array, "*u"]], Float[Array, " n"]]
Measurement = Callable[[Scalar, Float[Array, " n"]], Float[Array, " k"]]


class EstimatorState(eqx.Module):
    """A Gaussian belief: ``mean`` ``(n,)`` and ``covariance`` ``(n, n)`` (state units)."""

    mean: Float[Array, " n"]
    covariance: Float[Array, "n n"]


class AbstractEstimator(eqx.Module):
    """Estimator interface: ``init``, continuous ``derivative``/``predict``, ``update``."""

    def init(self, mean: Float[Array, " n"], covariance: Float[Array, "n n"]) -> EstimatorState:
        """The belief at ``t0``."""
        return EstimatorState(jnp.asarray(mean), jnp.asarray(covariance))

    @abc.abstractmethod
    def derivative(self, t: Scalar, state: EstimatorState, u) -> EstimatorState:
        """Time derivative of the belief between measurements."""

    @abc.abstractmethod
    def predict(self, state: EstimatorState, t: Scalar, dt: Scalar, u) -> EstimatorState:
        """The belief at ``t + dt`` (s), with the input ``u`` held over the interval."""

    @abc.abstractmethod
    def update(self, state: EstimatorState, t: Scalar, z: Float[Array, " k"]) -> EstimatorState:
        """The belief after the measurement ``z`` taken at ``t``."""

    def estimate(self, state: EstimatorState) -> Float[Array, " n"]:
        """The state estimate fed to the controller."""
        return state.mean


class ExtendedKalmanFilter(AbstractEstimator):
    """Continuous-discrete EKF for ``x' = f(t, x, u) + w``, ``z = h(t, x) + v`` (3.74-3.81).

    Attributes:
        dynamics: ``f(t, x, u) -> x'`` (``(n,)``), a function or an Equinox module.
        measurement: ``h(t, x) -> z`` (``(k,)``).
        process_noise: ``Q``, ``(n, n)``, the spectral density of ``w`` (units of
            ``x'^2 s``), symmetric positive semi-definite.
        measurement_noise: ``R``, ``(k, k)``, the covariance of each sample's noise
            (e.g. ``diag(sigma_theta^2, sigma_rate^2)``), symmetric positive definite.
        substeps: static; RK4 steps per :meth:`predict`.
    """

    dynamics: Dynamics
    measurement: Measurement
    process_noise: Float[Array, "n n"] = eqx.field(converter=jnp.asarray)
    measurement_noise: Float[Array, "k k"] = eqx.field(converter=jnp.asarray)
    substeps: int = eqx.field(static=True, default=1)

    def derivative(self, t: Scalar, state: EstimatorState, u) -> EstimatorState:
        """``(x_hat', P')`` with ``P' = F P + P F^T + Q`` (3.78, 3.81 between samples)."""
        f_x = jax.jacfwd(self.dynamics, argnums=1)(t, state.mean, u)
        p = state.covariance
        p_dot = matmul(f_x, p) + matmul(p, f_x.T) + self.process_noise
        return EstimatorState(self.dynamics(t, state.mean, u), p_dot)

    def predict(self, state: EstimatorState, t: Scalar, dt: Scalar, u) -> EstimatorState:
        h = dt / self.substeps

        def rk4(i, s):
            t0 = t + i * h
            k1 = self.derivative(t0, s, u)
            k2 = self.derivative(t0 + h / 2, _axpy(h / 2, k1, s), u)
            k3 = self.derivative(t0 + h / 2, _axpy(h / 2, k2, s), u)
            k4 = self.derivative(t0 + h, _axpy(h, k3, s), u)
            incr = jax.tree.map(lambda a, b, c, d: (a + 2 * b + 2 * c + d) / 6, k1, k2, k3, k4)
            return _axpy(h, incr, s)

        out = jax.lax.fori_loop(0, self.substeps, rk4, state)
        return EstimatorState(out.mean, _symmetric(out.covariance))

    def innovation(self, state: EstimatorState, t: Scalar, z: Float[Array, " k"]):
        """``(nu, S)``: the innovation ``z - h(t, x_hat)`` and its covariance ``H P H^T + R``."""
        h_x = jax.jacfwd(self.measurement, argnums=1)(t, state.mean)
        s = matmul(matmul(h_x, state.covariance), h_x.T) + self.measurement_noise
        return z - self.measurement(t, state.mean), s

    def update(self, state: EstimatorState, t: Scalar, z: Float[Array, " k"]) -> EstimatorState:
        h_x = jax.jacfwd(self.measurement, argnums=1)(t, state.mean)
        nu, s = self.innovation(state, t, z)
        p = state.covariance
        gain = solve_small(s, matmul(h_x, p)).T  # K = P H^T S^-1 (S, P symmetric)
        i_kh = jnp.eye(p.shape[0], dtype=p.dtype) - matmul(gain, h_x)
        p_new = matmul(matmul(i_kh, p), i_kh.T) + matmul(
            matmul(gain, self.measurement_noise), gain.T
        )
        return EstimatorState(state.mean + matvec(gain, nu), _symmetric(p_new))


class PassThrough(AbstractEstimator):
    """No filtering: the estimate is the latest measurement, which must be the state.

    For loops that measure their whole state (the rigid pitch plane, ``z = [theta,
    theta_dot]``); the covariance is carried unchanged. Same interface as
    :class:`ExtendedKalmanFilter`, so the closed loop is written once.
    """

    def derivative(self, t: Scalar, state: EstimatorState, u) -> EstimatorState:
        return jax.tree.map(jnp.zeros_like, state)

    def predict(self, state: EstimatorState, t: Scalar, dt: Scalar, u) -> EstimatorState:
        return state

    def update(self, state: EstimatorState, t: Scalar, z: Float[Array, " k"]) -> EstimatorState:
        z = jnp.asarray(z, dtype=state.mean.dtype)
        if z.shape != state.mean.shape:
            raise ValueError(
                f"PassThrough: measurement shape {z.shape} is not the state shape "
                f"{state.mean.shape}; use an ExtendedKalmanFilter to estimate unmeasured states"
            )
        return EstimatorState(z, state.covariance)


def _axpy(a, x: EstimatorState, y: EstimatorState) -> EstimatorState:
    return jax.tree.map(lambda xi, yi: yi + a * xi, x, y)


def _symmetric(p):
    return 0.5 * (p + p.T)
