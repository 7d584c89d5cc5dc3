"""Lyapunov inequalities of the adaptive laws on the design model (eq. 2.20-2.31)."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc import IntegralReference, SecondOrderReference
from jaxfc.adaptation import QuadraticLaw
from jaxfc.controllers import MRAC, matching_gains

MU_ALPHA, MU_C = 4.5, 3.6  # a frozen, unstable design point
GAMMA_ALL = np.array([20.0, 10.0, 30.0, 15.0])


def _command(t):
    # Scaled up from flight values so that adaptation is clearly active.
    return 0.3 * jnp.sin(0.8 * t) + 0.2 * (t > 2.0)


def _run(integral: bool, zero_lag: bool = False):
    if integral:
        ref = IntegralReference(jnp.array(3.5), jnp.array(0.7), jnp.array(0.5), zero_lag=zero_lag)
    else:
        ref = SecondOrderReference(jnp.array(3.5), jnp.array(0.7))
    ideal = matching_gains(MU_ALPHA, MU_C, ref)
    GAMMA = GAMMA_ALL[: ideal.shape[0]]
    # Start away from the ideal gains: adaptation has work to do.
    ctrl = MRAC(ref, QuadraticLaw(jnp.asarray(GAMMA)), jnp.eye(ref.size), 0.6 * ideal, integral)
    a = jnp.array([[0.0, 1.0], [MU_ALPHA, 0.0]])
    b = jnp.array([0.0, MU_C])

    def field(t, y, args):
        u_c = _command(t)
        u = ctrl.command(t, y["c"], y["x"], u_c)
        return {"x": a @ y["x"] + b * u, "c": ctrl.derivative(t, y["c"], y["x"], u_c)}

    y0 = {"x": jnp.array([jnp.radians(1.0), 0.0]), "c": ctrl.init()}
    ts = jnp.linspace(0.0, 20.0, 2001)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field),
        diffrax.Tsit5(),
        0.0,
        20.0,
        1e-3,
        y0,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.ConstantStepSize(),
        max_steps=20_001,
    )

    def lyapunov(y):
        e = ctrl.tracking_error(y["c"], y["x"])
        p = ctrl.lyapunov_matrix(0.0)
        dk = (y["c"]["gains"] - ideal)[:, 0]
        return e @ p @ e + MU_C * jnp.sum(dk**2 / jnp.asarray(GAMMA)), e @ e

    v, e2 = jax.vmap(lyapunov)(sol.ys)
    return np.asarray(ts), np.asarray(v), np.asarray(e2), sol.ys


@pytest.mark.parametrize(
    "integral, zero_lag",
    [(False, False), (True, False), (True, True)],
    ids=["adaptive_pd", "adaptive_pid", "adaptive_pid_zero_lag"],
)
def test_lyapunov_function_never_increases(integral, zero_lag):
    with jax.enable_x64(True):
        t, v, e2, ys = _run(integral, zero_lag)
    dv = np.diff(v)
    assert np.all(dv <= 1e-12 * v[0]), f"V increased by {dv.max():.3e}"
    # V' = -e^T Q e with Q = I: the decrease equals the integral of |e|^2.
    decrease = v[0] - v[-1]
    integral_e2 = np.trapezoid(e2, t)
    assert decrease == pytest.approx(integral_e2, rel=1e-3)
    # Not vacuous: V really drops and the gains really adapt.
    assert decrease > 0.01 * v[0]
    gains = np.asarray(ys["c"]["gains"])[:, :, 0]
    assert np.linalg.norm(gains[-1] - gains[0]) > 0.05 * np.linalg.norm(gains[0])


def test_tracking_error_converges_while_gains_stay_bounded():
    with jax.enable_x64(True):
        t, v, e2, ys = _run(False)

    # Barbalat: e -> 0. The squared error integrated over the last 5 s is a small
    # fraction of that over the first 5 s, and still shrinking.
    def energy(lo, hi):
        m = (t >= lo) & (t < hi)
        return np.trapezoid(e2[m], t[m])

    assert energy(15, 20) < 0.1 * energy(0, 5)
    assert energy(15, 20) < energy(10, 15)
    gains = np.asarray(ys["c"]["gains"])
    assert np.all(np.isfinite(gains))


def test_flight_constants_give_the_same_autopilot_to_the_bit():
    """MRAC's per-flight Lyapunov matrix (solved once by ``simulate``) is the one it
    solves at every evaluation without it: same derivative and command to the bit; a
    scheduled reference model has no flight constant (its ``P(t)`` varies)."""
    ref = IntegralReference(jnp.array(3.5), jnp.array(0.7), jnp.array(3.5), zero_lag=True)
    gains = matching_gains(MU_ALPHA, MU_C, ref)
    ctrl = MRAC(ref, QuadraticLaw(jnp.asarray(GAMMA_ALL)), jnp.eye(3), 0.6 * gains, True)
    p = ctrl.flight_constants()
    a_m, _ = ref.matrices(0.0)
    np.testing.assert_allclose(a_m.T @ p + p @ a_m, -np.eye(3), atol=1e-5)
    cached = ctrl.with_constants(p)
    state = jax.tree_util.tree_map(lambda x: x + 0.01, ctrl.init())
    meas, u_c = jnp.array([0.02, -0.01]), jnp.array(0.03)
    for t in (0.0, 37.5):
        for a, b in zip(
            jax.tree_util.tree_leaves(ctrl.derivative(t, state, meas, u_c)),
            jax.tree_util.tree_leaves(cached.derivative(t, state, meas, u_c)),
            strict=True,
        ):
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
        assert ctrl.command(t, state, meas, u_c) == cached.command(t, state, meas, u_c)
    assert ctrl.frame_constants(10.0) is None  # a flight constant, not a frame one


def test_a_scheduled_model_holds_its_lyapunov_matrix_over_a_frame():
    """A scheduled reference model has no flight constant; its frame constant at ``t`` is
    ``P(t)``, and the autopilot holding it is, at ``t``, the one solving ``P(t)``."""
    knots = jnp.array([0.0, 50.0, 100.0])
    ref = IntegralReference(jnp.array([3.5, 2.5, 3.5]), jnp.array(0.7), jnp.array(3.5), True, knots)
    gains = matching_gains(MU_ALPHA, MU_C, ref)
    ctrl = MRAC(ref, QuadraticLaw(jnp.asarray(GAMMA_ALL)), jnp.eye(3), gains, True)
    assert ctrl.flight_constants() is None
    state = jax.tree_util.tree_map(lambda x: x + 0.01, ctrl.init())
    meas, u_c = jnp.array([0.02, -0.01]), jnp.array(0.03)
    for t in (0.0, 25.0, 50.0):
        held = ctrl.with_constants(ctrl.frame_constants(t))
        a_m, _ = ref.matrices(t)
        p = np.asarray(held.lyapunov_matrix(t + 0.01))  # held, not re-solved, over the frame
        np.testing.assert_allclose(a_m.T @ p + p @ a_m, -np.eye(3), atol=1e-5)
        for a, b in zip(
            jax.tree_util.tree_leaves(ctrl.derivative(t, state, meas, u_c)),
            jax.tree_util.tree_leaves(held.derivative(t, state, meas, u_c)),
            strict=True,
        ):
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
    assert not np.allclose(ctrl.frame_constants(0.0), ctrl.frame_constants(25.0))
