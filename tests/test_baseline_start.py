"""The tabulated baseline as the adaptive autopilots' starting design, from a config: an
adaptive PD whose initial gains are the table's, adaptive augmenting control whose
baseline is the table (with adaptation off it flies as the table alone), its reference
model's poles, and the refused configs."""

import numpy as np
import pytest

from jaxfc.config import ConfigError, build_closed_loop, load_config
from jaxfc.controllers import (
    AdaptiveAugmentingControl,
    TabulatedAutopilot,
    TabulatedLoopReference,
    tabulate_gain_schedule,
)
from jaxfc.studies import simulate_config
from jaxfc.studies._comparisons import with_controller

HORIZON = 2.0
PD = {"kind": "gain_scheduled_pd", "omega_rad_s": 3.5, "zeta": 0.7, "design_interval_s": 1.0}


def _base(root):
    run = root / "configs/runs/ch2_guidance.toml"
    return load_config(run, [f"run.t_final_s={HORIZON}", "run.save_history=false"])


@pytest.fixture(scope="module")
def table(root):
    """The gain-scheduled PD's gains every 0.1 s as a tabulated_gains section."""
    pd = build_closed_loop(with_controller(_base(root), PD)).controller
    times = np.round(np.arange(0.0, HORIZON + 1.0 + 1e-9, 0.1), 10)
    g = np.asarray(tabulate_gain_schedule(pd, times).values)
    return {
        "kind": "tabulated_gains",
        "time_s": times.tolist(),
        "k_theta": g[:, 0].tolist(),
        "k_theta_dot_s": g[:, 1].tolist(),
    }


def _aac(table, **extra):
    return {"kind": "aac", "baseline": "tabulated_gains", "tabulated_baseline": table, **extra}


# A filter chain, a delay and drift terms on the table: AAC flies all of them.
FULL = {
    "filters": [{"kind": "lead_lag", "zero_rad_s": 20.0, "pole_rad_s": 40.0}],
    "delay_s": 0.02,
}


def _full(table):
    n = len(table["time_s"])
    return {**table, **FULL, "k_z_deg_m": [0.001] * n, "k_z_dot_deg_s_m": [0.01] * n}


def test_an_adaptive_pd_config_starts_from_the_tabulated_baseline(root, table):
    """``start_from_baseline``: the initial gains are the table's at the design time,
    ``Theta = [K_theta, K_theta_dot, K_theta]``, not the matched ones."""
    for t0 in (0.0, 1.0):
        section = {"kind": "adaptive_pd", "design_time_s": t0, "start_from_baseline": table}
        pd = build_closed_loop(with_controller(_base(root), section)).controller
        matched = build_closed_loop(
            with_controller(_base(root), {"kind": "adaptive_pd", "design_time_s": t0})
        ).controller
        k = np.interp(t0, table["time_s"], table["k_theta"])
        kd = np.interp(t0, table["time_s"], table["k_theta_dot_s"])
        theta = np.asarray(pd.init()["gains"])[:, 0]
        np.testing.assert_allclose(theta, [k, kd, k], rtol=1e-6)
        np.testing.assert_allclose(np.asarray(pd.initial_gains)[:, 0], theta, rtol=0)
        # The feedback gains of the same poles are the matched ones; the command gain
        # is not (it exceeds omega^2 / mu_c by mu_alpha / mu_c).
        m = np.asarray(matched.initial_gains)[:, 0]
        np.testing.assert_allclose(theta[:2], m[:2], rtol=1e-4)
        assert theta[2] != pytest.approx(m[2], rel=1e-6)


def test_aac_with_adaptation_off_flies_as_its_tabulated_baseline_alone(root, table):
    """a = beta = 0: k_T stays 1 and AAC's command is the table's (its filter chain,
    delay and drift terms included), so the flight is the table's, bit for bit."""
    full = _full(table)
    off = {"adaptation_gain_per_deg2_s": 0.0, "damper_gain_per_deg2_s": 0.0}
    base = _base(root)
    tab_loop, tab = simulate_config(with_controller(base, full))
    aac_loop, aac = simulate_config(with_controller(base, _aac(full, **off)))
    assert isinstance(tab_loop.controller, TabulatedAutopilot)
    assert isinstance(aac_loop.controller, AdaptiveAugmentingControl)
    assert isinstance(aac_loop.controller.baseline, TabulatedAutopilot)
    assert aac_loop.controller.navigated and tab_loop.controller.navigated
    assert int(tab.status) == int(aac.status) == 0
    assert float(tab.metrics["iae"]) > 0.0
    for k, v in tab.metrics.items():
        assert np.asarray(aac.metrics[k]).tobytes() == np.asarray(v).tobytes(), k


def test_the_tabulated_baseline_loop_reference_has_the_design_poles(root, table):
    """The reference model of AAC on the PD's gains as a table is the nominal loop of
    those gains: at a frozen time its poles are the PD design's (omega 3.5, zeta 0.7)."""
    aac = build_closed_loop(with_controller(_base(root), _aac(table))).controller
    assert isinstance(aac.reference, TabulatedLoopReference)
    a_m, b_m = aac.reference.matrices(1.0)
    poles = np.sort_complex(np.linalg.eigvals(np.asarray(a_m, float)))
    want = np.sort_complex(np.roots([1.0, 2 * 0.7 * 3.5, 3.5**2]))
    np.testing.assert_allclose(poles, want, atol=2e-3)
    assert float(b_m[1]) == pytest.approx(-float(a_m[1, 0]) + float(aac.reference.mu_alpha(1.0)))


@pytest.mark.parametrize(
    "section, match",
    [
        (
            lambda t: {"kind": "aac", "baseline": "tabulated_gains"},
            r"controller.baseline = 'tabulated_gains' with controller.tabulated_baseline not "
            r"given: AAC flies the tabulated baseline",
        ),
        (
            lambda t: {"kind": "aac", "tabulated_baseline": t},
            r"controller.baseline = 'gain_scheduled_pid' with controller.tabulated_baseline "
            r"given",
        ),
        (
            lambda t: _aac({**t, "time_s": [0.0, 1.0], "k_theta": [1, 1], "k_theta_dot_s": [1, 1]}),
            r"controller.tabulated_baseline.time_s = 0..1 s: the gain table must cover",
        ),
        (
            lambda t: _aac(t, reference_model="design_poles"),
            r"controller.reference_model = 'design_poles' with controller.baseline = "
            r"'tabulated_gains'",
        ),
        (
            lambda t: {"kind": "adaptive_pid", "start_from_baseline": t},
            r"controller.start_from_baseline with controller.kind = 'adaptive_pid': the "
            r"tabulated baseline has no integral gain",
        ),
        (
            lambda t: {"kind": "adaptive_pd", "start_from_baseline": {**t, **FULL}},
            r"controller.start_from_baseline.filters = .*: the adaptive PD's law "
            r"\[-theta, -rate, u_c\] holds the baseline's attitude and rate gains only",
        ),
        (
            lambda t: {"kind": "adaptive_pd", "start_from_baseline": {**t, "delay_s": 0.02}},
            r"controller.start_from_baseline.delay_s = 0.02",
        ),
        (
            lambda t: {"kind": "adaptive_pd", "start_from_baseline": {**t, "k_theta": [1.0]}},
            r"controller.start_from_baseline.k_theta = \[1.0\]: has 1 values",
        ),
        (
            lambda t: {"kind": "adaptive_pd", "start_from_baseline": {**t, "gain": 1.0}},
            r"start_from_baseline.gain",
        ),
    ],
)
def test_bad_baseline_configs_are_refused(root, table, section, match):
    with pytest.raises(ConfigError, match=match):
        with_controller(_base(root), section(table))
