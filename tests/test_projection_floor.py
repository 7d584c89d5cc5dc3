"""The projection bound's smooth floor (``tunables.theta_max.floor_load``): the tuned
bound follows the matched gains, so their projection load never passes the floor's;
far above the floor the bound is the tunable's own value; the floor is smooth; and the
tuned config holds the bound that was flown."""

from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc.config import ConfigError, build_closed_loop, load_config
from jaxfc.tuning import (
    FLOOR_WIDTH,
    TUNABLES,
    Bounds,
    ParameterSpace,
    floor_projection_bound,
    projection_load,
    tuned_config,
)

RUNS = Path(__file__).resolve().parent.parent / "configs" / "runs"
LOAD = 0.95
THETA_MAX = TUNABLES["theta_max"]


def _is_float(x):
    return isinstance(x, jax.Array) and jnp.issubdtype(x.dtype, jnp.floating)


@pytest.fixture(scope="module")
def projected():
    """The rigid vehicle's adaptive PID with the ellipsoidal projection at theta_max = 30
    (load 0.69 at the design's omega_m = 3.5 rad/s; over 1 from 4.5 rad/s on)."""
    base = load_config(
        RUNS / "ch2_guidance.toml", ["controller.law=projection", "controller.theta_max=30.0"]
    )
    return base, build_closed_loop(base)


def _space(base, floor_load):
    names = ("omega", "theta_max")
    return ParameterSpace(
        names,
        (Bounds(1.0, 10.0), Bounds(5.0, 200.0)),
        base.controller.design_time_s,
        floor_load=floor_load,
    )


@pytest.mark.parametrize("omega", [2.0, 3.5, 4.5, 7.0])
@pytest.mark.parametrize("theta_max", [10.0, 30.0, 120.0])
def test_the_load_never_passes_the_floor_and_a_bound_far_above_it_is_kept(
    projected, omega, theta_max
):
    base, loop = projected
    free, floored = _space(base, None), _space(base, LOAD)
    z = free.from_values({"omega": omega, "theta_max": [theta_max]})
    raw_load = float(projection_load(free.apply(loop, z)))
    lp = floored.apply(loop, z)
    load = float(projection_load(lp))
    assert load <= LOAD * (1 + 1e-6)
    bound = float(floored.get(lp, "theta_max")[0])
    assert bound >= theta_max * (1 - 1e-6)
    need = theta_max * raw_load / LOAD  # the floor: the bound at which the load is LOAD
    if theta_max > 1.2 * need:  # 20 widths above the floor: untouched
        assert bound == pytest.approx(theta_max, rel=1e-6)
        assert load == pytest.approx(raw_load, rel=1e-6)
    if theta_max < 0.8 * need:  # far below: on the floor
        assert load == pytest.approx(LOAD, rel=1e-5)


def test_the_floor_is_the_softplus_of_its_width_and_its_derivative_is_the_sigmoid(projected):
    """At the floor's own value the bound is ``f (1 + w ln 2)``; the bound's derivative in
    the tunable bound is ``sigmoid((theta - f) / w)``, checked against a central
    difference in float64."""
    _, loop = projected
    with jax.enable_x64(True):
        loop64 = jax.tree_util.tree_map(
            lambda x: x.astype(jnp.float64) if _is_float(x) else x, loop
        )
        need = float(30.0 * projection_load(loop64) / LOAD)

        def bound(theta):
            lp = eqx.tree_at(THETA_MAX.get, loop64, theta)
            return THETA_MAX.get(floor_projection_bound(lp, LOAD))[0]

        at_floor = float(bound(jnp.array([need])))
        assert at_floor == pytest.approx(need * (1 + FLOOR_WIDTH * np.log(2.0)), rel=1e-9)
        for theta in (0.97 * need, need, 1.02 * need):
            g = float(jax.grad(lambda t: bound(jnp.array([t])))(theta))
            h = 1e-6 * need
            fd = float((bound(jnp.array([theta + h])) - bound(jnp.array([theta - h]))) / (2 * h))
            expected = 1.0 / (1.0 + np.exp(-(theta - need) / (FLOOR_WIDTH * need)))
            assert g == pytest.approx(expected, rel=1e-6)
            assert g == pytest.approx(fd, rel=1e-5)


def test_the_tuned_config_holds_the_flown_bound_and_builds_the_same_loop(projected):
    """At omega_m = 6 rad/s with theta_max = 30 the matched gains' load is 1.8: without
    the floor the tuned config is refused, with it the config carries the floored bound
    (about 57, where the load is 0.95) and builds the loop the tuner flew."""
    base, loop = projected
    free, floored = _space(base, None), _space(base, LOAD)
    z = free.from_values({"omega": 6.0, "theta_max": [30.0]})
    with pytest.raises(ConfigError, match="outside the projection's inner set"):
        build_closed_loop(tuned_config(base, free, z, "free"))
    flown = floored.apply(loop, z)
    values = floored.config_values(z, loop)
    assert values["omega_rad_s"] == pytest.approx(6.0, rel=1e-6)
    raw_load = float(projection_load(free.apply(loop, z)))
    assert raw_load > 1.5
    assert values["theta_max"] == pytest.approx(30.0 * raw_load / LOAD, rel=1e-5)
    for given in (None, loop):  # the pitch kind builds the base loop when it is not given
        cfg = tuned_config(base, floored, z, "floored", loop=given)
        assert cfg.controller.theta_max == pytest.approx(values["theta_max"], rel=1e-6)
        built = build_closed_loop(cfg)
        np.testing.assert_allclose(THETA_MAX.get(built), THETA_MAX.get(flown), rtol=1e-6)
        np.testing.assert_allclose(
            built.controller.initial_gains, flown.controller.initial_gains, rtol=1e-5
        )


def test_a_floored_space_needs_the_loop_for_its_config_values_and_theta_max(projected):
    base, loop = projected
    floored = _space(base, LOAD)
    with pytest.raises(ValueError, match="pass the base loop"):
        floored.config_values(floored.initial(loop))
    with pytest.raises(ValueError, match="floor_load floors the pitch loop's theta_max"):
        ParameterSpace(("omega",), (Bounds(),), floor_load=LOAD)
    with pytest.raises(ValueError, match=r"floor_load = 1\.2: must lie in \(0, 1\)"):
        ParameterSpace(("theta_max",), (Bounds(),), floor_load=1.2)
