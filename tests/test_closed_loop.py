"""Closed-loop behaviour: reproducibility, step convergence, divergence as a result."""

import json

import numpy as np
import pytest

from jaxfc.app import main
from jaxfc.config import load_config
from jaxfc.loops import INTEGRAL_METRICS, PEAK_METRICS
from jaxfc.sim import Status
from jaxfc.studies import simulate_config

RUN = """
[run]
name = "cl"
t_final_s = {t_final}
dt_s = {dt}
seed = {seed}
save_history = false
[vehicle]
file = "slv_generic"
plant = "rigid"
[sensors]
rate_noise_deg_s = 0.05
[command]
kind = "guidance"
time_s = [0.0, 7.0, 10.0, 100.0]
attitude_deg = [0.0, 0.0, 1.5, 1.0]
[controller]
kind = "{kind}"
"""


def _cfg(tmp_path, kind="adaptive_pid", t_final=20.0, dt=0.001, seed=0, overrides=()):
    p = tmp_path / f"{kind}-{t_final}-{dt}-{seed}.toml"
    p.write_text(RUN.format(kind=kind, t_final=t_final, dt=dt, seed=seed))
    return load_config(p, list(overrides))


def _metrics(result):
    return {k: np.asarray(v) for k, v in result.metrics.items()}


def test_same_config_and_seed_give_bit_identical_metrics(tmp_path):
    cfg = _cfg(tmp_path)
    a = _metrics(simulate_config(cfg)[1])
    b = _metrics(simulate_config(cfg)[1])
    for k in a:
        assert a[k].tobytes() == b[k].tobytes(), k
    c = _metrics(simulate_config(_cfg(tmp_path, seed=1))[1])
    assert a["iae"].tobytes() != c["iae"].tobytes()  # the seed does drive the noise


@pytest.mark.parametrize(
    "kind", ["gain_scheduled_pd", "gain_scheduled_pid", "adaptive_pd", "adaptive_pid"]
)
def test_every_autopilot_flies_through_max_q_without_divergence(tmp_path, kind):
    _, result = simulate_config(_cfg(tmp_path, kind=kind, t_final=70.0))
    assert int(result.status) == Status.OK
    m = _metrics(result)
    assert set(m) == set(INTEGRAL_METRICS) | set(PEAK_METRICS)
    assert np.degrees(m["peak_deflection"]) <= 8.0 + 1e-6
    assert np.degrees(m["peak_deflection_rate"]) <= 10.0 * (1 + 1e-6)
    assert np.degrees(m["peak_attitude_error"]) < 3.0


def test_default_step_is_converged_for_the_metrics(tmp_path):
    """Halving dt from the default 1 ms changes no metric by more than 1 %."""
    over = ["sensors.rate_noise_deg_s=0.0"]
    coarse = _metrics(simulate_config(_cfg(tmp_path, t_final=60.0, dt=0.001, overrides=over))[1])
    fine = _metrics(simulate_config(_cfg(tmp_path, t_final=60.0, dt=0.0005, overrides=over))[1])
    for k in ("iae", "control_effort", "peak_deflection", "peak_alpha", "peak_attitude_error"):
        assert coarse[k] == pytest.approx(fine[k], rel=1e-2), k


def test_a_diverging_case_is_flagged_not_raised(tmp_path):
    # Far too little adaptation and a wrong initial design point on a plant with
    # +60 % aerodynamic instability: the loop departs, and the result says so.
    cfg = _cfg(
        tmp_path,
        kind="adaptive_pd",
        t_final=70.0,
        overrides=[
            "perturbation.aero=2.5",
            "perturbation.thrust=-0.5",
            "controller.gamma=[1e-6, 1e-6, 1e-6]",
        ],
    )
    _, result = simulate_config(cfg)
    assert int(result.status) != Status.OK
    assert np.isfinite(float(result.fail_time)) and 0 < float(result.fail_time) <= 70.0
    assert all(np.isfinite(np.asarray(v)) for v in result.metrics.values())


def test_cli_run_writes_a_complete_run_folder(tmp_path, capsys):
    p = tmp_path / "run.toml"
    p.write_text(
        RUN.format(kind="adaptive_pd", t_final=5.0, dt=0.001, seed=3).replace(
            "save_history = false", "save_history = true"
        )
    )
    out = tmp_path / "runs"
    assert main(["run", str(p), "run.name=cli", "--out", str(out)]) == 0
    (folder,) = list(out.iterdir())
    assert folder.name.startswith("cli-")
    for f in (
        "config.toml",
        "run.json",
        "metrics.json",
        "metrics.csv",
        "history.npz",
        "figures/time_histories.png",
    ):
        assert (folder / f).is_file(), f
    info = json.loads((folder / "run.json").read_text())
    assert info["seed"] == 3 and len(info["config_hash"]) == 16 and "jax" in info["versions"]
    metrics = json.loads((folder / "metrics.json").read_text())["metrics"]
    assert metrics["status"] == "OK"
    # The resolved config reproduces the same metrics.
    cfg2 = load_config(folder / "config.toml", ["run.save_history=false"])
    _, result = simulate_config(cfg2)
    assert float(np.degrees(result.metrics["iae"])) == pytest.approx(metrics["iae"], rel=1e-6)
