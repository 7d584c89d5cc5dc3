"""Thesis section 3.5.3 / figs. 3.15-3.18: the largest aerodynamic perturbation each
chapter-3 autopilot tolerates on the flexible vehicle, ramp command.

The aerodynamic coefficients (normal-force slope, hence mu_alpha and L_alpha) are scaled by
``1 + a``; an autopilot tolerates ``a`` if the case flies to the end without reaching the
actuator's position limit ("saturation" criterion, the thesis's) or merely without
diverging ("divergence" criterion). ``find_threshold`` searches ``a`` in [0, --high]:
a grid of --points magnitudes flown as ONE vmapped batch, then --rounds - 1 rounds of
bisection, each again --points cases in one batch. Every autopilot is then flown at its
saturation limit with time histories. --gamma-scale multiplies the adaptive autopilots'
adaptation rates (the adaptive PIDs' Gamma, AAC's adaptation gain; the thesis: projection
and BLF "allow higher adaptation gains").

    python experiments/ch3_robustness.py [--t-final 30] [--out DIR]
        [--high 2.5] [--points 9] [--rounds 3] [--gamma-scale 1]
"""

import argparse
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _ch3 import CONTROLLERS, PANELS, overlay_figures, split_cases  # noqa: E402
from _cli import ROOT  # noqa: E402

from jaxfc.config import load_config  # noqa: E402
from jaxfc.sim import Status  # noqa: E402
from jaxfc.studies import (
    find_threshold,
    fly_perturbed,
    load_controllers,
    with_controller,
    write_table,
)

CONFIG = ROOT / "configs" / "runs" / "ch3_ramp.toml"
CRITERIA = {
    "saturation": lambda r: (
        (np.asarray(r.status) == Status.OK)
        & (np.asarray(r.metrics["time_on_position_limit"]) == 0.0)
    ),
    "divergence": lambda r: np.asarray(r.status) == Status.OK,
}


def search(cfg, section, high, points, rounds):
    """Both criteria's thresholds for one autopilot; the first round's grid is shared."""
    base = with_controller(cfg, section, save_history=False)
    flown = {}

    def fly(mags):
        key = tuple(np.round(mags, 12))
        if key not in flown:
            flown[key] = fly_perturbed(base, [{"aero": float(a)} for a in mags])
        return flown[key]

    out = {}
    for name, criterion in CRITERIA.items():
        out[name] = find_threshold(lambda m, c=criterion: c(fly(m)), 0.0, high, points, rounds)
    return out, flown


def failure(flown: dict, magnitude: float) -> str:
    """What happened at ``magnitude`` (a failing one): the status, its time, and the time
    spent on the position limit."""
    for mags, r in flown.items():
        hit = np.flatnonzero(np.isclose(np.asarray(mags), magnitude, rtol=0, atol=1e-12))
        if hit.size:
            i = int(hit[0])
            status = Status(int(r.status[i]))
            when = f" at {float(r.fail_time[i]):.2f} s" if status != Status.OK else ""
            on_limit = float(r.metrics["time_on_position_limit"][i])
            return f"{status.name}{when}, {on_limit:.2f} s on the position limit"
    return ""


def scaled(section: dict, label: str, scale: float) -> tuple[dict, str]:
    """An adaptive autopilot with its adaptation rates times ``scale``: an adaptive PD/PID's
    ``Gamma``, AAC's adaptation gain ``a`` (its spectral damper left as it is). A
    frozen-gain twin (``frozen_gains``) and a gain-scheduled autopilot adapt nothing and
    are returned unchanged."""
    if "gamma" in section and not section.get("frozen_gains", False):
        section = {**section, "gamma": [g * scale for g in section["gamma"]]}
        return section, f"{label} (Gamma x {scale:g})"
    if section.get("kind") == "aac":
        rate = "adaptation_gain_per_deg2_s"
        return {**section, rate: section[rate] * scale}, f"{label} (a x {scale:g})"
    return section, label


def parse():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=str(ROOT / "experiments" / "results" / "ch3_robustness"))
    p.add_argument("--t-final", type=float, default=None, help="shorter horizon (s)")
    p.add_argument("--high", type=float, default=2.5, help="largest aero perturbation searched")
    p.add_argument(
        "--gamma-scale",
        type=float,
        default=1.0,
        help="multiply every adaptive autopilot's adaptation rates (e.g. 10: hot adaptation)",
    )
    p.add_argument("--points", type=int, default=9, help="cases per batched round")
    p.add_argument("--rounds", type=int, default=3, help="grid + bisection rounds")
    return p.parse_args()


if __name__ == "__main__":
    from pathlib import Path

    a = parse()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    overrides = [] if a.t_final is None else [f"run.t_final_s={a.t_final}"]
    cfg = load_config(CONFIG, overrides)
    rows, limit_h, evaluated = [], {}, []
    for _key, (label, section) in load_controllers(CONTROLLERS, keyed=True).items():
        t0 = time.perf_counter()
        if a.gamma_scale != 1.0:
            section, label = scaled(section, label, a.gamma_scale)
        found, flown = search(cfg, section, a.high, a.points, a.rounds)
        sat, div = found["saturation"], found["divergence"]
        batches = len(flown)
        row = {"controller": label}
        for name, s in found.items():
            row[f"{name}_limit"] = 100 * s.threshold
            row[f"{name}_bracket"] = f"{100 * s.bracket[0]:.4g}-{100 * s.bracket[1]:.4g}"
            row[f"{name}_beyond"] = (
                failure(flown, s.bracket[1]) if np.isfinite(s.bracket[1]) else ""
            )
        row["batches"] = batches
        rows.append(row)
        for name, s in found.items():
            evaluated += [
                {"controller": label, "criterion": name, "aero": float(m), "tolerated": bool(ok)}
                for m, ok in zip(s.magnitudes, s.tolerated, strict=True)
            ]
        print(
            f"{label}: no saturation up to aero +{100 * sat.threshold:.3g} % "
            f"(bracket {row['saturation_bracket']} %), no divergence up to "
            f"+{100 * div.threshold:.3g} % ({row['divergence_bracket']} %); "
            f"{batches} batches of {a.points} ({time.perf_counter() - t0:.0f} s)"
        )
        if np.isfinite(sat.threshold):
            r = fly_perturbed(with_controller(cfg, section), [{"aero": sat.threshold}], True)
            (limit_h[f"{label} (aero +{100 * sat.threshold:.3g} %)"],) = split_cases(r.history, 1)
    cols = {
        "controller": "Scheme",
        "saturation_limit": "no saturation up to aero + (%)",
        "saturation_bracket": "bracket (%)",
        "saturation_beyond": "just beyond",
        "divergence_limit": "no divergence up to aero + (%)",
        "divergence_bracket": "bracket (%) ",
        "divergence_beyond": "just beyond ",
    }
    text = write_table(rows, cols, out / "limits.md", out / "limits.csv")
    write_table(
        evaluated,
        {k: k for k in ("controller", "criterion", "aero", "tolerated")},
        out / "evaluated.md",
        out / "evaluated.csv",
    )
    fig, ax = plt.subplots(figsize=(8, 3.8))
    y = np.arange(len(rows))
    for dy, name, color in ((-0.18, "saturation", "tab:blue"), (0.18, "divergence", "tab:red")):
        vals = [r[f"{name}_limit"] for r in rows]
        ax.barh(y + dy, vals, height=0.34, color=color, label=f"no {name}")
    ax.set_yticks(y, [r["controller"] for r in rows], fontsize=8)
    ax.set_xlabel("Tolerated aerodynamic perturbation (+%)")
    ax.set_title("Aerodynamic perturbation tolerated on the ramp, flexible vehicle", fontsize=9)
    ax.grid(alpha=0.3, axis="x")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "tolerated_aero.png", dpi=110)
    plt.close(fig)
    panels = {k: PANELS[k] for k in ("error", "deflection", "rate", "slosh", "bending", "gains")}
    overlay_figures(limit_h, out, "at_limit", "Ramp, aero perturbed to each limit", panels)
    print(text)
