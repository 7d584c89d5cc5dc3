"""The tuning report: objectives before and after on the training and validation cases,
the tuned numbers, hyperparameter trajectories, and the gradient method against the
derivative-free baseline by closed-loop case evaluations spent."""

from __future__ import annotations

from pathlib import Path

import numpy as np

# Reported for every tuning, weighted or not: tracking and saturation.
KEY_TERMS = ("iae", "time_on_rate_limit", "time_on_position_limit", "rate_limit_excess")


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def _best_so_far(values) -> np.ndarray:
    v = np.array([np.inf if x is None else x for x in values], dtype=float)
    return np.minimum.accumulate(v)


_NOT_PARAMETERS = (
    "step",
    "start",
    "objective_smooth",
    "objective_exact",
    "accepted",
    "learning_rate",
    "step_scale",
    "evaluations",
)


def trajectories_figure(rows: list[dict], path: Path, start: int = 0) -> None:
    """Objective and tunables against the step, of one start (multi-start: the best)."""
    rows = [r for r in rows if r.get("start", 0) == start]
    params = [k for k in rows[0] if k not in _NOT_PARAMETERS and not k.startswith("term.")]
    from matplotlib.figure import Figure  # imported on use (import time)

    fig = Figure(figsize=(7, 2.0 * (len(params) + 1)))
    axes = fig.subplots(len(params) + 1, 1, sharex=True)
    axes = np.atleast_1d(axes)
    step = [r["step"] for r in rows]
    ok = np.array([r["accepted"] for r in rows])
    for key, style in (("objective_smooth", "-o"), ("objective_exact", "--")):
        v = np.array([r[key] for r in rows], dtype=float)
        axes[0].plot(np.array(step)[ok], v[ok], style, ms=3, label=key.replace("_", " "))
    if (~ok).any():
        axes[0].plot(
            np.array(step)[~ok],
            np.zeros((~ok).sum()) + np.nanmin([r["objective_smooth"] for r in rows]),
            "rx",
            label="rejected step",
        )
    axes[0].set_ylabel("objective")
    axes[0].legend(fontsize=7)
    for ax, key in zip(axes[1:], params, strict=True):
        ax.plot(step, [r[key] for r in rows], "-o", ms=3)
        ax.set_ylabel(key, fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("gradient step")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def baseline_figure(info: dict, path: Path) -> None:
    n = info["train_cases"]
    grad = info["gradient"]
    g = _best_so_far(grad["trace"])
    from matplotlib.figure import Figure  # imported on use (import time)

    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    ax.plot(
        _gradient_cases(info),
        g,
        "-o",
        ms=3,
        label=f"gradient ({_method(grad)}), one case = one forward+reverse solve",
    )
    b = info["baseline"]
    if b is not None:
        t = _best_so_far(b["trace"])
        ax.plot(
            n * np.arange(1, len(t) + 1),
            t,
            "-",
            label=f"{b['method'].replace('_', ' ')} (forward solves)",
        )
    ax.set_xlabel("closed-loop case evaluations")
    ax.set_ylabel("best training objective (smooth)")
    ax.set_xscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _gradient_cases(info: dict) -> np.ndarray:
    """Case evaluations spent by each point of the gradient trace."""
    g = info["gradient"]
    if "cases" in g:
        return np.asarray(g["cases"])
    return info["train_cases"] * np.arange(1, len(g["trace"]) + 1)


def _method(g: dict) -> str:
    """The gradient method in words."""
    name = g.get("method", "optax")
    text = "L-BFGS, zoom line search" if name == "lbfgs" else f"optax {name}"
    if g.get("accept"):
        a = g["accept"]
        text += (
            f", steps raising the exact objective by more than {a['max_increase']:g} "
            f"refused and retried x{a['shrink']:g} (up to {a['max_tries']} tries)"
        )
    if g.get("starts", 1) > 1:
        text += f", {g['starts']} starts flown as one batch (best: start {g['best_start']})"
    return text


def evaluations_to_reach(trace, target: float) -> int | None:
    """1-based index of the first evaluation whose best-so-far is <= ``target``."""
    best = _best_so_far(trace)
    hit = np.flatnonzero(best <= target)
    return int(hit[0]) + 1 if hit.size else None


def write_tuning_report(folder: Path, info: dict, rows: list[dict]) -> Path:
    trajectories_figure(
        rows, folder / "figures" / "trajectories.png", info["gradient"].get("best_start", 0)
    )
    baseline_figure(info, folder / "figures" / "baseline.png")
    t = info["tuning"]
    units = info["term_units"]
    weights = t["objective"]["weights"]
    agg = t["objective"]["aggregation"]
    lines = [
        f"# Tuning report: {t['tuning']['name']}",
        "",
        f"Base `{t['tuning']['base']}`"
        + (f", controller `{t['tuning']['controller']}`" if t["tuning"].get("controller") else "")
        + f"; {info['train_cases']} training cases (seed {t['train']['seed']}), "
        f"{info['validation_cases']} validation cases (seed {t['validation']['seed']}); "
        f"objective: {agg} over the cases of "
        + " + ".join(f"{w:g} x {k} ({units[k]})" for k, w in weights.items())
        + ("" if "margins" not in t["objective"] else " + margin penalty")
        + ("" if "stability_guard" not in t["objective"] else " + stability guard")
        + f"; gradient method: {_method(info['gradient'])}"
        + (
            ""
            if t["optimizer"]["name"] == "lbfgs"
            else f" (learning rate {t['optimizer']['learning_rate']:g})"
        )
        + ".",
        "",
        (
            "Objectives are re-scored with the exact metrics (the gradient used the smooth "
            "surrogates of the time-on-limit metrics)."
            if info.get("surrogates", True)
            else "Objectives are the loop's exact metrics (no surrogates: the time-on-limit "
            "terms are not used by the gradient)."
        ),
        "",
        "| | train before | train after | validation before | validation after |",
        "|---|---|---|---|---|",
    ]
    b, a = info["before"], info["after"]

    def row(label, get, splits=("train", "validation")):
        cells = [_fmt(get(x[split])) for split in splits for x in (b, a)]
        return f"| {label} | " + " | ".join(cells) + " |"

    lines.append(row("objective", lambda s: s["objective"]))
    for k in dict.fromkeys([*weights, *info.get("key_terms", KEY_TERMS)]):
        lines.append(row(f"mean {k} ({units[k]})", lambda s, k=k: s["terms"][k]))
    lines.append(row("diverged (fraction)", lambda s: s["diverged_fraction"]))
    if "margins" in t["objective"]:
        lines.append(row("margin penalty", lambda s: s["margin_penalty"], ("train",)) + " | |")
    lines += ["", "| tunable | start | tuned | meaning |", "|---|---|---|---|"]
    section = info.get("config_section", "controller")
    for name, meaning in info["tunables"].items():
        key = info["config_keys"][name]
        start, tuned = _fmt(info["start"][key]), _fmt(info["tuned"][key])
        label = key if "." in key else f"{section}.{key}"  # a dotted key is from the top
        lines.append(f"| {label} | {start} | {tuned} | {meaning} |")
    by = info.get("tuned_by")
    if by is not None and by == t["baseline"]["method"] and t["optimizer"]["steps"] == 0:
        lines += ["", f"Tuned by the derivative-free {by.replace('_', ' ')} (optimizer.steps = 0)."]
    g = info["gradient"]
    lines += [
        "",
        f"Gradient run: {g['steps']} steps ({g['rejected_steps']} rejected), "
        f"{g['case_evaluations']} case evaluations (forward + reverse), "
        f"{info['timings']['gradient_s']:.1f} s; {info['compiles']} compilations in all.",
        "",
    ]
    checks = info.get("gradient_check") or {}
    if any(c["directions"] for c in checks.values()):
        lines += [
            "Gradient check (the gradient along a unit direction d against the central "
            f"difference of step {next(iter(checks.values()))['step']} in the unconstrained "
            "parameters; the error is their difference over abs(g)):",
            "",
            "| point | direction | gradient . d | central difference | error / abs(g) |",
            "|---|---|---|---|---|",
        ]
        for where, c in checks.items():
            for r in c["directions"]:
                lines.append(
                    f"| {where} | {r['name']} | {r['gradient']:.4g} | {r['difference']:.4g} "
                    f"| {r['error']:.2g} |"
                )
        lines.append("")
    stab = info.get("stability")
    if stab:
        lines += [
            f"Stability guard: least-damped frozen-time closed-loop pole "
            f"{stab['start']['worst_pole']:.4g} 1/s at the start, "
            f"{stab['tuned']['worst_pole']:.4g} 1/s tuned (guard {stab['start']['guard']:.3g} "
            f"-> {stab['tuned']['guard']:.3g}).",
            "",
        ]
    sel = info.get("selection")
    if sel:
        lines += [
            f"Selection on {sel['cases']} held-out cases (seed {sel['seed']}; neither training "
            f"nor validation cases): step {sel['chosen_step']} is the tuned point.",
            "",
            "| step | training objective (smooth) | selection objective | diverged (fraction) |",
            "|---|---|---|---|",
        ]
        for c in sel["candidates"]:
            mark = " (chosen)" if c["chosen"] else ""
            lines.append(
                f"| {c['step']}{mark} | {c['train']:.4g} | {c['selection']:.4g} "
                f"| {c['diverged']:.3g} |"
            )
        lines.append("")
    lines += [
        "![hyperparameter trajectories](figures/trajectories.png)",
        "",
    ]
    base = info["baseline"]
    if base is not None:
        best_b = base["best_smooth"]
        reach = evaluations_to_reach(g["trace"], best_b)
        reach_txt = (
            f"the gradient method reached it after {int(_gradient_cases(info)[reach - 1])} "
            "case evaluations"
            if reach
            else "the gradient method did not reach it"
            if g["steps"] > 0
            else "no gradient steps were taken (optimizer.steps = 0)"
        )
        how = ""
        if base["method"] == "cmaes":
            how = (
                f", population {base['population']}, sigma {base['sigma']:g}, each generation "
                "flown as one batch"
            )
        lines += [
            f"Derivative-free baseline ({base['method'].replace('_', ' ')}{how}): "
            f"{base['evaluations']} "
            f"objective evaluations = {base['case_evaluations']} case evaluations (forward only), "
            f"{info['timings']['baseline_s']:.1f} s; best training objective (smooth) "
            f"{best_b:.4g} against the gradient method's "
            f"{np.nanmin([x for x in g['trace'] if x is not None]):.4g}; {reach_txt}. Re-scored "
            f"exactly: train {base['train']['objective']:.4g}, validation "
            f"{base['validation']['objective']:.4g}.",
            "",
            "![objective against case evaluations](figures/baseline.png)",
            "",
        ]
    path = folder / "report.md"
    path.write_text("\n".join(lines))
    return path
