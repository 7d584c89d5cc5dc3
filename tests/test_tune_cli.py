"""``jaxfc tune``: bad tuning configs are refused before anything is compiled; a small
tuning writes its folder, and the tuned config flies unchanged through ``jaxfc run`` as
the same closed loop the tuner optimised."""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from jaxfc.app import main
from jaxfc.config import ConfigError, build_closed_loop, load_config
from jaxfc.tuning import build_problem, load_tuning

ROOT = Path(__file__).resolve().parent.parent
QUICK = ROOT / "configs" / "tuning" / "quick_rigid.toml"
# Small and fast: a short flight, a few cases, a few steps, the one-stage Euler solver
# (half the code to compile).
SMALL = [
    "run.solver=euler",
    "tuning.t_final_s=2.0",
    "train.cases=2",
    "validation.cases=3",
    "optimizer.steps=2",
    "baseline.evaluations=3",
]


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["tunables.omgea.lower=1.0"], r"tunables\.omgea: unknown tunable"),
        (
            ["tunables.omega.lower=4.0"],
            r"tunables\.omega: the starting value controller\.omega_rad_s = 3\.5 must lie strictly inside",
        ),
        (
            ["tunables.omega.upper=0.5"],
            r"tunables\.omega: upper \(0\.5\) must exceed lower \(1\.0\)",
        ),
        (
            ["tunables.theta_max.upper=50.0"],
            r"tunables\.theta_max: the controller \(adaptive_pid, law 'quadratic'\) has no projection bound",
        ),
        (
            ["tunables.gamma.lower=-1.0"],
            r"tunables\.gamma\.lower = -1\.0: Input should be greater than 0",
        ),
        (
            ["tunables.omega.floor_load=0.9"],
            r"tunables\.omega\.floor_load = 0\.9: only theta_max has a floor",
        ),
        (
            ["tunables.theta_max.floor_load=0.99"],
            r"tunables\.theta_max\.floor_load = 0\.99: must be below 0\.98",
        ),
        (
            ["objective.cvar_width=0.05"],
            r"objective\.cvar_width = 0\.05: only for objective\.aggregation = 'cvar' "
            r"\(aggregation is 'mean'\)",
        ),
        (["objective.weights.iea=1.0"], r"objective\.weights\.iea: unknown term"),
        (
            ["objective.aggregation=worst_k", "objective.k=9"],
            r"objective\.k = 9: worst-k needs k <= train\.cases = 4",
        ),
        (
            ["objective.aggregation=cvar", "objective.alpha=0.9"],
            r"objective\.alpha = 0\.9: the CVaR tail",
        ),
        (["optimizer.name=adamm"], r"optimizer\.name = 'adamm': not an optax optimiser"),
        (
            ["optimizer.learning_rate=0"],
            r"optimizer\.learning_rate = 0: Input should be greater than 0",
        ),
        (["objective.margins.times_s=[50.0]"], r"objective\.margins: give at least one of"),
        (
            ["objective.margins.times_s=[50.0]", "objective.margins.min_phase_margin_deg=30.0"],
            r"objective\.margins\.times_s\[0\] = 50\.0: after the end of the flight",
        ),
        (["controller.kind=gain_scheduled_pid"], r"the controller is 'gain_scheduled_pid'"),
        (
            ["dispersions.slosh_frequency.dist=fixed", "dispersions.slosh_frequency.value=0.1"],
            r"dispersions\.slosh_frequency: needs the flexible plant",
        ),
        (["baseline.method=simplex"], r"baseline\.method = 'simplex'"),
        (
            ["selection.cases=8", "selection.seed=10"],
            r"selection\.seed = 10: must differ from train\.seed \(10\)",
        ),
        (
            ["selection.cases=8", "optimizer.steps=0"],
            r"selection\.cases = 8: selection chooses among the gradient run's improvement",
        ),
        (["selection.candidates=1"], r"selection\.candidates = 1: Input should be greater"),
    ],
)
def test_bad_tuning_configs_are_refused_naming_field_value_and_rule(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_tuning(QUICK, overrides)


def test_cli_reports_a_bad_tuning_config_and_exits_2(capsys):
    assert main(["tune", str(QUICK), "tunables.omega.lower=4.0"]) == 2
    assert "tunables.omega" in capsys.readouterr().err


@pytest.fixture(scope="module")
def tuned_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune")
    args = ["tune", str(QUICK), *SMALL, "selection.cases=3", "--out", str(out), "--no-progress"]
    assert main(args) == 0
    return out / "quick_rigid"


def test_tuning_folder_holds_the_tuned_config_report_and_figures(tuned_folder):
    for name in (
        "tuned.toml",
        "study.toml",
        "tuning.json",
        "history.csv",
        "baseline.csv",
        "report.md",
    ):
        assert (tuned_folder / name).is_file(), name
    for fig in ("trajectories.png", "baseline.png"):
        assert (tuned_folder / "figures" / fig).stat().st_size > 1000
    info = json.loads((tuned_folder / "tuning.json").read_text())
    # One compile for the gradient, one for every forward evaluation (train, validation in
    # training-sized chunks, baseline).
    assert info["compiles"] == 2
    assert info["gradient"]["case_evaluations"] == 2 * (1 + 2)
    assert info["baseline"]["evaluations"] == 3
    report = (tuned_folder / "report.md").read_text()
    assert "| objective |" in report and "controller.omega_rad_s" in report
    assert "/" not in tomllib.loads((tuned_folder / "tuned.toml").read_text())["vehicle"]["file"]


def test_the_tuned_point_is_the_improvement_with_the_least_held_out_objective(tuned_folder):
    """With ``[selection]``, every improvement point of the run is scored on the held-out
    cases; the tuned config is the one scoring least there, and the report lists them."""
    info = json.loads((tuned_folder / "tuning.json").read_text())
    sel = info["selection"]
    assert sel["cases"] == 3 and sel["seed"] == 300
    scores = [c["selection"] for c in sel["candidates"]]
    assert len(scores) >= 1
    trains = [c["train"] for c in sel["candidates"]]
    assert trains == sorted(trains, reverse=True)  # improvements, in order
    chosen = [c for c in sel["candidates"] if c["chosen"]]
    assert len(chosen) == 1 and chosen[0]["selection"] == min(scores)
    assert chosen[0]["step"] == sel["chosen_step"]
    assert info["tuned"] == chosen[0]["config_values"]
    assert "Selection on 3 held-out cases (seed 300" in (tuned_folder / "report.md").read_text()


def test_a_derivative_free_tuning_writes_its_best_without_a_gradient(tmp_path):
    """``optimizer.steps = 0`` with a baseline: no gradient is compiled or taken, and the
    tuned config is the baseline's best (a tuning of numbers without a derivative)."""
    overrides = [o for o in SMALL if not o.startswith("optimizer.steps")]
    overrides += ["optimizer.steps=0", "baseline.method=random_search", "baseline.evaluations=4"]
    assert main(["tune", str(QUICK), *overrides, "--out", str(tmp_path), "--no-progress"]) == 0
    info = json.loads((tmp_path / "quick_rigid" / "tuning.json").read_text())
    assert info["compiles"] == 1  # the forward program only
    assert info["gradient"]["steps"] == 0
    assert info["tuned_by"] == "random_search"
    assert info["tuned"] == info["baseline"]["config_values"]
    assert info["after"]["train"]["objective"] == pytest.approx(
        info["baseline"]["train"]["objective"]
    )
    tuned = load_config(tmp_path / "quick_rigid" / "tuned.toml")
    assert tuned.controller.omega_rad_s == pytest.approx(info["tuned"]["omega_rad_s"])
    report = (tmp_path / "quick_rigid" / "report.md").read_text()
    assert "Tuned by the derivative-free random search (optimizer.steps = 0)." in report


def test_tuned_config_runs_unchanged_as_the_loop_the_tuner_optimised(tuned_folder, tmp_path):
    info = json.loads((tuned_folder / "tuning.json").read_text())
    tuned_cfg = load_config(tuned_folder / "tuned.toml")
    assert tuned_cfg.controller.omega_rad_s == pytest.approx(info["tuned"]["omega_rad_s"])
    assert tuned_cfg.controller.gamma == pytest.approx(info["tuned"]["gamma"])
    # The loop the config builds is the tuned loop, leaf for leaf.
    cfg, base, study = load_tuning(QUICK, SMALL)
    problem, _ = build_problem(cfg, base, study)
    z = problem.space.from_values(
        {"omega": info["tuned"]["omega_rad_s"], "gamma": info["tuned"]["gamma"]}
    )
    tuned_loop = problem.tuned_loop(z)
    built = build_closed_loop(tuned_cfg)
    np.testing.assert_allclose(
        np.asarray(built.controller.initial_gains),
        np.asarray(tuned_loop.controller.initial_gains),
        rtol=1e-5,
    )
    np.testing.assert_allclose(
        np.asarray(built.controller.law.gamma),
        np.asarray(tuned_loop.controller.law.gamma),
        rtol=1e-6,
    )
    # And `jaxfc run` flies it as it stands.
    assert (
        main(["run", str(tuned_folder / "tuned.toml"), "--out", str(tmp_path), "--no-plots"]) == 0
    )
    (run,) = tmp_path.iterdir()
    assert json.loads((run / "metrics.json").read_text())["metrics"]["status"] == "OK"
