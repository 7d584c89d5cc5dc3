"""The rectangular projection operator (thesis 4.30-4.40) against what the theory promises.

Every test checks an inequality or identity of section 4.3.1, with a control where it
matters that shows the check is not vacuous (the quadratic law breaks the box).
"""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc.adaptation import (
    AdaptationContext,
    QuadraticLaw,
    RectangularProjectionLaw,
    rectangular_project,
)
from jaxfc.components import SecondOrderReference
from jaxfc.controllers import StateCommandRegressor, StateFeedbackMRAC
from jaxfc.sim import solve_lyapunov


def test_projection_inequality_4_33_holds_on_random_samples():
    """``(theta_i - theta*_i)(Gamma^-1 Proj_i(theta, Gamma y) - y_i) <= 0`` for every
    element, theta anywhere in (and a little outside) the box, theta* in the inner box."""
    with jax.enable_x64(True):
        count, k = 50_000, 6
        keys = jax.random.split(jax.random.PRNGKey(1), 6)
        lower = jax.random.uniform(keys[0], (k,), minval=-3.0, maxval=0.0)
        upper = lower + jax.random.uniform(keys[1], (k,), minval=1.0, maxval=4.0)
        delta = 0.3
        span = upper - lower
        theta = lower + span * jax.random.uniform(keys[2], (count, k), minval=-0.1, maxval=1.1)
        star = (lower + delta) + (span - 2 * delta) * jax.random.uniform(keys[3], (count, k))
        y = 3.0 * jax.random.normal(keys[4], (count, k))
        gamma = jnp.exp(2.0 * jax.random.normal(keys[5], (count, k)))
        proj = jax.jit(rectangular_project)(theta, gamma * y, lower, upper, delta)
        lhs = (theta - star) * (proj / gamma - y)
        scale = jnp.abs(theta - star) * jnp.abs(y)  # round-off of Gamma^-1 (Gamma y)
        assert float(jnp.max(lhs / scale)) <= 1e-12
        # Both the identity and the scaled branches are exercised, strictly.
        changed = proj != gamma * y
        assert 0.05 < float(jnp.mean(changed)) < 0.5
        assert float(jnp.min(lhs)) < -1e-3
        # Untouched strictly inside the inner box; zero outward rate on the bounds.
        inner = (theta > lower + delta) & (theta < upper - delta)
        assert np.array_equal(np.asarray(proj[inner]), np.asarray((gamma * y)[inner]))
        at_upper = rectangular_project(jnp.broadcast_to(upper, y.shape), y, lower, upper, delta)
        at_lower = rectangular_project(jnp.broadcast_to(lower, y.shape), y, lower, upper, delta)
        assert float(jnp.max(at_upper)) <= 0.0 and float(jnp.min(at_lower)) >= 0.0
        # Outside the box the outward rate is reversed: the gain is pushed back in.
        above = rectangular_project(upper + 0.1, jnp.ones(k), lower, upper, delta)
        assert np.all(np.asarray(above) < 0.0)


def test_equals_the_quadratic_law_strictly_inside_the_inner_box():
    with jax.enable_x64(True):
        keys = jax.random.split(jax.random.PRNGKey(2), 5)
        p, m, n = 5, 2, 3
        quad = QuadraticLaw(jnp.exp(jax.random.normal(keys[0], (p,))))
        lower, upper = -jnp.ones((p, m)), 2.0 * jnp.ones((p, m))
        law = RectangularProjectionLaw(quad, lower, upper, 0.25)
        both = jax.jit(lambda g, c: (law.derivative(g, c), quad.derivative(g, c)))
        for i in range(20):
            ks = jax.random.split(jax.random.fold_in(keys[1], i), 4)
            ctx = AdaptationContext(
                error=jax.random.normal(ks[0], (n,)),
                regressor=jax.random.normal(ks[1], (p,)),
                lyapunov_matrix=solve_lyapunov(-jnp.eye(n) * 2.0, jnp.eye(n)),
                input_matrix=jax.random.normal(ks[2], (n, m)),
                nominal_gains=jnp.zeros((p, m)),
            )
            gains = jax.random.uniform(ks[3], (p, m), minval=-0.74, maxval=1.74)
            projected, plain = both(gains, ctx)
            assert np.array_equal(np.asarray(projected), np.asarray(plain))


MU_ALPHA, MU_C = 4.5, 3.6  # an unstable second-order plant, 1/s^2


def _run(law, initial_gains, t_final=40.0, dt=2e-3):
    """``theta'' = mu_alpha theta + mu_c u + xi`` with a large held random disturbance ``xi``
    and no command (no excitation: the classic setting for parameter drift)."""
    ref = SecondOrderReference(jnp.array(3.0), jnp.array(0.8))
    mrac = StateFeedbackMRAC(
        ref,
        law,
        StateCommandRegressor(negate_state=True, include_command=True),
        jnp.array([[0.0], [1.0]]),
        jnp.eye(2),
        initial_gains,
    )
    d = 6.0 * jax.random.uniform(jax.random.PRNGKey(3), (int(t_final / 0.25) + 2,), minval=-1)

    def field(t, y, args):
        u = mrac.command(t, y["c"], y["x"], jnp.zeros(()))
        xi = d[jnp.clip((t / 0.25).astype(int), 0, d.shape[0] - 1)]
        x_dot = jnp.stack([y["x"][1], MU_ALPHA * y["x"][0] + MU_C * u[0] + xi])
        return {"x": x_dot, "c": mrac.derivative(t, y["c"], y["x"], jnp.zeros(()))}

    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field),
        diffrax.Heun(),
        0.0,
        t_final,
        dt,
        {"x": jnp.array([0.05, 0.0]), "c": mrac.init()},
        saveat=diffrax.SaveAt(t0=True, steps=True),
        stepsize_controller=diffrax.ConstantStepSize(),
        max_steps=int(round(t_final / dt)),
    )
    return np.asarray(sol.ys["c"]["gains"][:, :, 0])


def test_every_gain_stays_in_its_own_box_for_all_t_under_a_large_disturbance():
    """Each of the three gains has its own [min, max]; under a large bounded disturbance
    the quadratic law's gains leave the box while the projected ones never do."""
    ideal = np.array([(MU_ALPHA + 9.0) / MU_C, 4.8 / MU_C, 9.0 / MU_C])
    theta0 = jnp.asarray(ideal[:, None])
    lower = theta0 - jnp.array([[0.3], [0.2], [0.4]])
    upper = theta0 + jnp.array([[0.5], [0.25], [0.35]])
    gamma = jnp.array([400.0, 400.0, 400.0])
    with jax.enable_x64(True):
        quad = _run(QuadraticLaw(gamma), theta0)
        rect = _run(RectangularProjectionLaw(QuadraticLaw(gamma), lower, upper, 0.05), theta0)
    lo, hi = np.asarray(lower)[:, 0], np.asarray(upper)[:, 0]
    assert np.all(np.isfinite(rect))
    assert np.all(rect >= lo) and np.all(rect <= hi), (rect.min(0), rect.max(0))
    # The bounds are active (some gain reaches within delta of a bound) ...
    assert np.any(np.minimum(rect - lo, hi - rect).min(0) < 0.05)
    # ... and needed: the quadratic law leaves the box.
    assert np.any((quad < lo) | (quad > hi))


def test_bad_bounds_and_a_start_outside_the_box_are_refused():
    quad = QuadraticLaw(jnp.ones(2))
    ok_lower, ok_upper = jnp.zeros((2, 1)), jnp.ones((2, 1))
    with pytest.raises(ValueError, match=r"lower\[1, 0\] = 1 >= upper\[1, 0\] = 1"):
        RectangularProjectionLaw(quad, ok_lower.at[1, 0].set(1.0), ok_upper, 0.1)
    with pytest.raises(ValueError, match=r"lower\[0, 0\] = 2 >= upper\[0, 0\] = 1"):
        RectangularProjectionLaw(quad, ok_lower.at[0, 0].set(2.0), ok_upper, 0.1)
    with pytest.raises(ValueError, match="delta = 0.0: must be > 0"):
        RectangularProjectionLaw(quad, ok_lower, ok_upper, 0.0)
    with pytest.raises(ValueError, match="wider than 2 delta"):
        RectangularProjectionLaw(quad, ok_lower, ok_upper, 0.5)
    with pytest.raises(ValueError, match="must be finite"):
        RectangularProjectionLaw(quad, ok_lower.at[0, 0].set(-jnp.inf), ok_upper, 0.1)
    law = RectangularProjectionLaw(quad, ok_lower, ok_upper, 0.1)
    law.check_inside(jnp.full((2, 1), 0.5))
    with pytest.raises(ValueError, match=r"initial_gains\[1, 0\] = 1.5: outside .*\[0, 1\]"):
        law.check_inside(jnp.array([[0.5], [1.5]]))
