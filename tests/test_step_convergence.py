"""The default study's integration step is converged: the flexible closed loop (slosh,
bending, actuator, sampled sensors, adaptive PID) at the study's step against a step four
times smaller, on dispersed cases through the pitch-over."""

import numpy as np
import pytest

from jaxfc.studies import ChunkRunner, build_spec, load_study, with_controller
from jaxfc.vehicles import PROJECT_CONFIGS

# The continuous metrics; the times on limits count samples and are not step-smooth.
CONTINUOUS = ("iae", "control_effort", "peak_deflection", "peak_alpha", "peak_attitude_error")


@pytest.mark.parametrize("controller", ["Adaptive PID, quadratic", "Gain-scheduled PID"])
def test_default_study_step_changes_no_metric_by_one_percent(controller):
    study, base, controllers = load_study(PROJECT_CONFIGS / "studies" / "default.toml")
    spec = build_spec(study)
    dt = base.run.dt_s
    out = {}
    for step in (dt, dt / 4):
        cfg = with_controller(base, controllers[controller], t_final_s=16.0, dt_s=step)
        metrics, status, _, _ = ChunkRunner(cfg, spec, 4, study.study.seed).run(np.arange(4))
        out[step] = (metrics, status)
    flown = (out[dt][1] == 0) & (out[dt / 4][1] == 0)
    assert flown.sum() >= 3
    for name in CONTINUOUS:
        coarse, fine = out[dt][0][name][flown], out[dt / 4][0][name][flown]
        np.testing.assert_allclose(coarse, fine, rtol=0.01, err_msg=name)
