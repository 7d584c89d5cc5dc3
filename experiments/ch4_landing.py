"""Thesis chapter 4 (section 4.4, Tables 4.1-4.2, figs. 4.3-4.24): approach and landing
of the HL-20 under MIMO MRAC with the quadratic, rectangular-projection and barrier laws,
each beside its frozen-gain twin (``[twins]`` of the config: the same autopilot with
``Theta' = 0``).

For each update law and each twin the five Table 4.1 cases (no gusts) and the nominal
vehicle with the alpha/beta gusts of section 4.4.3 fly as ONE batched solve on the
nonlinear 6-DoF model. Writes ``table.md`` / ``table.csv`` (Table 4.2 beside the thesis's
numbers), ``adaptation.md`` / ``adaptation.csv`` (each law's lead over its twin: what
adaptation earns; the landing has no gain-scheduled baseline) and the figures under
``experiments/results/ch4_landing/``, and prints the tables.

    python experiments/ch4_landing.py [--t-final 20] [--set controllers.quadratic.gamma_lateral=[1]]
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import jax
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from jaxfc.analysis import lateral_directional_model, short_period_model, trim  # noqa: E402
from jaxfc.config import CONTROLLERS, build_landing, load_landing_config
from jaxfc.studies import (  # noqa: E402
    FROZEN_SUFFIX,
    cpu_isa,
    package_versions,
    run_cases,
    table_metrics,
)

ROOT = Path(__file__).resolve().parent.parent
LABELS = {
    "barrier": "Barrier Lyapunov",
    "rectangular_projection": "Rectangular projection",
    "quadratic": "Quadratic",
}
COLOURS = {"barrier": "tab:green", "rectangular_projection": "tab:blue", "quadratic": "tab:red"}
GUST = "nominal + gusts"
# Thesis Table 4.2: (passed, max alpha error, steady sigma error, max beta, max elevon,
# max rudder, remark); degrees.
THESIS = {
    ("nominal", "barrier"): ("Y", 6.7, 2.15, 0.36, -15.57, 1.2, "Normal"),
    ("nominal", "rectangular_projection"): ("Y", 6.87, 2.18, 0.40, -13.5, 1.2, "Normal"),
    ("nominal", "quadratic"): ("Y", 6.94, 2.23, 0.468, -13.6, 1.2, "Normal"),
    ("case2", "barrier"): ("Y", 7.11, 2.15, 0.36, -29.15, 1.2, "Control near saturation"),
    ("case2", "rectangular_projection"): ("Y", 7.27, 2.18, 0.4, -22.12, 1.2, "Normal"),
    ("case2", "quadratic"): ("Y", 7.32, 2.4, 0.49, -30, 1.2, "Control saturated"),
    ("case3", "barrier"): ("Y", 6.3, 2.15, 0.36, -7.77, 1.2, "Normal"),
    ("case3", "rectangular_projection"): ("Y", 6.4, 2.18, 0.4, -7.6, 1.2, "Normal"),
    ("case3", "quadratic"): ("Y", 6.41, 2.4, 0.49, -7.7, 1.2, "Divergence in longitudinal"),
    ("case4", "barrier"): ("Y", 7.3, 2.15, 0.36, -30, 0.21, "Control saturated"),
    ("case4", "rectangular_projection"): ("Y", 7.5, 2.2, 0.41, -22, 0.23, "Normal"),
    ("case4", "quadratic"): ("Y", 7.6, 2.5, 0.5, -23, 0.25, "Normal"),
    ("case5", "barrier"): ("Y", 7.44, 2.312, 0.414, -18.1, 2, "Normal"),
    ("case5", "rectangular_projection"): ("Y", 7.54, 2.427, 0.433, -17.8, 2, "Normal"),
    ("case5", "quadratic"): ("N", None, None, None, None, 2, "Failure in lateral/longitudinal"),
}
COLUMNS = [
    ("passed", "passed"),
    ("max_alpha_error_deg", "max alpha error (deg)"),
    ("steady_bank_error_deg", "steady bank error (deg)"),
    ("max_beta_deg", "max beta (deg)"),
    ("max_elevon_deg", "max elevon (deg)"),
    ("max_rudder_deg", "max rudder (deg)"),
    ("time_on_position_limit_s", "on position limit (s)"),
    ("time_on_rate_limit_s", "on rate limit (s)"),
    ("final_altitude_m", "altitude at end (m)"),
]


def fly(cfg, t_final):
    """Every update law and twin: the Table 4.1 cases, then the nominal vehicle with gusts."""
    cases = [c.name for c in cfg.cases]
    runs = {}
    for controller in cfg.controller_names():
        loops = [build_landing(cfg, controller, c, gusts=False) for c in cases]
        loops.append(build_landing(cfg, controller, "nominal", gusts=True))
        start = time.perf_counter()
        result = run_cases(cfg, loops, t_final)
        jax.block_until_ready(result.status)
        wall = time.perf_counter() - start
        print(f"{controller}: {len(loops)} cases x {t_final} s in {wall:.1f} s (with compile)")
        runs[controller] = (result, [*cases, GUST])
    return runs


def _fmt(v):
    if isinstance(v, bool):
        return "Y" if v else "N"
    if isinstance(v, float):
        return "-" if not np.isfinite(v) else f"{v:.3g}"
    return "-" if v is None else str(v)


def label(cfg, controller: str) -> str:
    """The table's name of an update law or of a twin (its law's, with FROZEN_SUFFIX)."""
    if controller in cfg.twins:
        return LABELS[cfg.twins[controller].twin_of] + FROZEN_SUFFIX
    return LABELS[controller]


def write_tables(cfg, runs, out: Path):
    remarks = {c.name: c.remark for c in cfg.cases}
    rows = []
    for controller in runs:
        result, names = runs[controller]
        for i, name in enumerate(names):
            m = table_metrics(cfg, result, i)
            rows.append({"case": name, "controller": controller, **m})
    order = {n: k for k, n in enumerate(runs["quadratic"][1])}
    rows.sort(key=lambda r: (order[r["case"]], r["controller"]))
    with open(out / "table.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    head = [
        "case",
        "scheme",
        *[h for _, h in COLUMNS],
        "remark",
        "thesis: passed / alpha err / sigma err / beta / elevon / rudder",
        "thesis remark",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        thesis = THESIS.get((r["case"], r["controller"]))
        t_nums = " / ".join(_fmt(v) for v in thesis[:6]) if thesis else ""
        t_rem = thesis[6] if thesis else ""
        cells = [r["case"], label(cfg, r["controller"]), *[_fmt(r[k]) for k, _ in COLUMNS]]
        cells += [r["remark"], t_nums, t_rem]
        lines.append("| " + " | ".join(cells) + " |")
    cases = "\n".join(
        f"* {name}: {remarks.get(name, 'alpha/beta gusts of section 4.4.3')}" for name in order
    )
    text = "\n".join(lines) + "\n\nCases:\n" + cases + "\n"
    (out / "table.md").write_text(text)
    return rows, text


def adaptation_table(cfg, runs, out: Path) -> str:
    """Each update law against its frozen-gain twin, case by case: what adaptation earns.

    The landing has no gain-scheduled baseline, so the lead is over the twin alone:
    ``m_T - m_A`` and its share of the twin's ``m_T`` (the part of the twin's error that
    adaptation removes) for the tracking IAE (the loop's ``tracking_iae``: the integral of
    ``|alpha_c - alpha| + |phi_c - phi| + |beta|``), beside the steady bank error and the
    max alpha error. A case either of the pair does not fly to the end is n/a, with both
    failure times. Without twins in the config, nothing is written."""
    if not cfg.twins:
        return ""
    rows = []
    for twin, section in cfg.twins.items():
        law = section.twin_of
        (ra, names), (rt, _) = runs[law], runs[twin]
        for i, case in enumerate(names):
            a, t = table_metrics(cfg, ra, i), table_metrics(cfg, rt, i)
            iae_a, iae_t = (float(np.degrees(r.metrics["tracking_iae"][i])) for r in (ra, rt))
            both = a["passed"] and t["passed"]
            nan = float("nan")
            rows.append(
                {
                    "case": case,
                    "controller": law,
                    "twin": twin,
                    "tracking_iae_deg_s": iae_a if both else nan,
                    "tracking_iae_twin_deg_s": iae_t if both else nan,
                    "lead_deg_s": iae_t - iae_a if both else nan,
                    "share_of_twin": (iae_t - iae_a) / iae_t if both else nan,
                    "steady_bank_error_deg": a["steady_bank_error_deg"] if both else nan,
                    "steady_bank_error_twin_deg": t["steady_bank_error_deg"] if both else nan,
                    "max_alpha_error_deg": a["max_alpha_error_deg"] if both else nan,
                    "max_alpha_error_twin_deg": t["max_alpha_error_deg"] if both else nan,
                    "fail_time_s": a["fail_time_s"],
                    "fail_time_twin_s": t["fail_time_s"],
                }
            )
    with open(out / "adaptation.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)

    def num(v, spec=".3g"):
        return "n/a" if not np.isfinite(v) else format(v, spec)

    def fails(v):
        return "flies to the end" if not np.isfinite(v) else f"{v:.1f} s"

    head = [
        "case",
        "scheme",
        "tracking IAE (deg s)",
        "twin's tracking IAE (deg s)",
        "lead over the twin (deg s)",
        "share of the twin's IAE",
        "steady bank error, law / twin (deg)",
        "max alpha error, law / twin (deg)",
        "loss of control, law / twin",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        share = r["share_of_twin"]
        cells = [
            r["case"],
            LABELS[r["controller"]],
            num(r["tracking_iae_deg_s"], ".4g"),
            num(r["tracking_iae_twin_deg_s"], ".4g"),
            num(r["lead_deg_s"], ".4g"),
            "n/a" if not np.isfinite(share) else f"{100 * share:.1f} %",
            f"{num(r['steady_bank_error_deg'])} / {num(r['steady_bank_error_twin_deg'])}",
            f"{num(r['max_alpha_error_deg'])} / {num(r['max_alpha_error_twin_deg'])}",
            f"{fails(r['fail_time_s'])} / {fails(r['fail_time_twin_s'])}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    twins = list(cfg.twins)
    same = all(
        all(
            np.array_equal(np.asarray(runs[twins[0]][0].history[k]), np.asarray(v))
            for k, v in runs[t][0].history.items()
        )
        for t in twins[1:]
    )
    note = (
        "The twins of the three laws fly bit for bit the same (the laws share the design and "
        "its initial gains)."
        if same
        else "The twins of the laws do not fly the same."
    )
    text = "\n".join(lines) + "\n\n" + note + "\n"
    (out / "adaptation.md").write_text(text)
    return text


def design_check(cfg, out: Path) -> str:
    """Each case's vehicle at the design trim under the nominal design gains: the largest
    closed-loop real part per channel, and the eigenvalues of ``Lambda + Lambda^T`` with
    ``Lambda = B_nom^+ B_case`` (MRAC's Lyapunov argument, 4.28, needs it positive)."""
    lines = [
        "| case | lon: max Re(eig) (1/s) | lat: max Re(eig) (1/s) | lat: eig(Lambda + Lambda^T) |",
        "|---|---|---|---|",
    ]
    nominal = build_landing(cfg, "quadratic", "nominal", gusts=False)
    b_nom = {}
    for case in (c.name for c in cfg.cases):
        loop = build_landing(cfg, "quadratic", case, gusts=False)
        point = trim(loop.plant, cfg.design.altitude_m, cfg.design.airspeed_m_s, check=False)
        cells = []
        for name, model, integrated in (
            ("longitudinal", short_period_model(loop.plant, point), (0,)),
            ("lateral", lateral_directional_model(loop.plant, point), (0, 1)),
        ):
            a, b = np.asarray(model.a), np.asarray(model.b)
            k = a.shape[0]
            n = k + len(integrated)
            a_aug = np.zeros((n, n))
            a_aug[:k, :k] = a
            for row, col in enumerate(integrated):
                a_aug[k + row, col] = 1.0
            b_aug = np.vstack([b, np.zeros((len(integrated), b.shape[1]))])
            theta = np.asarray(getattr(nominal.autopilot, name).initial_gains)
            eig = np.linalg.eigvals(a_aug + b_aug @ theta[:n].T)
            cells.append(f"{eig.real.max():+.3f}")
            b_nom.setdefault(name, b)
            lam = np.linalg.pinv(b_nom[name]) @ b
        sym = np.linalg.eigvalsh(lam + lam.T)
        lam_cell = ", ".join(f"{v:+.2f}" for v in sym)
        lines.append(f"| {case} | " + " | ".join(cells) + f" | {lam_cell} |")
    text = "\n".join(lines) + "\n"
    (out / "design_check.md").write_text(text)
    return text


def _history(result, i):
    h = {k: np.asarray(v) for k, v in result.history.items()}
    t = h.pop("t")
    return t, {k: v[i] for k, v in h.items()}


def figures(cfg, runs, out: Path):
    """Each case's figures: the three laws (solid) and their frozen-gain twins (dotted, in
    their law's colour), and the laws' adapted gains."""
    names = runs["quadratic"][1]
    paths = []

    def style(c):
        law = cfg.twins[c].twin_of if c in cfg.twins else c
        return {"color": COLOURS[law], "ls": ":" if c in cfg.twins else "-"}

    for i, name in enumerate(names):
        tag = name.replace(" + ", "_").replace(" ", "_")
        data = {c: _history(runs[c][0], i) for c in runs}
        # Longitudinal plane (figs. 4.3, 4.8, 4.12, 4.14, 4.17, 4.20).
        fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
        t, h0 = data["quadratic"]
        ax[0].plot(t, np.degrees(h0["alpha_command"]), "k--", label="command")
        for c, (t, h) in data.items():
            ax[0].plot(t, np.degrees(h["alpha"]), **style(c), label=label(cfg, c))
            ax[1].plot(t, np.degrees(h["alpha_command"] - h["alpha"]), **style(c))
            ax[2].plot(t, np.degrees(h["q"]), **style(c))
        for a, lab in zip(
            ax, ["alpha (deg)", "alpha error (deg)", "pitch rate (deg/s)"], strict=True
        ):
            a.set_ylabel(lab)
            a.grid(alpha=0.3)
        ax[0].legend(fontsize=8)
        ax[0].set_title(f"Longitudinal plane, {name}")
        ax[-1].set_xlabel("time (s)")
        paths.append(_save(fig, out / f"{tag}_longitudinal.png"))
        # Lateral plane and bank tracking (figs. 4.4-4.5, 4.9, 4.15, 4.18, 4.23-4.24).
        fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
        ax[0].plot(t, np.degrees(h0["phi_command"]), "k--", label="command")
        for c, (t, h) in data.items():
            ax[0].plot(t, np.degrees(h["phi"]), **style(c), label=label(cfg, c))
            ax[1].plot(t, np.degrees(h["phi_command"] - h["phi"]), **style(c))
            ax[2].plot(t, np.degrees(h["beta"]), **style(c))
        for a, lab in zip(
            ax, ["bank angle (deg)", "bank error (deg)", "sideslip (deg)"], strict=True
        ):
            a.set_ylabel(lab)
            a.grid(alpha=0.3)
        ax[0].legend(fontsize=8)
        ax[0].set_title(f"Lateral plane, {name}")
        ax[-1].set_xlabel("time (s)")
        paths.append(_save(fig, out / f"{tag}_lateral.png"))
        # Control demands and surface deflections (figs. 4.6-4.7, 4.10-4.11, 4.13, ...).
        fig, ax = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
        for c, (t, h) in data.items():
            for k, lab in enumerate(["roll demand d_ail", "pitch demand d_e", "yaw demand d_rud"]):
                ax[k, 0].plot(t, np.degrees(h["demand"][:, k]), **style(c), label=label(cfg, c))
                ax[k, 0].set_ylabel(f"{lab} (deg)")
            for k, lab in enumerate(["left elevon", "right elevon", "rudder"]):
                ax[k, 1].plot(t, np.degrees(h["surfaces"][:, k]), **style(c))
                ax[k, 1].set_ylabel(f"{lab} (deg)")
        for a in ax.ravel():
            a.grid(alpha=0.3)
        ax[0, 0].legend(fontsize=8)
        ax[0, 0].set_title(f"Control demands, {name}")
        ax[0, 1].set_title("Surface deflections (actuator outputs)")
        ax[-1, 0].set_xlabel("time (s)")
        ax[-1, 1].set_xlabel("time (s)")
        paths.append(_save(fig, out / f"{tag}_controls.png"))
        # Adapted gains, as deviations from the design (the initial, matched gains).
        fig, ax = plt.subplots(2, 3, figsize=(13, 6), sharex=True)
        for k, c in enumerate(CONTROLLERS):
            t, h = data[c]
            for row, name in enumerate(("longitudinal", "lateral")):
                g = h[f"gains_{name}"].reshape(len(t), -1)
                ax[row, k].plot(t, g - g[0], lw=0.9)
                ax[row, k].grid(alpha=0.3)
            ax[0, k].set_title(f"{LABELS[c]}: adapted gains - initial")
            ax[1, k].set_xlabel("time (s)")
        ax[0, 0].set_ylabel("longitudinal (SI)")
        ax[1, 0].set_ylabel("lateral (SI)")
        paths.append(_save(fig, out / f"{tag}_gains.png"))
    return paths


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default=str(ROOT / "configs" / "landing" / "approach.toml"))
    p.add_argument("--out", default=str(ROOT / "experiments" / "results" / "ch4_landing"))
    p.add_argument("--t-final", type=float, default=None, help="shorter horizon (s)")
    p.add_argument("--set", action="append", default=[], help="config override key=value")
    a = p.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = load_landing_config(a.config, a.set)
    runs = fly(cfg, a.t_final or cfg.scenario.t_final_s)
    _, text = write_tables(cfg, runs, out)
    text += "\n" + adaptation_table(cfg, runs, out)
    # The tables reproduce bit for bit on a CPU of the same instruction set (cpu_isa).
    provenance = {"cpu_isa": cpu_isa(), "packages": package_versions()}
    (out / "provenance.json").write_text(json.dumps(provenance, indent=2) + "\n")
    figures(cfg, runs, out)
    print(text)
    print(design_check(cfg, out))
