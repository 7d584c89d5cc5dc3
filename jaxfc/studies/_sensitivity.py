"""Variance-based sensitivity: Sobol' indices of a study's metrics from Saltelli's sampling
scheme, with bootstrap confidence intervals (SALib).

**Indices.** For a metric ``Y`` of independent dispersed quantities ``X_1 .. X_d``, the
first-order index ``S1_j = V(E[Y | X_j]) / V(Y)`` is the fraction of the metric's variance
that ``X_j`` explains alone, and the total-effect index ``ST_j = E[V(Y | X_~j)] / V(Y)``
the fraction in which ``X_j`` takes part, alone or in interaction with the others.
``ST_j - S1_j`` is ``X_j``'s share in interactions, ``sum_j S1_j <= 1`` (equal for an
additive metric), and ``ST_j ~ 0`` means ``X_j`` can be fixed anywhere in its range
without changing the metric's spread. Unlike a rank correlation they capture
non-monotonic and interacting effects, and they are shares of the variance, comparable
across quantities and metrics.

**Sampling.** A ``sampling = "saltelli"`` study flies ``N (d + 2)`` cases (``N (2 d +
2)`` with ``calc_second_order``): a scrambled Sobol' sequence of ``N`` points in ``2 d``
dimensions gives two independent uniform tables ``A`` and ``B``, and base sample ``i``
is the ``d + 2`` consecutive cases ``A_i``, ``A_i`` with column ``j`` taken from ``B_i``
(``j = 1 .. d``), then ``B_i`` (SALib's ``SALib.sample.sobol.sample``, seeded with the
study seed). Case ``k`` is row ``k`` of that table, mapped through each quantity's
marginal (:meth:`~jaxfc.studies.DispersionSpec.transform`), so it is the same in any
chunk, on any device and in a resumed run, as with the other quasi-random modes. ``N``
must be a power of two (the balance of the Sobol' points), and the quantities must be
independent: a study with ``[[correlations]]`` is refused, since the indices apportion
variance among independent inputs.

**Estimators.** SALib's ``SALib.analyze.sobol.analyze``: Saltelli et al. (2010) for
``S1`` and Jansen's for ``ST`` (and Saltelli 2002 for the second-order ``S2``), on the
metric normalised by its standard deviation; each interval is ``index +- z sigma_b``,
with ``sigma_b`` the standard deviation of the index over ``num_resamples`` bootstrap
resamples of the base samples and ``z`` the normal quantile of ``confidence_level``.
The resamples are drawn from NumPy's generator seeded with ``study seed + 1`` (SALib
reads a seed of 0 as "unseeded"), so a report is reproducible. We use SALib rather than
our own code for its tested estimators and bootstrap intervals; the sampler and the
analysis it provides are the two halves of one scheme, so both come from it.

**Sensor noise.** Every case flies its own noise (the study's noise stream), which is an
input outside the table: its share of the variance adds to every quantity's ``ST`` (and
to ``1 - sum S1``), not to ``S1``.

**Diverged cases.** A diverged case's metrics hold their values at the failure time, not
those of a flight to the end, so its metrics are not samples of the metric over the
box. When any case of a controller diverged, no metric's indices are computed for it:
the report names the metric and says how many of how many cases diverged; the indices of
the divergence indicator (1 for a diverged case, 0 otherwise; its variance is ``p (1 -
p)`` of the divergence probability ``p``) are computed instead, which rank the
quantities by how much of the divergence they explain. Dropping the diverged base
samples instead would condition on survival, and the surviving inputs would no longer be
independent and uniform over the box. A metric that is constant over the cases (no
variance to apportion), one with non-finite values, and a study not yet completely
flown are also reported as not analysed, with the reason.

**Censored metrics.** ``[study.sensitivity.censor]`` names metrics whose indices are
computed, beside the divergence indicator's, on the metric *censored*: each censored
case's value replaced by one stated value, so every case of the box has a value and
Saltelli's estimators apply. The indices are those of the function ``Y_c(x) = Y(x)`` for
a case flown to the end, ``c`` otherwise: the share of the variance of "the metric, a
lost case counted as ``c``" that each quantity explains, a different output from the
metric of a flight to the end, and named as such (``<metric>_censored``,
:func:`censored_name`). The censored cases are the diverged ones; for a metric of the
flight up to a time of its own (a frozen-time margin, ``alive``) they are its ``nan``
values (the case diverged before that time, or its frozen loop is unstable), since a
case lost later has a valid margin at that time. The rule gives ``c``: ``"max"`` (the
largest finite value of the metric over all the controller's cases, diverged ones
included, so a lost case counts as at least as bad as any case flown, for a metric where
larger is worse), ``"min"`` (the smallest, for a margin), ``"requirement"`` (the limit of
the study's requirement on that metric) or a number (in the metric's report unit). With
no censored case the metric's own indices are the answer and no censored output is
made.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np

DIVERGED = "diverged"
"""The name of the divergence indicator's row in a sensitivity table."""

SENSITIVITY_DEFAULTS = {"calc_second_order": False, "num_resamples": 100, "confidence_level": 0.95}
"""The options of ``[study.sensitivity]`` when the section (or a key) is not given."""

CENSOR_RULES = ("max", "min", "requirement")
"""The named rules of ``[study.sensitivity.censor]`` (or a number): the value given to a
censored case (module notes)."""


def censored_name(metric: str) -> str:
    """The name of ``metric``'s censored output in a sensitivity table (module notes)."""
    return f"{metric}_censored"


def censor_value(y, rule, requirement: float | None = None) -> float:
    """The value ``c`` a censored case of the metric ``y`` takes under ``rule`` (module
    notes): ``"max"`` / ``"min"`` of the finite values of ``y`` (censored cases
    included), ``"requirement"`` the limit ``requirement``, or the number ``rule``.

    Raises:
        ValueError: an unknown rule, ``"requirement"`` without a limit, or no finite value.
    """
    y = np.asarray(y, dtype=np.float64)
    if isinstance(rule, (int, float)) and not isinstance(rule, bool):
        return float(rule)
    if rule == "requirement":
        if requirement is None:
            raise ValueError("censor rule 'requirement': the metric has no requirement")
        return float(requirement)
    if rule not in ("max", "min"):
        raise ValueError(f"censor rule {rule!r}: must be one of {CENSOR_RULES} or a number")
    finite = y[np.isfinite(y)]
    if finite.size == 0:
        raise ValueError(f"censor rule {rule!r}: no finite value of the metric")
    return float(finite.max() if rule == "max" else finite.min())


if TYPE_CHECKING:
    from matplotlib.figure import Figure


def saltelli_group_size(d: int, second_order: bool = False) -> int:
    """Cases per base sample of Saltelli's scheme: ``d + 2``, or ``2 d + 2`` with the
    second-order indices."""
    return 2 * d + 2 if second_order else d + 2


def saltelli_uniforms(d: int, num_cases: int, seed: int, second_order: bool = False) -> np.ndarray:
    """The ``(num_cases, d)`` uniform table of Saltelli's scheme (module notes), from
    ``SALib.sample.sobol.sample`` with a scrambled Sobol' sequence seeded with ``seed``.

    Raises:
        ValueError: ``num_cases`` is not ``N saltelli_group_size(d)`` with ``N`` a power
            of two.
    """
    from SALib.sample import sobol as sobol_sample

    group = saltelli_group_size(d, second_order)
    n, rest = divmod(num_cases, group)
    if d < 1 or rest or n < 1 or n & (n - 1):
        raise ValueError(
            f"{num_cases} cases: Saltelli's scheme for {d} quantities needs N x {group} "
            "cases, N a power of two"
        )
    problem = {"num_vars": d, "names": [f"x{k}" for k in range(d)], "bounds": [[0.0, 1.0]] * d}
    return sobol_sample.sample(problem, n, calc_second_order=second_order, scramble=True, seed=seed)


def sobol_indices(
    y,
    names,
    second_order: bool = False,
    num_resamples: int = 100,
    confidence_level: float = 0.95,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Sobol' indices of one output ``y`` (one value per case, in case order) of a
    Saltelli table over the quantities ``names``.

    Returns:
        ``{"S1", "S1_conf", "ST", "ST_conf"}`` (and ``"S2"``, ``"S2_conf"``, ``d x d``
        upper triangles, with ``second_order``), each an array over ``names``; ``*_conf``
        is the half-width of the ``confidence_level`` bootstrap interval.
    """
    from SALib.analyze import sobol as sobol_analyze

    d = len(names)
    problem = {"num_vars": d, "names": list(names), "bounds": [[0.0, 1.0]] * d}
    with warnings.catch_warnings():
        # SALib warns when a bootstrap resample of few base samples draws one base
        # sample only (it counts that resample's index as 0); a constant output itself
        # is never analysed (metric_sensitivity names it instead).
        warnings.filterwarnings("ignore", message="Constant values encountered")
        s = sobol_analyze.analyze(
            problem,
            np.asarray(y, dtype=np.float64),
            calc_second_order=second_order,
            num_resamples=num_resamples,
            conf_level=confidence_level,
            seed=seed + 1,  # SALib reads 0 as unseeded
        )
    keys = ("S1", "S1_conf", "ST", "ST_conf") + (("S2", "S2_conf") if second_order else ())
    return {k: np.asarray(s[k], dtype=np.float64) for k in keys}


def _skip_reason(y: np.ndarray) -> str | None:
    bad = int(np.sum(~np.isfinite(y)))
    if bad:
        return f"{bad} of {y.size} values are not finite"
    if np.ptp(y) == 0.0:
        return f"constant ({y[0]:.6g}) over all {y.size} cases: no variance to apportion"
    return None


def metric_sensitivity(
    columns: dict[str, np.ndarray],
    names,
    metrics,
    options: dict | None = None,
    seed: int = 0,
    planned: int | None = None,
    alive: tuple[str, ...] = (),
    requirements: dict[str, float] | None = None,
) -> dict:
    """The Sobol' indices of one controller's stored results (module notes).

    Args:
        columns: the controller's columns of the store (``case``, ``status``, the metric
            columns), sorted by case.
        names: the dispersed quantities, in the study's order.
        metrics: the metric columns to analyse.
        options: ``[study.sensitivity]`` (:data:`SENSITIVITY_DEFAULTS` for keys not given).
        seed: the study seed (the bootstrap's generator is seeded with ``seed + 1``).
        planned: the study's number of cases, if known (fewer stored: incomplete).
        alive: metrics of the flight up to a time of their own, ``nan`` for a case that
            diverged before it (the frozen-time margins, :mod:`jaxfc.studies`): analysed
            like the others when no case diverged, and also when cases diverged, if every
            value is finite (no case diverged before that time, so every value is a sample
            over the whole box).
        requirements: ``{metric: limit}`` of the study's requirements (the censor rule
            ``"requirement"``).

    Returns:
        ``{"cases", "base_samples", "diverged", "indices": {metric: sobol_indices(...)},
        "skipped": {metric: reason}, "censored": {name: {"metric", "rule", "value",
        "cases", "which"}}}`` (``which``: ``"diverged"`` or ``"nan"``); the divergence
        indicator is under :data:`DIVERGED` when some but not all cases diverged, a
        censored metric (``options["censor"]``, module notes) under :func:`censored_name`
        when some of its cases are censored.
    """
    opts = {**SENSITIVITY_DEFAULTS, **(options or {})}
    names = list(names)
    second = bool(opts["calc_second_order"])
    group = saltelli_group_size(len(names), second)
    cases = np.asarray(columns["case"])
    status = np.asarray(columns["status"])
    out = {"cases": int(cases.size), "base_samples": int(cases.size // group), "diverged": 0}
    out["indices"], out["skipped"], out["censored"] = {}, {}, {}
    censor = dict(opts.get("censor") or {})
    complete = np.array_equal(cases, np.arange(cases.size)) and cases.size % group == 0
    if planned is not None:
        complete = complete and cases.size == planned
    if not complete or cases.size == 0:
        what = (
            f"{planned - cases.size} of {planned} cases not flown"
            if planned is not None and cases.size < planned
            else f"the stored cases are not cases 0 .. N x {group} - 1"
        )
        reason = (
            f"incomplete study: {what}; Saltelli's estimators need every case of every base sample"
        )
        out["skipped"] = {m: reason for m in metrics}
        out["skipped"].update({censored_name(m): reason for m in censor if m in metrics})
        return out
    failed = status != "OK"
    out["diverged"] = int(failed.sum())

    def analyse(name, y):
        y = np.asarray(y, dtype=np.float64)
        reason = _skip_reason(y)
        if reason:
            out["skipped"][name] = reason
            return
        out["indices"][name] = sobol_indices(
            y, names, second, int(opts["num_resamples"]), float(opts["confidence_level"]), seed
        )

    def analyse_censored(m):
        y = np.asarray(columns[m], dtype=np.float64)
        cut = np.isnan(y) if m in alive else failed
        if not cut.any():
            return
        name, rule = censored_name(m), censor[m]
        try:
            c = censor_value(y, rule, (requirements or {}).get(m))
        except ValueError as err:
            out["skipped"][name] = str(err)
            return
        out["censored"][name] = {
            "metric": m,
            "rule": rule,
            "value": c,
            "cases": int(cut.sum()),
            "which": "nan" if m in alive else "diverged",
        }
        analyse(name, np.where(cut, c, y))

    if failed.any():
        reason = (
            f"{out['diverged']} of {cases.size} cases diverged; a diverged case's metrics "
            "hold their values at the failure time, so no metric's indices are computed "
            f"(the divergence indicator's are, under {DIVERGED!r})"
        )
        out["skipped"] = {m: reason for m in metrics if m not in alive}
        analyse(DIVERGED, failed.astype(np.float64))
        for m in metrics:
            if m in alive:
                y = np.asarray(columns[m], dtype=np.float64)
                if np.isfinite(y).all():
                    analyse(m, y)
                else:
                    out["skipped"][m] = (
                        f"{int(np.sum(~np.isfinite(y)))} of {y.size} values are not finite "
                        "(cases diverged before the margin time, or unstable frozen loops)"
                    )
    else:
        for m in metrics:
            analyse(m, columns[m])
    for m in metrics:
        if m in censor:
            analyse_censored(m)
    return out


def sensitivity_rows(results: dict[str, dict], names) -> list[dict]:
    """One row per controller, output and quantity: ``controller, metric, quantity, S1,
    S1_conf, ST, ST_conf`` (the ``sensitivity.csv`` of a report)."""
    rows = []
    for label, res in results.items():
        for metric, s in res["indices"].items():
            for j, q in enumerate(names):
                rows.append(
                    {
                        "controller": label,
                        "metric": metric,
                        "quantity": q,
                        **{k: float(s[k][j]) for k in ("S1", "S1_conf", "ST", "ST_conf")},
                    }
                )
    return rows


def sensitivity_json(results: dict[str, dict], names, options: dict) -> dict:
    """``results`` (one :func:`metric_sensitivity` per controller) as plain JSON data."""
    opts = {**SENSITIVITY_DEFAULTS, **options}

    def plain(s):
        return {k: v.tolist() for k, v in s.items()}

    return {
        "method": "Sobol' indices, Saltelli sampling (SALib.sample.sobol, SALib.analyze.sobol)",
        "quantities": list(names),
        "options": opts,
        "controllers": {
            label: {
                **{k: res[k] for k in ("cases", "base_samples", "diverged", "skipped")},
                "censored": res.get("censored", {}),
                "indices": {m: plain(s) for m, s in res["indices"].items()},
            }
            for label, res in results.items()
        },
    }


def sobol_figure(
    results: dict[str, dict], metric: str, names, unit: str = "", notes: dict | None = None
) -> Figure | None:
    """Bars of ``S1`` and ``ST`` per quantity with their bootstrap intervals as error
    bars, one panel per controller that has ``metric``'s indices; ``None`` if none has.
    ``notes`` (``{controller: text}``) adds a line to a panel's title (e.g. the censoring
    of a censored metric)."""
    have = {lab: res["indices"][metric] for lab, res in results.items() if metric in res["indices"]}
    if not have:
        return None
    names = list(names)
    x = np.arange(len(names))
    from matplotlib.figure import Figure  # imported on use (import time)

    fig = Figure(figsize=(max(4.5, 0.55 * len(names) + 1.5) * len(have), 3.8))
    axes = fig.subplots(1, len(have), squeeze=False)[0]
    for ax, (label, s) in zip(axes, have.items(), strict=True):
        w = 0.38
        ax.bar(x - w / 2, s["S1"], w, yerr=s["S1_conf"], capsize=3, label="first order S1")
        ax.bar(x + w / 2, s["ST"], w, yerr=s["ST_conf"], capsize=3, label="total effect ST")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xticks(x)
        ax.set_xticklabels(names, rotation=45, ha="right", fontsize=8)
        ax.set_ylabel("share of the variance")
        what = f"{metric} ({unit})" if unit else metric
        note = (notes or {}).get(label)
        ax.set_title(f"{label}: {what}" + (f"\n{note}" if note else ""), fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return fig
