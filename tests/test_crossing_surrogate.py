"""The 'crossing' time-on-limit surrogate (objective.surrogate = "crossing"): the limit
indicator averaged over one integration step along its argument's own rate. Its
trapezoidal integral is the time past a crossing wherever the crossing falls between the
nodes, its derivative the crossing time's; on a flight it counts the exact time on the
limit to within a step per crossing, where the logistic band also counts the time near
it; and its gradient is the derivative of the objective where the band's, unresolved by
the step, is not."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc.config import build_closed_loop, load_config
from jaxfc.studies import apply_quantities
from jaxfc.tuning import (
    Objective,
    SurrogateLoop,
    crossing_fraction,
    dispersed_cases,
    gradient_check,
)

ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent
RUN = ROOT / "configs" / "runs" / "ch2_guidance.toml"
H = 0.02  # the toys' step


def _trapezoid(values, h=H):
    return jnp.sum((values[1:] + values[:-1]) / 2.0) * h


@pytest.mark.parametrize("slope", [0.3, 5.0, -2.0, 400.0])
def test_a_ramp_through_the_limit_integrates_to_the_time_past_its_crossing(slope):
    """g(t) = slope (t - t_c) on a grid of spacing h: the trapezoidal integral of the
    fraction is the time with g >= 0, exactly, wherever t_c falls between the nodes, and
    its derivative in t_c is -1 (+1 for a falling ramp) at every t_c."""
    t = jnp.arange(51) * H  # 0 .. 1 s

    def on_time(tc):
        g = slope * (t - tc)
        return _trapezoid(crossing_fraction(g, jnp.full_like(t, slope), H))

    for tc in np.linspace(0.3, 0.7, 23):
        exact = 1.0 - tc if slope > 0 else tc
        assert float(on_time(tc)) == pytest.approx(exact, abs=1e-5)
        assert float(jax.grad(on_time)(jnp.float32(tc))) == pytest.approx(-np.sign(slope), abs=1e-4)


def test_the_fraction_is_the_indicator_away_from_a_crossing_and_finite_on_a_plateau():
    g = jnp.array([0.5, -0.5, 1e-3, -1e-3, 0.0, 0.01])
    rate = jnp.array([1.0, 1.0, 0.0, 0.0, 0.0, 1.0])  # a held signal has no rate
    frac = crossing_fraction(g, rate, 0.1)
    np.testing.assert_array_equal(np.asarray(frac)[:5], [1.0, 0.0, 1.0, 0.0, 1.0])
    assert float(frac[5]) == pytest.approx(0.6)  # 0.5 + 0.01 / (1 x 0.1)
    grads = jax.grad(lambda g: jnp.sum(crossing_fraction(g, rate, 0.1)))(g)
    assert np.all(np.isfinite(np.asarray(grads)))
    np.testing.assert_allclose(np.asarray(grads), [0, 0, 0, 0, 0, 10.0])


def _limit_time(surrogate, band=0.005):
    """A toy of the rate-limit surrogate: eight ramps ``p t + phase`` crossing a limit at 1
    within a flight of 50 trapezoidal steps, counted by the logistic band (the time within
    ``band`` of the limit) or the crossing surrogate, plus a bowl."""
    t = jnp.linspace(0.0, 1.0, 51)
    phase = jnp.asarray(np.random.default_rng(1).uniform(0.0, 0.5, 8))

    def f(z):
        p = z["p"]
        x = p[0] * t[None, :] + phase[:, None]
        if surrogate == "band":
            s = jax.nn.sigmoid((x - 1.0 + band) / (band / 4))
        else:
            s = crossing_fraction(x - 1.0, jnp.broadcast_to(p[0], x.shape), H)
        near = jnp.mean(jax.vmap(_trapezoid)(s))
        return near + 0.3 * (p[0] - 1.2) ** 2 + 0.1 * p[1] ** 2

    @jax.jit
    def vg(z):
        v, g = jax.value_and_grad(f)(z)
        return (v, {}), g

    return vg, jax.jit(f)


def test_gradient_check_flags_a_surrogate_band_the_step_does_not_resolve():
    """A signal crossing the band within a fraction of a step (band 0.5 %: the surrogate's
    argument moves by 20 a step) is counted by the step's sample points alone: the
    derivative is a few spikes and disagrees with the differences by 10-70 % of |g|. With
    the band resolved (20 %: half a unit a step) they agree to 0.1 %."""
    points = [{"p": jnp.array([p, 0.3])} for p in (1.0, 1.1, 1.3, 1.45)]
    narrow = [gradient_check(*_limit_time("band", 0.005), z)["worst_error"] for z in points]
    wide = [gradient_check(*_limit_time("band", 0.2), z)["worst_error"] for z in points]
    assert min(narrow) > 0.1
    assert max(wide) < 0.01


def test_the_crossing_surrogates_gradient_is_its_derivative_where_a_narrow_band_fails():
    """Ramps crossing the limit within a fraction of a step: the 0.5 % band's gradient
    disagrees with its central differences by more than 10 % of |g|, the crossing
    surrogate's agrees to 1 %, and its value is the exact time past the limit."""
    points = [{"p": jnp.array([p, 0.3])} for p in (1.0, 1.1, 1.3, 1.45)]
    band = [gradient_check(*_limit_time("band"), z)["worst_error"] for z in points]
    crossing = [gradient_check(*_limit_time("crossing"), z)["worst_error"] for z in points]
    assert min(band) > 0.1
    assert max(crossing) < 0.01
    phase = np.random.default_rng(1).uniform(0.0, 0.5, 8)
    for z in points:
        p = float(z["p"][0])
        past = np.clip(1.0 - (1.0 - phase) / p, 0.0, 1.0).mean()  # time with p t + phase >= 1
        bowl = 0.3 * (p - 1.2) ** 2 + 0.1 * 0.3**2
        assert float(_limit_time("crossing")[1](z)) == pytest.approx(past + bowl, abs=1e-5)


def _flight(surrogate):
    # A 3 deg/s rate limit: the engine rides it for about a sixth of the flight.
    cfg = load_config(RUN, ["run.t_final_s=3", "actuator.rate_limit_deg_s=3"])
    loop = build_closed_loop(cfg)
    batch = dispersed_cases(None, 0, 2)
    result = Objective({"iae": 1.0}, surrogate=surrogate).simulate(
        loop,
        lambda lp, v: apply_quantities(batch.names, lp, v),
        batch.values,
        batch.keys,
        cfg.run.t_final_s,
        cfg.run.dt_s,
        cfg.run.solver,
        integrals=("smooth_time_on_position_limit", "smooth_time_on_rate_limit"),
    )
    return result


def test_on_a_flight_it_counts_the_time_on_the_rate_limit_and_the_band_the_time_near_it():
    crossing, band = _flight("crossing"), _flight("band")
    exact = np.asarray(crossing.metrics["time_on_rate_limit"])
    assert exact.min() > 0.3
    np.testing.assert_array_equal(np.asarray(crossing.metrics["iae"]), band.metrics["iae"])
    smooth = np.asarray(crossing.final_state["tuning"][:, 1])
    near = np.asarray(band.final_state["tuning"][:, 1])
    # Within 5 % of the exact time (an exit, where the rate leaves the limit from rest,
    # is counted up to half a step late); the band counts the time within 5 % below the
    # limit too, several times further off.
    np.testing.assert_array_less(np.abs(smooth - exact), 0.05 * exact)
    np.testing.assert_array_less(3.0 * np.abs(smooth - exact), near - exact)
    # Neither flight reaches the position limit: the crossing counts nothing there.
    assert np.all(np.asarray(crossing.metrics["time_on_position_limit"]) == 0.0)
    np.testing.assert_array_equal(np.asarray(crossing.final_state["tuning"][:, 0]), 0.0)


def test_the_crossing_surrogate_needs_the_step_and_a_known_name():
    with pytest.raises(ValueError, match=r"step = None: the 'crossing' surrogate needs"):
        SurrogateLoop(None, surrogate="crossing")
    with pytest.raises(ValueError, match=r"surrogate 'sigmoid' unknown; use 'band' or 'crossing'"):
        SurrogateLoop(None, surrogate="sigmoid", step=0.002)
    with pytest.raises(ValueError, match=r"objective surrogate 'x' unknown"):
        Objective({"iae": 1.0}, surrogate="x")
