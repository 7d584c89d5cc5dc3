"""A tuning flight integrates only the surrogate integrals its objective reads
(Objective.surrogates): the integrals it keeps are the ones the full set integrates, an
objective of the closed loop's own metrics flies the closed loop alone, and an evaluation
still reports every term."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc.config import build_closed_loop, load_config
from jaxfc.studies import apply_quantities
from jaxfc.tuning import (
    SURROGATE_INTEGRALS,
    TERMS,
    Objective,
    ParameterSpace,
    SurrogateLoop,
    TuningProblem,
    dispersed_cases,
)

ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent
RUN = ROOT / "configs" / "runs" / "ch2_guidance.toml"
OVERRIDES = ["run.t_final_s=0.6", "controller.gamma=[1e5,1e5,1e5,1e5]"]
EXCESS = ("position_limit_excess", "rate_limit_excess")


def test_an_objective_names_the_surrogates_it_reads():
    assert Objective({"iae": 1.0}).surrogates(report=False) == ()
    assert Objective({"iae": 1.0}).surrogates(report=True) == EXCESS
    smooth = Objective({"iae": 1.0, "time_on_rate_limit": 0.1})
    assert smooth.surrogates(report=False) == ("smooth_time_on_rate_limit",)
    assert smooth.surrogates(report=True) == ("smooth_time_on_rate_limit", *EXCESS)
    assert Objective({"rate_limit_excess": 1.0}).surrogates(False) == ("rate_limit_excess",)
    with pytest.raises(ValueError, match="SURROGATE_INTEGRALS"):
        SurrogateLoop(None, 0.05, ("rate_limit_excess", "position_limit_excess"))


def _flight(integrals, cfg, loop, batch):
    return Objective({"iae": 1.0}).simulate(
        loop,
        lambda lp, v: apply_quantities(batch.names, lp, v),
        batch.values,
        batch.keys,
        cfg.run.t_final_s,
        cfg.run.dt_s,
        cfg.run.solver,
        integrals=integrals,
    )


def test_a_subset_of_the_surrogates_integrates_what_the_full_set_does():
    cfg = load_config(RUN, OVERRIDES)
    loop = build_closed_loop(cfg)
    batch = dispersed_cases(None, 0, 3)
    full = _flight(SURROGATE_INTEGRALS, cfg, loop, batch)
    part = _flight(("smooth_time_on_rate_limit", "rate_limit_excess"), cfg, loop, batch)
    alone = _flight((), cfg, loop, batch)
    assert "tuning" not in alone.final_state
    assert part.final_state["tuning"].shape == (3, 2)
    np.testing.assert_allclose(
        np.asarray(part.final_state["tuning"]),
        np.asarray(full.final_state["tuning"][:, [1, 3]]),
        rtol=1e-5,
        atol=1e-9,
    )
    for other in (part, alone):  # the closed loop flies the same flight (to rounding)
        for k, v in full.metrics.items():
            np.testing.assert_allclose(np.asarray(other.metrics[k]), np.asarray(v), rtol=1e-5)


def test_an_evaluation_reports_every_term_and_the_gradient_flight_reads_its_own():
    cfg = load_config(RUN, OVERRIDES)
    loop = build_closed_loop(cfg)
    problem = TuningProblem(
        loop,
        ParameterSpace.unbounded(("omega",)),
        Objective({"iae": 1.0}),
        dispersed_cases(None, 0, 2),
        cfg.run.t_final_s,
        cfg.run.dt_s,
    )
    z = problem.space.initial(loop)
    out = problem.evaluate(z)
    assert set(out["terms"]) == set(TERMS)
    (value, aux), _ = problem.value_and_grad(z)
    assert float(value) == pytest.approx(out["smooth"], rel=1e-5)
    assert float(aux["exact"]) == pytest.approx(out["exact"], rel=1e-5)
    assert set(aux["terms"]) == {"iae"} and jnp.isfinite(aux["terms"]["iae"])
