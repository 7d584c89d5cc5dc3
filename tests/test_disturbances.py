"""Synthetic wind: shear ramps and the (1 - cos) gust, placed in time or altitude."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc.config import ConfigError, SyntheticWindSection, build_wind


def test_shears_and_gust_have_the_specified_shape(vehicle):
    sec = SyntheticWindSection(
        kind="synthetic",
        shear_start_s=[30.0],
        shear_end_s=[40.0],
        shear_delta_m_s=[20.0],
        gust_start_s=50.0,
        gust_length_m=2000.0,
        gust_amplitude_m_s=10.0,
    )
    wind = build_wind(sec, vehicle)
    duration = 2000.0 / float(vehicle.velocity(50.0))
    speed = jax.vmap(wind.speed)
    np.testing.assert_allclose(
        speed(jnp.array([0.0, 30.0, 35.0, 40.0, 49.0])), [0, 0, 10, 20, 20], atol=1e-4
    )
    # The gust peaks at its middle with the full amplitude and is gone at its end.
    np.testing.assert_allclose(wind.speed(50.0 + duration / 2), 30.0, rtol=1e-5)
    np.testing.assert_allclose(wind.speed(50.0 + duration), 20.0, atol=1e-4)


def test_altitude_placement_maps_through_the_nominal_trajectory(vehicle):
    h = float(vehicle.altitude(45.0))
    sec = SyntheticWindSection(
        kind="synthetic",
        placement="altitude",
        shear_start_s=[h],
        shear_end_s=[float(vehicle.altitude(50.0))],
        shear_delta_m_s=[10.0],
        gust_start_s=h,
        gust_length_m=1000.0,
        gust_amplitude_m_s=0.0,
    )
    wind = build_wind(sec, vehicle)
    assert float(wind.shear_start[0]) == pytest.approx(45.0, abs=1e-3)
    assert float(wind.shear_end[0]) == pytest.approx(50.0, abs=1e-3)
    assert float(wind.gust_start) == pytest.approx(45.0, abs=1e-3)
    bad = sec.model_copy(update={"gust_start_s": 1e6})
    with pytest.raises(ConfigError, match=r"wind.gust_start_s\[0\] = 1000000.0 m: outside"):
        build_wind(bad, vehicle)


def test_shear_tables_must_agree():
    with pytest.raises(ValueError, match="same length"):
        SyntheticWindSection(
            kind="synthetic", shear_start_s=[1.0, 2.0], shear_end_s=[3.0], shear_delta_m_s=[1.0]
        )
    with pytest.raises(ValueError, match="must be after"):
        SyntheticWindSection(
            kind="synthetic", shear_start_s=[5.0], shear_end_s=[3.0], shear_delta_m_s=[1.0]
        )
