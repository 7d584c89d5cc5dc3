"""Sobol' indices with diverged cases: the divergence indicator's indices against an
analytic case, a censored metric's indices against those of the censored function
(Saltelli's estimate against a quadrature of the censored Ishigami function), the censor
rules, the refused configs, and the report's table of a censored metric."""

import jax
import numpy as np
import pytest

from jaxfc.config import ConfigError
from jaxfc.studies import (
    DIVERGED,
    build_spec,
    censor_value,
    censored_name,
    metric_sensitivity,
    parse_study,
    sobol_figure,
    sobol_indices,
)
from jaxfc.studies._report import _sobol_table

PI = float(np.pi)
NAMES = ("thrust", "mass", "aero")


def _study_data(cases, low=-1.0, high=1.0, **section):
    return {
        "study": {"name": "s", "base": "b.toml", "sampling": "saltelli", "cases": cases, **section},
        "dispersions": {n: {"dist": "uniform", "low": low, "high": high} for n in NAMES},
    }


def _values(cases, low, high, seed=3):
    spec = build_spec(parse_study(_study_data(cases, low, high)))
    return np.asarray(jax.vmap(spec.transform)(spec.quasi_random_table(seed, cases)), np.float64)


def _ishigami(x, a=7.0, b=0.1):
    return np.sin(x[..., 0]) + a * np.sin(x[..., 1]) ** 2 + b * x[..., 2] ** 4 * np.sin(x[..., 0])


def _lost(x):
    """The censored subset: a "divergence" driven by the first and third quantities."""
    return x[..., 0] + x[..., 2] > 2.5


C = 20.0  # above the Ishigami function's largest value, 1 + 7 + 0.1 pi^4 = 17.7


def _censored_quadrature(n=160):
    """S1 and ST of the censored Ishigami function by the midpoint rule on an n^3 grid."""
    g = (np.arange(n) + 0.5) / n * 2 * PI - PI
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1)
    y = np.where(_lost(x), C, _ishigami(x))
    v = y.var()
    s1, st = [], []
    for j in range(3):
        others = tuple(k for k in range(3) if k != j)
        s1.append(y.mean(axis=others).var() / v)
        st.append(y.var(axis=j).mean() / v)
    return np.array(s1), np.array(st)


@pytest.fixture(scope="module")
def ishigami():
    """N = 2^12 base samples of three Uniform(-pi, pi) quantities, the Ishigami function
    with its "diverged" cases holding a partial value (a random fraction of it)."""
    n = 2**12
    x = _values(5 * n, -PI, PI)
    lost = _lost(x)
    partial = _ishigami(x) * np.random.default_rng(0).uniform(0.0, 1.0, x.shape[0])
    y = np.where(lost, partial, _ishigami(x))
    cols = {"case": np.arange(x.shape[0]), "status": np.where(lost, "DIVERGED", "OK"), "y": y}
    return x, lost, cols


def test_the_divergence_indicator_of_one_quantity_is_all_that_quantitys():
    """Diverged iff thrust > 0: the indicator is a function of thrust alone, so S1 = ST = 1
    for thrust and 0 for the others (exactly 0 for them: A and A with B's mass or aero
    have the same outcome)."""
    x = _values(5 * 2**10, -1.0, 1.0)
    failed = x[:, 0] > 0.0
    cols = {"case": np.arange(x.shape[0]), "status": np.where(failed, "DIVERGED", "OK")}
    cols["y"] = x[:, 1]
    res = metric_sensitivity(cols, NAMES, ["y"], seed=0, planned=x.shape[0])
    s = res["indices"][DIVERGED]
    np.testing.assert_allclose(s["S1"], [1.0, 0.0, 0.0], atol=0.05)
    np.testing.assert_allclose(s["ST"], [1.0, 0.0, 0.0], atol=0.05)
    assert np.all(s["S1"][1:] == 0.0) and np.all(s["ST"][1:] == 0.0)
    assert "y" in res["skipped"] and not res["censored"]  # no censor asked for


def test_a_censored_metric_has_the_indices_of_the_censored_function(ishigami):
    """Censoring the lost cases at c gives exactly the indices of y with those cases set
    to c, and those agree with the quadrature of the censored Ishigami function within
    0.02 (and differ from the uncensored function's analytic indices)."""
    x, lost, cols = ishigami
    assert lost.mean() == pytest.approx((2 * PI - 2.5) ** 2 / 2 / (2 * PI) ** 2, abs=0.01)
    res = metric_sensitivity(cols, NAMES, ["y"], {"censor": {"y": C}}, seed=3, planned=x.shape[0])
    name = censored_name("y")
    assert set(res["indices"]) == {DIVERGED, name} and "y" in res["skipped"]
    assert res["censored"][name] == {
        "metric": "y",
        "rule": C,
        "value": C,
        "cases": int(lost.sum()),
        "which": "diverged",
    }
    s = res["indices"][name]
    direct = sobol_indices(np.where(lost, C, _ishigami(x)), NAMES, seed=3)
    assert all(s[k].tobytes() == direct[k].tobytes() for k in s)
    s1, st = _censored_quadrature()
    np.testing.assert_allclose(s["S1"], s1, atol=0.02)
    np.testing.assert_allclose(s["ST"], st, atol=0.02)
    # The censoring moves the indices: the uncensored function has S1 = 0 for aero.
    assert s1[2] > 0.05 and s["S1"][2] > 0.05


def test_the_censor_rules_give_their_stated_values(ishigami):
    x, lost, cols = ishigami
    y = cols["y"]
    assert censor_value(y, "max") == y.max() and censor_value(y, "min") == y.min()
    assert censor_value(y, "requirement", 5.0) == 5.0 and censor_value(y, 2) == 2.0
    with pytest.raises(ValueError, match="the metric has no requirement"):
        censor_value(y, "requirement")
    with pytest.raises(ValueError, match="no finite value"):
        censor_value(np.full(3, np.nan), "max")
    res = metric_sensitivity(
        cols,
        NAMES,
        ["y"],
        {"censor": {"y": "max"}, "num_resamples": 10},
        seed=3,
        requirements={"y": 5.0},
    )
    s = res["indices"]["y_censored"]
    direct = sobol_indices(np.where(lost, y.max(), y), NAMES, num_resamples=10, seed=3)
    assert all(s[k].tobytes() == direct[k].tobytes() for k in s)
    res = metric_sensitivity(
        cols, NAMES, ["y"], {"censor": {"y": "requirement"}, "num_resamples": 10}, seed=3
    )
    assert "no requirement" in res["skipped"]["y_censored"]
    # A metric of the flight up to a time of its own (a margin): its nan values are the
    # censored ones (a case lost after that time has a valid value there).
    m = np.where(x[:, 1] > 2.8, np.nan, x[:, 1])
    res = metric_sensitivity(
        {**cols, "m": m},
        NAMES,
        ["m"],
        {"censor": {"m": "min"}, "num_resamples": 10},
        seed=3,
        alive=("m",),
    )
    c = res["censored"]["m_censored"]
    assert c["which"] == "nan" and c["cases"] == int(np.isnan(m).sum()) > 0
    assert c["value"] == np.nanmin(m)
    assert "m" in res["skipped"]  # its own indices need every value finite
    # No case censored: the metric's own indices are the answer, no censored output.
    ok = {**cols, "status": np.full(x.shape[0], "OK")}
    res = metric_sensitivity(ok, NAMES, ["y"], {"censor": {"y": "max"}, "num_resamples": 10})
    assert set(res["indices"]) == {"y"} and not res["censored"]


def test_the_report_names_the_censoring_of_a_censored_metric(ishigami):
    x, lost, cols = ishigami
    cols = {**cols, "iae": cols["y"]}
    opts = {"censor": {"iae": C}, "num_resamples": 10, "confidence_level": 0.95}
    res = metric_sensitivity(cols, NAMES, ["iae"], opts, seed=3)
    text = _sobol_table(res, list(NAMES), ["iae"], opts, {"iae": "deg s"})
    assert "| iae_censored | " in text and "| diverged | " in text
    assert (
        f"`iae_censored`: {lost.sum()} diverged cases set to 20 deg s (20.0: a stated value)"
        in (text)
    )
    fig = sobol_figure({"PID": res}, "iae_censored", NAMES, "deg s", {"PID": "censored"})
    assert fig.axes[0].get_title() == "PID: iae_censored (deg s)\ncensored"


@pytest.mark.parametrize(
    "censor, extra, match",
    [
        (
            {"iea": "max"},
            {},
            r"study.sensitivity.censor.iea = 'max': unknown metric of the pitch loop; a "
            r"censored metric must be one of: iae, ",
        ),
        (
            {"iae": "requirement"},
            {},
            r"study.sensitivity.censor.iae = 'requirement': the rule 'requirement' censors at "
            r"the limit of \[requirements.iae\], which the study does not have",
        ),
        ({"iae": "worst"}, {}, r"study.sensitivity.censor.iae"),
        ({"iae": float("nan")}, {}, r"study.sensitivity.censor.iae"),
    ],
)
def test_bad_censor_configs_are_refused(censor, extra, match):
    data = _study_data(20, sensitivity={"censor": censor}, **extra)
    with pytest.raises(ConfigError, match=match):
        parse_study(data)


def test_a_censor_on_a_requirement_is_accepted_and_keeps_the_hash_of_studies_without_it():
    data = _study_data(20, sensitivity={"censor": {"iae": "requirement", "peak_alpha": 12.5}})
    data["requirements"] = {"iae": {"max": 3.0}}
    cfg = parse_study(data)
    assert cfg.study.sensitivity.censor == {"iae": "requirement", "peak_alpha": 12.5}
    plain = parse_study(_study_data(20, sensitivity={"num_resamples": 10}))
    assert "censor" not in plain.to_dict()["study"]["sensitivity"]
