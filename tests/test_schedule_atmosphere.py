import jax
import jax.numpy as jnp
import numpy as np
import pytest
from ambiance import Atmosphere

from jaxfc import Schedule, StandardAtmosphere
from jaxfc.sim import check_table


def test_schedule_interpolates_and_clamps():
    s = Schedule(jnp.array([0.0, 10.0, 20.0]), jnp.array([1.0, 3.0, -1.0]))
    assert float(s(5.0)) == pytest.approx(2.0)
    assert float(s(15.0)) == pytest.approx(1.0)
    assert float(s(-5.0)) == pytest.approx(1.0)
    assert float(s(50.0)) == pytest.approx(-1.0)


def test_schedule_gradient_reaches_table_values():
    s = Schedule(jnp.array([0.0, 10.0]), jnp.array([1.0, 3.0]))
    g = jax.grad(lambda sch: sch(2.5))(s)
    np.testing.assert_allclose(np.asarray(g.values), [0.75, 0.25])


@pytest.mark.parametrize(
    "knots, match",
    [
        ([0.0, 1.0, 1.0], "strictly increasing"),
        ([0.0, 2.0, 1.0], "strictly increasing"),
        ([0.0, float("nan"), 2.0], "finite"),
        ([0.0], "at least 2"),
    ],
)
def test_check_table_rejects_bad_knots(knots, match):
    with pytest.raises(ValueError, match=match):
        check_table("propulsion.time_s", knots)


def test_check_table_rejects_nan_values_and_length_mismatch():
    with pytest.raises(ValueError, match="not finite"):
        check_table("x", [0.0, 1.0], [1.0, float("nan")])
    with pytest.raises(ValueError, match="must match"):
        check_table("x", [0.0, 1.0], [1.0, 2.0, 3.0])


def test_atmosphere_matches_ambiance_between_grid_points():
    atm = StandardAtmosphere.icao()
    h = np.array([0.0, 1234.5, 11_050.0, 20_000.3, 47_777.0])
    ref = Atmosphere(h)
    np.testing.assert_allclose(np.asarray(jax.vmap(atm.density)(h)), ref.density, rtol=2e-4)
    np.testing.assert_allclose(
        np.asarray(jax.vmap(atm.sound_speed)(h)), ref.speed_of_sound, rtol=1e-4
    )
