"""The EKF between the sensors and the autopilot, on the flexible vehicle."""

import numpy as np
import pytest

from jaxfc.config import ConfigError, load_config
from jaxfc.studies import simulate_config

ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent
BASE = ROOT / "configs" / "runs" / "flexible_wind_guidance.toml"
EKF = [
    "estimator.kind=ekf",
    "estimator.process_noise_si=[0.0, 0.002, 0.0, 0.002, 0.0, 0.02]",
    "estimator.initial_std_si=[0.001, 0.001, 0.001, 0.001, 0.001, 0.001]",
]
SHORT = ["run.t_final_s=20.0", "sensors.rate_noise_deg_s=0.1"]


@pytest.fixture(scope="module")
def runs():
    plain = simulate_config(load_config(BASE, SHORT))[1]
    ekf = simulate_config(load_config(BASE, SHORT + EKF))[1]
    return plain, ekf


def test_the_autopilot_sees_a_much_less_noisy_rate_through_the_ekf(runs):
    plain, ekf = runs
    assert int(plain.status) == int(ekf.status) == 0
    # Frame-to-frame jitter of the rate the autopilot uses (noise dominates it).
    jitter = lambda r: np.std(np.diff(np.asarray(r.history["rate_seen"])))  # noqa: E731
    assert jitter(ekf) < 0.3 * jitter(plain)


def test_the_ekf_attitude_estimate_tracks_the_rigid_attitude(runs):
    _, ekf = runs
    h = {k: np.asarray(v) for k, v in ekf.history.items()}
    err = h["theta_seen"] - h["theta"]
    # The attitude sensor also sees the bending slope; the estimate of the rigid attitude
    # stays within 0.01 deg RMS after the first 2 s.
    assert np.degrees(np.sqrt(np.mean(err[200:] ** 2))) < 0.01


def test_estimator_settings_are_validated():
    with pytest.raises(
        ConfigError,
        match=r"estimator.process_noise_si = \[0.1\]: the EKF on the flexible plant needs 6 entries",
    ):
        load_config(
            BASE,
            [
                "estimator.kind=ekf",
                "estimator.process_noise_si=[0.1]",
                "estimator.initial_std_si=[1,1,1,1,1,1]",
            ],
        )


def test_the_ekf_flies_in_a_batched_study_chunk():
    from jaxfc.studies import ChunkRunner
    from jaxfc.studies import _dispersion as D

    cfg = load_config(BASE, ["run.t_final_s=2.0", *EKF])
    spec = D.DispersionSpec(("rate_noise",), (D.Uniform(0.02, 0.1),), None)
    runner = ChunkRunner(cfg, spec, 4, seed=0, devices=None)
    metrics, status, _, _ = runner.run(np.arange(4))
    assert np.all(status == 0) and np.all(np.isfinite(metrics["iae"]))
