"""Frozen-gain twins of the landing autopilot (``[twins]`` of a landing config): the
section's rules, the twin's law, and a twin that keeps its adapted gains exactly at the
design point over a short landing flight."""

import tomllib

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc.adaptation import FrozenGains, RectangularProjectionLaw
from jaxfc.config import CONTROLLERS, ConfigError, build_landing, parse_landing_config
from jaxfc.sim import Status
from jaxfc.studies import LandingKind, run_cases

DEG = np.pi / 180.0


@pytest.fixture(scope="module")
def data(root):
    return tomllib.loads((root / "configs" / "landing" / "approach.toml").read_text())


@pytest.fixture(scope="module")
def cfg(data):
    return parse_landing_config(data, "approach.toml")


def _with_twins(data, twins):
    return {**data, "twins": twins}


def test_the_twin_section_validates(data, cfg):
    assert cfg.controller_names() == (*CONTROLLERS, *data["twins"])
    assert {t.twin_of for t in cfg.twins.values()} == set(CONTROLLERS)

    def refused(match, twins):
        with pytest.raises(ConfigError, match=match):
            parse_landing_config(_with_twins(data, twins), "approach.toml")

    refused(
        r"twins.pid_frozen.twin_of = 'pid': must name an update law of \[controllers\]",
        {"pid_frozen": {"twin_of": "pid"}},
    )
    refused(r"twins.barrier: the name of an update law", {"barrier": {"twin_of": "quadratic"}})
    refused(r"unknown key 'twins.q.gamma_lateral'", {"q": {"twin_of": "quadratic",
            "gamma_lateral": [1.0]}})  # fmt: skip
    refused(r"twins.q.twin_of", {"q": {}})
    with pytest.raises(ConfigError, match=r"controller = 'pid_frozen': must be one of \["):
        build_landing(cfg, "pid_frozen")
    # A study flies update laws only: the twins leave a landing study's base hash alone.
    bare = parse_landing_config(_with_twins(data, {}), "approach.toml")
    assert LandingKind().base_hash(bare) == LandingKind().base_hash(cfg)


@pytest.fixture(scope="module")
def loops(cfg):
    """The rectangular projection's loop on the nominal vehicle, and its twin's on the
    nominal vehicle and on case 2 (all with the gusts)."""
    return {
        "law": build_landing(cfg, "rectangular_projection", "nominal"),
        "twin": build_landing(cfg, "rectangular_projection_frozen", "nominal"),
        "twin_case2": build_landing(cfg, "rectangular_projection_frozen", "case2"),
    }


def test_a_twin_is_its_law_frozen_with_the_same_design(loops):
    twin, law = loops["twin"].autopilot, loops["law"].autopilot
    for name in ("longitudinal", "lateral"):
        t, a = getattr(twin, name), getattr(law, name)
        assert isinstance(t.law, FrozenGains) and isinstance(t.law.law, RectangularProjectionLaw)
        assert bool(eqx.tree_equal(t.law.law, a.law))
        assert bool(eqx.tree_equal(eqx.tree_at(lambda c: c.law, t, a.law), a))
    # Off the reference trajectory the law adapts; its twin does not move a gain.
    x_lon, x_lat = jnp.array([0.15, 0.02, 0.0]), jnp.array([0.2, 0.01, 0.05, -0.02, 0.0, 0.0])
    commands = jnp.array([0.12, 0.3])
    moved = {}
    for key, ap in (("twin", twin), ("law", law)):
        state = ap.init(x_lon, x_lat)
        state = eqx.tree_at(
            lambda s: (s["longitudinal"]["reference"], s["lateral"]["reference"]),
            state,
            (x_lon + 0.05, x_lat - 0.05),
        )
        d = ap.derivative(0.0, state, x_lon, x_lat, commands)
        moved[key] = [float(jnp.abs(d[n]["gains"]).max()) for n in ("longitudinal", "lateral")]
    assert moved["twin"] == [0.0, 0.0]
    assert min(moved["law"]) > 1e-4


@pytest.fixture(scope="module")
def twin_run(cfg, loops):
    """The projection's twin on the nominal vehicle with gusts and on case 2: 3 s from
    the drop, one batch."""
    flown = [loops["twin"], loops["twin_case2"]]
    return flown, run_cases(cfg, flown, 3.0)


def test_a_twin_keeps_its_gains_exactly_at_the_design_point_in_flight(twin_run):
    flown, result = twin_run
    assert np.all(np.asarray(result.status) == Status.OK)
    alpha_error = np.asarray(result.history["alpha_command"] - result.history["alpha"])
    assert np.abs(alpha_error).max() > 0.1 * DEG  # the tracking error an adaptive law feeds on
    for i, loop in enumerate(flown):
        for name in ("longitudinal", "lateral"):
            gains = np.asarray(result.history[f"gains_{name}"][i])
            design = np.asarray(getattr(loop.autopilot, name).initial_gains)
            assert gains.shape[0] == len(result.history["t"]) > 100
            assert np.array_equal(gains, np.broadcast_to(design, gains.shape))
