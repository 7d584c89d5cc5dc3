"""The smooth CVaR (``objective.cvar_width``): bounded by the exact CVaR and its stated
excess, tending to it with the width, its gradient the sigmoid weights that sum to one
(against central differences in float64), smooth across a swap of two cases at the
tail's edge where the exact CVaR's slope jumps; used by the smooth objective only."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

from jaxfc.tuning import Objective, aggregate, smooth_cvar


def _values(seed, n=32):
    return jnp.asarray(np.random.default_rng(seed).gamma(4.0, 0.8, n))


@pytest.mark.parametrize("alpha", [0.75, 0.9, 0.95])
@pytest.mark.parametrize("width", [0.003, 0.03, 0.3])
def test_the_smooth_cvar_lies_between_the_exact_one_and_its_bound(alpha, width):
    values = _values(1)
    n, tail = values.shape[0], (1 - alpha) * values.shape[0]
    exact = float(aggregate(values, "cvar", alpha=alpha))
    smooth = float(smooth_cvar(values, alpha, width))
    assert exact - 1e-5 <= smooth <= exact + width * n * np.log(2.0) / tail + 1e-5


def test_the_smooth_cvar_tends_to_the_exact_one():
    values = _values(2)
    exact = float(aggregate(values, "cvar", alpha=0.9))
    gaps = [float(smooth_cvar(values, 0.9, w)) - exact for w in (0.1, 0.01, 0.001)]
    assert gaps[0] > gaps[1] > gaps[2] >= -1e-5
    assert gaps[2] < 2e-3


def test_its_gradient_is_the_sigmoid_weights_and_its_central_difference():
    with jax.enable_x64(True):
        values = jnp.asarray(np.asarray(_values(3)), jnp.float64)
        alpha, width = 0.9, 0.05
        g = np.asarray(jax.grad(smooth_cvar)(values, alpha, width))
        assert g.sum() == pytest.approx(1.0, abs=1e-9)
        assert np.all(g >= 0)
        # The weights are the sigmoids at the threshold t* where they sum to one.
        x, tail = np.asarray(values), (1 - alpha) * values.shape[0]

        def weights(t):
            return 1.0 / (1.0 + np.exp(-(x - t) / width)) / tail

        t = brentq(lambda t: weights(t).sum() - 1.0, x.min() - 1.0, x.max() + 1.0, xtol=1e-14)
        np.testing.assert_allclose(g, weights(t), atol=1e-9)
        h = 1e-6
        for i in np.argsort(np.asarray(values))[-6:]:  # the tail and the cases at its edge
            e = jnp.zeros_like(values).at[i].set(h)
            fd = (smooth_cvar(values + e, alpha, width) - smooth_cvar(values - e, alpha, width)) / (
                2 * h
            )
            assert g[i] == pytest.approx(float(fd), rel=1e-6, abs=1e-9)


def test_it_is_smooth_where_two_cases_swap_at_the_tails_edge():
    """Ten cases, a tail of 1.5: case 0 moves through case 1's value at the edge of the
    tail. The exact CVaR's slope in it jumps by 1/3 there; the smooth one's changes by
    no more than its curvature bound 1 / (4 width m) times the distance."""
    base = jnp.array([2.0, 2.0, 5.0, 1.0, 0.5, 0.2, 0.1, 0.3, 0.4, 0.6])
    alpha, width, h = 0.85, 0.05, 0.02

    def slope(f, s):
        return float(jax.grad(lambda s: f(base.at[0].add(s)))(s))

    def exact(v):
        return aggregate(v, "cvar", alpha=alpha)

    def smooth(v):
        return smooth_cvar(v, alpha, width)

    jump = slope(exact, h) - slope(exact, -h)
    assert jump == pytest.approx(1.0 / 3.0, rel=1e-4)
    tail = (1 - alpha) * base.shape[0]
    change = abs(slope(smooth, h / 10) - slope(smooth, -h / 10))
    assert change <= (2 * h / 10) / (4 * width * tail) + 1e-6


def test_the_objective_smooths_only_its_smooth_aggregate_and_refuses_a_misplaced_width():
    values = _values(4)
    obj = Objective({"iae": 1.0}, "cvar", alpha=0.9, cvar_width=0.05)
    assert float(obj.aggregate(values, smooth=False)) == float(aggregate(values, "cvar", alpha=0.9))
    assert float(obj.aggregate(values, smooth=True)) == float(smooth_cvar(values, 0.9, 0.05))
    with pytest.raises(ValueError, match=r"cvar_width = 0\.05: .*aggregation is 'mean'"):
        Objective({"iae": 1.0}, "mean", cvar_width=0.05)
    with pytest.raises(ValueError, match=r"cvar_width = -1\.0: a positive width"):
        Objective({"iae": 1.0}, "cvar", cvar_width=-1.0)
