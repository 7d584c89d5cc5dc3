"""``jaxfc report STUDY``: the study report (markdown) with its figures.

Sections: the dispersions; per controller the outcome counts, metric statistics with
order-statistic tolerance bounds, requirement pass/fail (with a warning when the study
has too few cases for the claim), triage (worst cases and failing cases with their
parameters) and the sensitivity ranking, and for a ``sampling = "saltelli"`` study the
Sobol' indices (``S1``, ``ST`` with bootstrap intervals, :mod:`jaxfc.studies`); the
controllers compared on the same cases; figures: metric histograms and CDFs, metric
against its most influential parameters, percentile envelopes of time histories from
the stored subset, and bars of the Sobol' indices per key metric. A saltelli study's
indices of every metric are also written as ``sensitivity.json`` and ``sensitivity.csv``.

A damaged store is refused: every chunk is verified against the record written with it
(:mod:`jaxfc.studies`), and if any is truncated, changed or copied in from another study
the report is not written; a :class:`~jaxfc.studies.StoreError` names each damaged chunk
and what is wrong with it. We refuse rather than report on the intact chunks because the
statistics, the tolerance bounds and the requirement verdicts are claims about the
study's cases, and a store missing some of them for a reason nobody chose would make
those claims about a different, unplanned sample; ``jaxfc mc STUDY --resume`` repairs
the store by re-flying only the damaged chunks. A study not yet finished (chunks not
flown) is reported on its finished chunks, and the report says how many cases are
missing.

The metrics, their units and which are angles come from the declaration of the study's
loop (``type(loop).metrics``, through :mod:`jaxfc.studies`), so the same report serves
the launch vehicle's pitch loop and the HL-20's landing loop; the loop's key metrics
(the first ranks the worst cases and the paired comparison) and envelope signals are its
kind's.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from . import _stats as stats
from ._frozen_margins import (
    margin_figure,
    margin_section,
    margin_suffix,
    margin_units,
    study_margin_times,
)
from ._loop_kinds import KINDS, PITCH, LoopKind
from ._sensitivity import (
    DIVERGED,
    SENSITIVITY_DEFAULTS,
    censored_name,
    metric_sensitivity,
    sensitivity_json,
    sensitivity_rows,
    sobol_figure,
)
from ._store import check_store, load_meta, read_chunks
from ._store import slug as _slug

KEY_METRICS = PITCH.key_metrics
"""The launch vehicle's key metrics (each loop kind has its own, ``LoopKind.key_metrics``)."""


def _rank_label(name: str) -> str:
    """``iae`` -> ``IAE``, ``tracking_iae`` -> ``tracking IAE``: a metric name for prose."""
    return name.replace("_", " ").replace("iae", "IAE")


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "PASS" if v else "FAIL"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _md_table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _columns(table, controller: str) -> dict[str, np.ndarray]:
    import pyarrow.compute as pc

    t = table.filter(pc.equal(table["controller"], controller))
    return {name: t[name].to_numpy(zero_copy_only=False) for name in t.column_names}


def _figures(data: dict, meta: dict, folder: Path, fig_dir: Path, kind: LoopKind) -> list[str]:
    fig_dir.mkdir(exist_ok=True)
    paths = []
    key_metrics, units = kind.key_metrics, kind.units
    rank = key_metrics[0]
    from matplotlib.figure import Figure  # imported on use (import time)

    fig = Figure(figsize=(4 * len(key_metrics), 6.5))
    axes = fig.subplots(2, len(key_metrics))
    for j, m in enumerate(key_metrics):
        for label, cols in data.items():
            v = cols[m][np.isfinite(cols[m])]
            axes[0, j].hist(v, bins=40, alpha=0.5, label=label)
            axes[1, j].plot(np.sort(v), np.linspace(0, 1, v.size), label=label)
        axes[0, j].set_title(f"{m} ({units[m]})", fontsize=9)
        axes[1, j].set_xlabel(f"{m} ({units[m]})", fontsize=8)
        axes[1, j].set_ylabel("CDF")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(fig_dir / "metrics_distributions.png", dpi=100)
    paths.append("figures/metrics_distributions.png")

    label0 = next(iter(data))
    cols = data[label0]
    params = {k[6:]: v for k, v in cols.items() if k.startswith("param.")}
    ranked = stats.sensitivity(params, cols[rank])[:3]
    if ranked:
        from matplotlib.figure import Figure  # imported on use (import time)

        fig = Figure(figsize=(4.5 * len(ranked), 3.6))
        axes = fig.subplots(1, len(ranked), squeeze=False)
        for ax, (name, rho) in zip(axes[0], ranked, strict=True):
            for label, c in data.items():
                ax.scatter(c[f"param.{name}"], c[rank], s=5, alpha=0.5, label=label)
            ax.set_xlabel(name)
            ax.set_ylabel(f"{_rank_label(rank)} ({units[rank]})")
            ax.set_title(f"{name}: Spearman {rho:+.2f} ({label0})", fontsize=9)
            ax.grid(alpha=0.3)
        axes[0, 0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(fig_dir / f"{rank}_vs_parameters.png", dpi=100)
        paths.append(f"figures/{rank}_vs_parameters.png")

    env_files = {label: folder / "envelopes" / f"{_slug(label)}.npz" for label in data}
    env = {k: np.load(v) for k, v in env_files.items() if v.is_file()}
    if env:
        signals = kind.envelopes
        from matplotlib.figure import Figure  # imported on use (import time)

        fig = Figure(figsize=(4.8 * len(env), 8))
        axes = fig.subplots(len(signals), len(env), squeeze=False, sharex=True)
        for j, (label, h) in enumerate(env.items()):
            t = h["t"]
            # Envelopes of the cases that flew to the end; diverged cases are counted apart.
            status = dict(zip(data[label]["case"], data[label]["status"], strict=True))
            ok = np.array([status.get(int(c)) == "OK" for c in h["cases"]])
            if not ok.any():
                continue
            for i, envelope in enumerate(signals):
                y = envelope.signal(h)[ok]
                y = np.degrees(y) if envelope.angle else y
                ylabel = envelope.label
                lo, mid, hi = np.percentile(y, [1, 50, 99], axis=0)
                ax = axes[i, j]
                ax.fill_between(
                    t,
                    np.min(y, axis=0),
                    np.max(y, axis=0),
                    color="tab:blue",
                    alpha=0.12,
                    label="min-max",
                )
                ax.fill_between(t, lo, hi, color="tab:blue", alpha=0.3, label="1-99 %")
                ax.plot(t, mid, color="tab:blue", lw=0.9, label="median")
                ax.set_ylabel(ylabel, fontsize=8)
                ax.grid(alpha=0.3)
            axes[0, j].set_title(
                f"{label}: {ok.sum()} cases ({(~ok).sum()} diverged, not shown)", fontsize=9
            )
            axes[-1, j].set_xlabel("Flight time (s)")
        axes[0, 0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(fig_dir / "envelopes.png", dpi=100)
        paths.append("figures/envelopes.png")
    return paths


def _sobol_outputs_of(key_metrics) -> list[str]:
    """The outputs of a Sobol' table and its figures: each key metric, then its censored
    version, then the divergence indicator."""
    return [*(n for m in key_metrics for n in (m, censored_name(m))), DIVERGED]


def _censoring_note(c: dict, unit: str) -> str:
    """``63 diverged cases set to 28.17 deg s (max: the largest value of any case)``."""
    why = {
        "max": "the largest value of any case",
        "min": "the smallest value of any case",
        "requirement": "the requirement's limit",
    }.get(c["rule"], "a stated value")
    what = {"diverged": "diverged cases", "nan": "nan values (diverged before t, unstable)"}
    text = f"{c['cases']} {what[c['which']]} set to {c['value']:.4g} {unit}"
    return f"{text.strip()} ({c['rule']}: {why})"


def _sobol_table(res: dict, names: list[str], key_metrics, options: dict, units=None) -> str:
    """The markdown of one controller's Sobol' indices (key metrics, their censored
    versions and the divergence indicator), quantities by decreasing ``ST``, then the
    censoring of each censored metric, then what was not analysed and why."""
    units = units or {}
    out = [
        f"**Variance-based sensitivity** (Sobol' indices of {res['base_samples']} base "
        f"samples of Saltelli's scheme, {res['cases']} cases; +- the "
        f"{100 * options['confidence_level']:g} % bootstrap half-width over "
        f"{options['num_resamples']} resamples; S1: the share of the metric's variance the "
        "quantity explains alone, ST: the share it takes part in, alone or with others; "
        "every metric in `sensitivity.csv`):\n\n"
    ]
    rows = []
    outputs = _sobol_outputs_of(key_metrics)
    for m in outputs:
        s = res["indices"].get(m)
        if s is None:
            continue
        for j in np.argsort(-s["ST"], kind="stable"):
            rows.append(
                [m, names[j], *[f"{s[k][j]:.3f}" for k in ("S1", "S1_conf", "ST", "ST_conf")]]
            )
    if rows:
        out.append(_md_table(["metric", "quantity", "S1", "S1 +-", "ST", "ST +-"], rows))
    censored = res.get("censored", {})
    notes = [
        f"`{n}`: {_censoring_note(censored[n], units.get(censored[n]['metric'], ''))}"
        for n in outputs
        if n in censored and n in res["indices"]
    ]
    if notes:
        out.append(
            "Censored metrics (`<metric>_censored`: the indices of the metric with each "
            "censored case's value set to the stated value, so that every case of the box "
            "has one; an output of its own, not the metric of a flight to the end): "
            + "; ".join(notes)
            + ".\n"
        )
    reasons: dict[str, list[str]] = {}
    for m in outputs:
        if m in res["skipped"]:
            reasons.setdefault(res["skipped"][m], []).append(m)
    for reason, ms in reasons.items():
        out.append(f"Not analysed: {', '.join(ms)}: {reason}.\n")
    return "\n".join(out)


def _sobol_outputs(folder, fig_dir, results, names, units, key_metrics, options) -> list[str]:
    """``sensitivity.json``, ``sensitivity.csv`` and one bar chart per key metric (and
    the divergence indicator) with indices; returns the figures' paths."""
    (folder / "sensitivity.json").write_text(
        json.dumps(sensitivity_json(results, names, options), indent=1)
    )
    rows = sensitivity_rows(results, names)
    with open(folder / "sensitivity.csv", "w", newline="") as f:
        w = csv.DictWriter(
            f, ["controller", "metric", "quantity", "S1", "S1_conf", "ST", "ST_conf"]
        )
        w.writeheader()
        w.writerows(rows)
    fig_dir.mkdir(exist_ok=True)
    paths = []
    for m in _sobol_outputs_of(key_metrics):
        notes = {
            lab: _censoring_note(res["censored"][m], units.get(res["censored"][m]["metric"], ""))
            for lab, res in results.items()
            if m in res.get("censored", {})
        }
        unit = units.get(m.removesuffix("_censored"), units.get(m, ""))
        fig = sobol_figure(results, m, names, unit, notes)
        if fig is not None:
            fig.savefig(fig_dir / f"sobol_{m}.png", dpi=100)
            paths.append(f"figures/sobol_{m}.png")
    return paths


def write_report(folder: str | Path) -> Path:
    """Write ``report.md`` (and ``figures/``) into the study folder; returns its path.

    Refuses a damaged store (see the module notes): raises
    :class:`~jaxfc.studies.StoreError` naming every damaged chunk, and writes nothing."""
    folder = Path(folder)
    meta = load_meta(folder)
    loop_kind = KINDS[meta.get("loop", "pitch")]
    units, key_metrics = loop_kind.units, loop_kind.key_metrics
    # [study.margins]: the frozen-time margin columns are metrics too (:mod:`jaxfc.studies`).
    margin_times = study_margin_times(meta["study"])
    units = {**units, **margin_units(margin_times)}
    # The phase margins join the key metrics' Spearman and Sobol' tables.
    ranked_metrics = [*key_metrics, *(f"phase_margin_deg_{margin_suffix(t)}" for t in margin_times)]
    rank, second = key_metrics[0], key_metrics[1]
    check = check_store(folder, meta)
    check.raise_if_damaged("no report is written from a damaged store")
    table = read_chunks(check)
    labels = list(meta["controllers"])
    data = {
        lab: _columns(table, lab) for lab in labels if lab in set(table["controller"].to_pylist())
    }
    s = meta["study"]["study"]
    reqs = meta["study"].get("requirements", {})
    out = [f"# Monte Carlo study `{s['name']}`\n"]
    out.append(
        f"{s['cases']} cases per controller, seed {s['seed']}, {s['sampling']} sampling, "
        f"{loop_kind.describe(meta['base'])}. Study hash `{meta['hash']}`.\n"
    )
    plan = meta["study"]["study"]
    unflown = {
        lab: sum(min(plan["chunk_size"], plan["cases"] - j * plan["chunk_size"]) for j in missing)
        for lab, missing in check.missing.items()
        if missing
    }
    if unflown:
        out.append(
            "**Incomplete study**: not yet flown: "
            + ", ".join(f"{n} cases of {lab}" for lab, n in unflown.items())
            + " (`jaxfc mc STUDY --resume` flies them).\n"
        )
    out.append("## Dispersions\n")
    out.append(
        _md_table(
            ["quantity", "distribution", "unit", "meaning"],
            [
                [d["quantity"], d["distribution"], d["unit"], d["meaning"]]
                for d in meta["dispersions"]
            ],
        )
    )
    for c in meta["study"].get("correlations", []):
        out.append(
            f"Correlated (normal scores): {', '.join(c['names'])} with matrix {c['matrix']}.\n"
        )
    summary_rows, req_rows = [], []
    margin_summary: dict[str, dict] = {}
    sobol = {}
    if s["sampling"] == "saltelli":
        quantities = [d["quantity"] for d in meta["dispersions"]]
        options = {**SENSITIVITY_DEFAULTS, **s.get("sensitivity", {})}
        sobol = {
            label: metric_sensitivity(
                cols,
                quantities,
                list(units),
                options,
                s["seed"],
                s["cases"],
                alive=tuple(margin_units(margin_times)),
                requirements={m: r.get("max", r.get("min")) for m, r in reqs.items()},
            )
            for label, cols in data.items()
        }
    for label, cols in data.items():
        out.append(f"## {label}\n")
        status = cols["status"]
        names, counts = np.unique(status, return_counts=True)
        out.append(
            "Outcomes: " + ", ".join(f"{n} {c}" for n, c in zip(names, counts, strict=True)) + ".\n"
        )
        rows = []
        for m in units:
            sm = stats.summary(cols[m])
            bound, _ = stats.tolerance_bound(cols[m], 0.9973, 0.9)
            rows.append(
                [m, units[m], sm["mean"], sm["std"], sm["p50"], sm["p99"], sm["max"], bound]
            )
            summary_rows.append((label, m, sm["mean"], sm["p99"]))
        out.append(
            _md_table(
                ["metric", "unit", "mean", "std", "p50", "p99", "max", "99.73 %/90 % bound"], rows
            )
        )
        if reqs:
            rrows = []
            for m, r in reqs.items():
                kind = "max" if r.get("max") is not None else "min"
                chk = stats.check_requirement(
                    cols[m], r[kind], kind, r["probability"], r["confidence"]
                )
                rrows.append(
                    [
                        m,
                        f"{'<=' if kind == 'max' else '>='} {r[kind]:g} {units[m]}",
                        f"{r['probability']:g} / {r['confidence']:g}",
                        chk["bound"],
                        chk["fraction_meeting"],
                        chk["passed"],
                        chk["warning"] or "",
                    ]
                )
                req_rows.append((label, m, chk["passed"]))
            out.append(
                "**Requirements** (order-statistic bound at the stated probability / "
                "confidence):\n\n"
            )
            out.append(
                _md_table(
                    [
                        "metric",
                        "requirement",
                        "p / c",
                        "bound",
                        "fraction meeting",
                        "result",
                        "note",
                    ],
                    rrows,
                )
            )
        params = {k[6:]: v for k, v in cols.items() if k.startswith("param.")}
        worst = np.argsort(-np.nan_to_num(cols[rank], nan=np.inf))[:5]
        out.append(
            f"**Worst cases by {_rank_label(rank)}** (re-fly one with "
            "`jaxfc mc rerun STUDY --case N`):\n\n"
        )
        out.append(
            _md_table(
                ["case", "status", _rank_label(rank), _rank_label(second), *params],
                [
                    [
                        int(cols["case"][i]),
                        cols["status"][i],
                        float(cols[rank][i]),
                        float(cols[second][i]),
                        *[float(params[p][i]) for p in params],
                    ]
                    for i in worst
                ],
            )
        )
        failing = np.flatnonzero(status != "OK")
        if failing.size:
            out.append(f"**Diverged cases** ({failing.size}):\n\n")
            out.append(
                _md_table(
                    ["case", "status", "fail time (s)", *params],
                    [
                        [
                            int(cols["case"][i]),
                            cols["status"][i],
                            float(cols["fail_time_s"][i]),
                            *[float(params[p][i]) for p in params],
                        ]
                        for i in failing[:20]
                    ],
                )
            )
        if margin_times:
            text, margin_summary[label] = margin_section(cols, margin_times, _md_table)
            out.append(text)
        out.append("**Sensitivity** (Spearman rank correlation; top three per metric):\n\n")
        srows = []
        for m in ranked_metrics:
            ranked = stats.sensitivity(params, cols[m])[:3]
            srows.append([m, *[f"{n} ({r:+.2f})" for n, r in ranked]])
        out.append(_md_table(["metric", "1st", "2nd", "3rd"], srows))
        if label in sobol:
            out.append(_sobol_table(sobol[label], quantities, ranked_metrics, options, units))
    if len(data) > 1:
        out.append("## Controllers compared on the same cases\n")
        labs = list(data)
        rows = []
        for m in key_metrics:
            rows.append(
                [
                    m,
                    *[
                        "{mean:.4g} / {p99:.4g}".format(**stats.summary(data[lab][m]))
                        for lab in labs
                    ],
                ]
            )
        rows.insert(
            0,
            [
                "diverged (% of cases)",
                *[f"{100 * np.mean(data[lab]['status'] != 'OK'):.1f}" for lab in labs],
            ],
        )
        out.append(_md_table(["metric (mean / p99)", *labs], rows))
        ref = labs[0]
        prow = []
        for lab in labs[1:]:
            a, b = data[lab], data[ref]
            common = np.intersect1d(a["case"], b["case"])
            ia = a[rank][np.searchsorted(a["case"], common)]
            ib = b[rank][np.searchsorted(b["case"], common)]
            prow.append([lab, ref, float(np.mean(ia < ib)), float(np.median(ia - ib))])
        out.append("Paired on the same cases:\n\n")
        out.append(
            _md_table(
                [
                    "controller",
                    "against",
                    f"fraction of cases with lower {_rank_label(rank)}",
                    f"median {_rank_label(rank)} difference ({units[rank]})",
                ],
                prow,
            )
        )
    figs = _figures(data, meta, folder, folder / "figures", loop_kind)
    if margin_times:
        margin_figure(data, margin_times).savefig(
            folder / "figures" / "margins_distributions.png", dpi=100
        )
        figs.append("figures/margins_distributions.png")
    if sobol:
        figs += _sobol_outputs(
            folder, folder / "figures", sobol, quantities, units, ranked_metrics, options
        )
    out.append("## Figures\n")
    out += [f"![{Path(p).stem}]({p})\n" for p in figs]
    path = folder / "report.md"
    path.write_text("\n".join(out))
    summary = {"metrics": summary_rows, "requirements": req_rows}
    if margin_times:
        summary["margins"] = margin_summary
    (folder / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    return path
