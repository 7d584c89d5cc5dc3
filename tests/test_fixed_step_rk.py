"""jaxfc's fixed-step Runge-Kutta solver (jaxfc.sim.FixedStepRK) against diffrax's
own steps and the analytic solution of a linear ODE."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc.sim import FixedStepRK

LAM = jnp.array([[-1.0, 4.0], [-4.0, -1.0]])  # damped oscillator: exp(LAM t) is known


def _solve(solver, dt, lam=LAM, t1=2.0):
    term = diffrax.ODETerm(lambda t, y, args: {"x": args @ y["x"], "s": jnp.sin(t) * y["s"]})
    y0 = {"x": jnp.array([1.0, 0.5]), "s": jnp.array(1.0)}
    sol = diffrax.diffeqsolve(
        term, solver, 0.0, t1, dt, y0, args=lam, stepsize_controller=diffrax.ConstantStepSize()
    )
    return jax.tree_util.tree_map(lambda a: a[-1], sol.ys)


def _exact(t1=2.0):
    x = jax.scipy.linalg.expm(LAM * t1) @ jnp.array([1.0, 0.5])
    return {"x": x, "s": jnp.exp(1.0 - jnp.cos(t1))}  # s' = sin(t) s, s(0) = 1


@pytest.mark.parametrize("method", [diffrax.Heun, diffrax.Midpoint, diffrax.Ralston])
def test_same_method_as_diffrax_and_second_order(method):
    ours, theirs = _solve(FixedStepRK.of(method), 0.01), _solve(method(), 0.01)
    for k in ("x", "s"):
        np.testing.assert_allclose(ours[k], theirs[k], rtol=2e-5, atol=2e-6)
    exact = _exact()
    errors = []
    for dt in (0.04, 0.02):
        y = _solve(FixedStepRK.of(method), dt)
        errors.append(float(jnp.max(jnp.abs(y["x"] - exact["x"]))))
    assert 3.3 < errors[0] / errors[1] < 4.7  # halving the step quarters the error


def test_gradient_through_the_solve_equals_diffrax_heun():
    def loss(solver, lam):
        return jnp.sum(_solve(solver, 0.02, lam)["x"] ** 2)

    ours = jax.grad(lambda lam: loss(FixedStepRK.of(diffrax.Heun), lam))(LAM)
    theirs = jax.grad(lambda lam: loss(diffrax.Heun(), lam))(LAM)
    np.testing.assert_allclose(ours, theirs, rtol=1e-4, atol=1e-6)


def test_an_implicit_method_is_refused():
    with pytest.raises(ValueError, match="implicit"):
        FixedStepRK.of(diffrax.Kvaerno3)
