"""The robust update laws flying the flexible launch vehicle, selected from a config."""

import numpy as np
import pytest

from jaxfc.config import ConfigError, load_config
from jaxfc.studies import simulate_config

ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent
BASE = ROOT / "configs" / "runs" / "flexible_wind_guidance.toml"
# Deliberately aggressive adaptation on the flexible vehicle, so the quadratic law drifts.
HOT = ["run.t_final_s=30.0", "controller.gamma=[1e5, 1e5, 1e5, 1e5]"]


def _gain_norms(overrides):
    loop, r = simulate_config(load_config(BASE, HOT + overrides))
    g = np.stack([r.history[f"gain_{i}"] for i in range(4)], axis=1)
    return np.linalg.norm(g, axis=1), float(np.linalg.norm(loop.controller.initial_gains))


def test_projection_keeps_the_gains_in_their_bound_where_the_quadratic_law_drifts():
    quad, start = _gain_norms([])
    proj, _ = _gain_norms(["controller.law=projection", "controller.theta_max=21.0"])
    assert quad.max() > 2 * 21.0  # the quadratic law leaves any such bound
    assert proj.max() <= 21.0 * (1 + 1e-5)  # projection never does
    assert proj.max() > start  # and the gains do adapt


def test_dead_zone_over_projection_also_keeps_the_bound():
    norms, _ = _gain_norms(
        [
            "controller.law=projection_dead_zone",
            "controller.theta_max=21.0",
            "controller.dead_zone_radius_deg=0.05",
        ]
    )
    assert norms.max() <= 21.0 * (1 + 1e-5)


@pytest.mark.parametrize(
    "overrides, match",
    [
        (
            ["controller.law=projection"],
            r"controller.law = 'projection' needs controller.theta_max",
        ),
        (["controller.law=dead_zone"], r"needs controller.dead_zone_radius_deg"),
        (
            ["controller.law=barrier", "controller.barrier_f_max=1.0"],
            r"needs controller.barrier_error_weight",
        ),
        (
            ["controller.law=projection", "controller.theta_max=5.0"],
            r"controller.theta_max = 5.0: the initial \(matched\) gains have norm",
        ),
        (["controller.law=warp"], r"controller.law = 'warp'"),
    ],
)
def test_robust_law_settings_are_validated_before_compiling(overrides, match):
    with pytest.raises(ConfigError, match=match):
        simulate_config(load_config(BASE, HOT + overrides))
