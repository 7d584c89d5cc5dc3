"""Positive mu-modification in the pitch loop (eq. 3.59-3.73): the controller's actuator
model never leaves its safe set, the real actuator is kept under the safe rate, tracking
is kept, and bad settings are refused before anything is built."""

import numpy as np
import pytest

from jaxfc.analysis import batched_loop_matrices, classical_margins, loop_response
from jaxfc.config import ConfigError, build_closed_loop, load_config
from jaxfc.sim import Status
from jaxfc.studies import simulate_config

SAFE_POSITION_DEG, SAFE_RATE_DEG_S = 8.0, 3.0
# The rigid vehicle through the pitch-over of the typical guidance command, without noise:
# unmodified, the engine slews at about 3.8 deg/s.
RIGID = [
    "vehicle.plant=rigid",
    "filter.kind=none",
    "run.t_final_s=12",
    "sensors.rate_noise_deg_s=0",
]
MOD = [
    f"controller.saturation_avoidance.position_limit_deg={SAFE_POSITION_DEG}",
    f"controller.saturation_avoidance.rate_limit_deg_s={SAFE_RATE_DEG_S}",
    "controller.saturation_avoidance.epsilon=2.0",
    "controller.saturation_avoidance.model_frequency_rad_s=200",
]


def _config(root, *overrides):
    return load_config(root / "configs" / "runs" / "ch3_design.toml", list(overrides))


@pytest.fixture(scope="module")
def runs(root):
    out = {}
    for name, extra in (("plain", []), ("modified", MOD)):
        _, result = simulate_config(_config(root, *RIGID, *extra))
        out[name] = (
            {k: float(v) for k, v in result.metrics.items()},
            {k: np.asarray(v) for k, v in result.history.items()},
            int(result.status),
        )
    return out


def test_the_actuator_model_never_leaves_its_safe_set(runs):
    _, h, status = runs["modified"]
    assert status == Status.OK
    p, r = np.radians(SAFE_POSITION_DEG), np.radians(SAFE_RATE_DEG_S)
    f = (h["safe_deflection"] / p) ** 2 + (h["safe_deflection_rate"] / r) ** 2
    assert f.max() <= 1.0 + 1e-4
    assert f.max() > 0.9  # the pitch-over does drive the model onto its boundary


def test_the_real_actuator_is_kept_under_the_safe_rate_and_tracking_is_kept(runs):
    plain, _, plain_status = runs["plain"]
    mod, h, _ = runs["modified"]
    assert plain_status == Status.OK
    assert np.degrees(plain["peak_deflection_rate"]) > 1.2 * SAFE_RATE_DEG_S
    assert np.degrees(mod["peak_deflection_rate"]) < SAFE_RATE_DEG_S
    assert mod["iae"] < 1.2 * plain["iae"]
    # The command sent is the convex blend (3.67): between u_lin and the safe model output.
    lo = np.minimum(h["linear_command"], h["safe_deflection"])
    hi = np.maximum(h["linear_command"], h["safe_deflection"])
    cmd = h["deflection_command"]
    assert np.all((cmd >= lo - 1e-7) & (cmd <= hi + 1e-7))


def test_the_deficiency_gain_starts_at_the_nominal_control_effectiveness(root, runs):
    loop = build_closed_loop(_config(root, *RIGID, *MOD))
    mu_c = float(loop.plant.vehicle.coefficients(0.0).mu_c)
    _, h, _ = runs["modified"]
    assert h["deficiency_gain"][0] == pytest.approx(mu_c, rel=1e-6)


def test_a_fast_actuator_model_keeps_the_stated_margins(root):
    """The blend puts the model's lag in series with the actuator's: at the actuator's own
    bandwidth the phase margin is lost, at four times it the margins hold."""
    limits = [
        "controller.saturation_avoidance.position_limit_deg=6",
        "controller.saturation_avoidance.rate_limit_deg_s=8",
    ]
    loops = [
        build_closed_loop(
            _config(root, *limits, f"controller.saturation_avoidance.model_frequency_rad_s={w}")
        )
        for w in (50.0, 200.0)
    ]
    ((a, b, c),) = batched_loop_matrices(loops, [50.0])
    w = np.logspace(-2, 2.5, 3000)
    slow, fast = (classical_margins(w, loop_response(a[i], b[i], c[i], w)) for i in (0, 1))
    assert slow.phase_margin_deg < 20.0
    assert fast.phase_margin_deg >= 30.0 and fast.upper_gain_margin_db >= 6.0


@pytest.mark.parametrize(
    "overrides, match",
    [
        (
            [
                "controller.saturation_avoidance.position_limit_deg=9",
                "controller.saturation_avoidance.rate_limit_deg_s=8",
            ],
            r"controller.saturation_avoidance.position_limit_deg = 9.0: the safe limit must not exceed.*actuator.position_limit_deg = 8.0",
        ),
        (
            [
                "controller.saturation_avoidance.position_limit_deg=6",
                "controller.saturation_avoidance.rate_limit_deg_s=3",
            ],
            r"controller.saturation_avoidance.epsilon = 0.5: the projected actuator model is too stiff.*use epsilon >= 2",
        ),
        (
            [
                "controller.saturation_avoidance.position_limit_deg=6",
                "controller.saturation_avoidance.rate_limit_deg_s=8",
                "controller.saturation_avoidance.mu=-1",
            ],
            r"controller.saturation_avoidance.mu = -1",
        ),
        (
            [
                "controller.saturation_avoidance.position_limit_deg=6",
                "controller.saturation_avoidance.rate_limit_deg_s=8",
                "controller.saturation_avoidance.projection_weight=[1.0]",
            ],
            r"projection_weight = \[1.0\]: needs 2",
        ),
        (
            [
                "controller.saturation_avoidance.position_limit_deg=6",
                "controller.saturation_avoidance.rate_limit_deg_s=8",
                "controller.saturation_avoidance.model_frequency_rad_s=500",
            ],
            r"model_frequency_rad_s = 500.0: too fast for run.dt_s",
        ),
        (
            ["controller.saturation_avoidance.mu=3"],
            r"controller.saturation_avoidance.position_limit_deg is required",
        ),
    ],
)
def test_bad_saturation_avoidance_settings_are_refused(root, overrides, match):
    with pytest.raises(ConfigError, match=match):
        _config(root, *overrides)
