"""``jaxfc tune CONFIG``: tune an autopilot and write its tuning folder.

::

    <out>/<name>/
        tuned.toml          the tuned run config (``jaxfc run tuned.toml`` flies it)
        study.toml          the validation dispersion as a study of the tuned config
                            (``jaxfc mc study.toml``)
        tuning.json         resolved tuning config, hash, versions, wall times, compiles,
                            objectives before/after (train and validation), baseline
        history.csv         per step (and per start): objective (smooth and exact),
                            accepted, learning rate, step scale (backtracking),
                            evaluations (L-BFGS line search), every tunable (config
                            units), every weighted term
        baseline.csv        the derivative-free baseline's evaluations (CMA-ES: with
                            their generation)
        report.md           the tuning report
        figures/trajectories.png, figures/baseline.png

Like a run folder (:mod:`jaxfc.studies`), it is written under a temporary name and
renamed when complete.

What happens: the base loop, the tunables and the objective make a
:class:`~jaxfc.tuning.TuningProblem` (two compiles: gradient and forward);
the start is scored on the training and validation cases; the optax loop runs with a
progress bar showing the objective and its parts; the best iterate is re-scored with
the exact metrics on both sets; the derivative-free baseline minimises the same
training objective over the same parameters with (by default) the same budget of
closed-loop case evaluations.

The gradient method is ``optimizer.name``: an optax first-order optimiser (with
``optimizer.accept``: backtracking step acceptance), or ``"lbfgs"`` (optax L-BFGS with
its zoom line search); ``optimizer.starts > 1`` flies that many starting points in
lockstep as one batch and keeps the best. The baseline ``"cmaes"`` flies each
generation as one batch (:mod:`jaxfc.tuning`).
"""

from __future__ import annotations

import csv
import hashlib
import json
import time
import warnings
from pathlib import Path

import jax
import numpy as np
import tomli_w
from jax.flatten_util import ravel_pytree
from tqdm import tqdm

from .. import config as C
from ..studies import _study_config as S
from ..studies._runner import atomic_folder, package_versions
from ._config import TuneConfig, load_tuning
from ._kinds import PITCH_TUNING, tuning_kind_of
from ._objective import MARGIN_KEYS, MarginRequirement, Objective, StabilityGuard
from ._optimise import (
    Acceptance,
    cmaes,
    gradient_check,
    lbfgs,
    nelder_mead,
    optimise,
    optimise_starts,
    random_search,
    spread_starts,
)
from ._parameters import Bounds, ParameterSpace
from ._problem import TuningProblem, dispersed_cases
from ._selection import select_on_held_out

CHECK_TOLERANCE = 0.1  # gradient check: largest error (fraction of |g|) without a warning


class GradientCheckWarning(UserWarning):
    """The gradient disagrees with the objective's central differences
    (:func:`~jaxfc.tuning.gradient_check`, beyond :data:`CHECK_TOLERANCE`)."""


def build_problem(cfg: TuneConfig, base, study: S.StudyConfig):
    """``(problem, validation cases)`` of a validated tuning config; ``base`` a run or a
    landing config (:func:`load_tuning`)."""
    kind = tuning_kind_of(base)
    loop = kind.build(cfg, base)
    names = tuple(cfg.tunables)
    bounds = []
    for n in names:
        b, scale = cfg.tunables[n], kind.tunables[n].scale
        bounds.append(
            Bounds(
                None if b.lower is None else b.lower * scale,
                None if b.upper is None else b.upper * scale,
            )
        )
    space = ParameterSpace(
        names,
        tuple(bounds),
        kind.design_time(base),
        kind.name,
        kind.tied(cfg, base),
        kind.redesign(cfg, base),
        cfg.tunables["theta_max"].floor_load if "theta_max" in cfg.tunables else None,
    )
    o = cfg.objective
    margins = None
    if o.margins is not None:
        m = o.margins
        margins = MarginRequirement(
            tuple(m.times_s),
            m.min_upper_gain_margin_db,
            m.min_lower_gain_margin_db,
            m.min_phase_margin_deg,
            m.weight,
        )
    guard = None
    if o.stability_guard is not None:
        g = o.stability_guard
        guard = StabilityGuard(tuple(g.times_s), g.min_decay_rate_per_s, g.width_per_s, g.weight)
    objective = Objective(
        dict(o.weights),
        o.aggregation,
        o.k,
        o.alpha,
        o.divergence_penalty,
        margins,
        o.smoothing_band,
        guard,
        kind.name,
        o.surrogate,
        o.cvar_width,
    )
    spec = S.build_spec(study, kind.name) if study.dispersions else None
    train = dispersed_cases(spec, cfg.train.seed, cfg.train.cases, loop)
    validation = dispersed_cases(spec, cfg.validation.seed, cfg.validation.cases, loop)
    t_final, dt, solver = kind.horizon(base)
    opt = cfg.optimizer
    if opt.block_frames is not None:
        frames = round(t_final / loop.sample_period)
        if frames % opt.block_frames:
            raise C.ConfigError(
                f"optimizer.block_frames = {opt.block_frames}: must divide the flight's "
                f"{frames} autopilot frames (t_final = {t_final} s at "
                f"{loop.sample_period} s)"
            )
    problem = TuningProblem(
        loop,
        space,
        objective,
        train,
        t_final,
        dt,
        solver,
        gradient=opt.gradient,
        block=opt.block_frames,
    )
    return problem, validation


def selection_cases(cfg: TuneConfig, base, study: S.StudyConfig, problem: TuningProblem):
    """The held-out selection cases of ``cfg`` (``[selection]``), drawn as the training
    and validation cases are, or ``None`` when ``selection.cases = 0``."""
    if not cfg.selection.cases:
        return None
    spec = S.build_spec(study, tuning_kind_of(base).name) if study.dispersions else None
    return dispersed_cases(spec, cfg.selection.seed, cfg.selection.cases, problem.loop)


def tuned_config(
    base, space: ParameterSpace, z, name: str, controller: str | None = None, loop=None
):
    """The base config with the tuned numbers, validated: a run config with them in its
    ``[controller]`` section, or a landing config with them in ``[controllers.<law>]`` of
    the update law ``controller`` (``tuning.controller``). ``loop``: the base closed loop
    (built from ``base`` when needed and not given; see
    :meth:`~jaxfc.tuning.ParameterSpace.config_values`)."""
    return tuning_kind_of(base).tuned_config(base, space, z, name, controller, loop)


def _summary(e: dict) -> dict:
    return {
        "objective": e["exact"],
        "objective_smooth": e["smooth"],
        "margin_penalty": e["margin_penalty"],
        "diverged_fraction": e["diverged"],
        "terms": e["terms"],
        "margins": np.asarray(e["margins"]).tolist(),
    }


def _history_rows(space, loop, history, weights) -> list[dict]:
    rows = []
    for h in history:
        aux = h["aux"] if isinstance(h["aux"], dict) else {}
        row = {
            "step": h["step"],
            "start": h.get("start", 0),
            "objective_smooth": h["value"],
            "objective_exact": float(aux.get("exact", np.nan)),
            "accepted": h["accepted"],
            "learning_rate": h["learning_rate"],
            "step_scale": h.get("step_scale", 1.0),
            "evaluations": h.get("evaluations", 1),
        }
        for key, v in space.config_values(h["z"], loop).items():
            for i, x in enumerate(np.atleast_1d(v)):
                row[key if np.ndim(v) == 0 else f"{key}[{i}]"] = x
        for term in weights:
            row[f"term.{term}"] = float(aux.get("terms", {}).get(term, np.nan))
        rows.append(row)
    return rows


def _write_csv(rows: list[dict], path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _baseline(cfg: TuneConfig, problem: TuningProblem, z0, budget_cases: int):
    """Run the configured derivative-free baseline; ``(z_best, trace, wall time)``."""
    b = cfg.baseline
    evaluations = b.evaluations or max(1, budget_cases // problem.train.size)
    t0 = time.perf_counter()
    if b.method == "cmaes":
        population, sigma = _cmaes_settings(cfg, z0)
        z, trace = cmaes(problem.smooth_values, z0, evaluations, population, sigma, b.seed)
    elif b.method == "nelder_mead":
        z, trace = nelder_mead(problem.smooth_value, z0, evaluations, b.initial_step)
    else:
        key = jax.random.key(b.seed)
        z, trace = random_search(problem.smooth_value, z0, evaluations, key, b.initial_step)
    return z, trace, time.perf_counter() - t0


def _cmaes_settings(cfg: TuneConfig, z0) -> tuple[int, float]:
    """CMA-ES population (pycma's default ``4 + floor(3 ln N)`` unless given) and sigma."""
    b = cfg.baseline
    size = sum(int(np.size(v)) for v in jax.tree_util.tree_leaves(z0))
    population = b.population or 4 + int(np.floor(3 * np.log(size)))
    return population, b.sigma or b.initial_step


def _run_gradient(cfg: TuneConfig, problem: TuningProblem, z0, callback):
    """The configured gradient method: ``(z_best, history of the best start, all entries,
    info)``; ``info["cases"]`` the case evaluations spent by each trace point."""
    o, n = cfg.optimizer, problem.train.size
    accept = None
    if o.accept is not None:
        accept = Acceptance(o.accept.max_increase, o.accept.shrink, o.accept.max_tries)
    info = {"method": o.name, "starts": o.starts, "best_start": 0}
    if accept is not None:
        info["accept"] = o.accept.model_dump()
    if o.steps == 0:  # the start only, without a derivative (derivative-free tunings)
        scored = problem.evaluate(z0)  # the forward program, compiled once for all scores
        entry = {
            "step": 0,
            "value": scored["smooth"],
            "accepted": True,
            "learning_rate": o.learning_rate,
            "step_scale": 1.0,
            "z": z0,
            "aux": scored,
        }
        info["cases"], info["trace"] = [n], [entry["value"]]
        return z0, [entry], [entry], info
    if o.name == "lbfgs":
        z, history = lbfgs(
            problem.value_and_grad,
            z0,
            o.steps,
            o.memory_size,
            o.max_linesearch_steps,
            o.patience,
            o.min_improvement,
            callback,
        )
        info["cases"] = (n * np.cumsum([h["evaluations"] for h in history])).tolist()
        info["trace"] = [h["value"] if h["accepted"] else None for h in history]
        return z, history, history, info
    if o.starts == 1:
        z, history = optimise(
            problem.value_and_grad,
            z0,
            o.steps,
            o.name,
            o.learning_rate,
            o.lr_decay,
            o.patience,
            o.min_improvement,
            callback=callback,
            accept=accept,
        )
        info["cases"] = [n * (i + 1) for i in range(len(history))]
        info["trace"] = [h["value"] if h["accepted"] else None for h in history]
        return z, history, history, info
    zs = spread_starts(z0, o.starts, o.start_spread, jax.random.key(o.seed))
    z, best, histories = optimise_starts(
        problem.value_and_grad_population,
        zs,
        o.steps,
        o.name,
        o.learning_rate,
        o.lr_decay,
        o.patience,
        o.min_improvement,
        callback=lambda entries: (
            callback(min(entries, key=lambda e: e["value"])) if entries else None
        ),
        accept=accept,
    )
    steps = max(len(h) for h in histories)
    trace = []
    for k in range(steps):
        ok = [h[k]["value"] for h in histories if k < len(h) and h[k]["accepted"]]
        trace.append(min(ok) if ok else None)
    info["best_start"] = best
    info["start_points"] = [
        problem.space.config_values(_at(zs, s), problem.loop) for s in range(o.starts)
    ]
    info["cases"] = [n * o.starts * (k + 1) for k in range(steps)]
    info["trace"] = trace
    everything = [e for h in histories for e in h]
    return z, histories[best], everything, info


def _at(tree, i):
    return jax.tree_util.tree_map(lambda x: x[i], tree)


def _check_gradient(cfg: TuneConfig, problem: TuningProblem, z, where: str) -> dict:
    """:func:`gradient_check` of the training objective at ``z``; warns when the gradient
    disagrees with the central differences by more than :data:`CHECK_TOLERANCE`."""
    check = gradient_check(problem.value_and_grad, problem.smooth_value, z)
    if check["worst_error"] is not None and check["worst_error"] > CHECK_TOLERANCE:
        o = cfg.objective
        if o.surrogate == "band":
            cause = (
                "A smooth surrogate whose band the integration step does not resolve does this "
                f"(objective.smoothing_band = {o.smoothing_band}; objective.surrogate = "
                "'crossing' needs no band; docs/tuning.md)"
            )
        else:
            cause = (
                "An objective rough on the check's scale does this, e.g. where limits are "
                "touched and left (objective.surrogate = 'crossing'; docs/tuning.md)"
            )
        warnings.warn(
            f"tuning {cfg.tuning.name}: at the {where} the gradient disagrees with the "
            f"objective's central differences by {check['worst_error']:.0%} of its norm "
            f"(more than {CHECK_TOLERANCE:.0%}): its descent directions may not descend. " + cause,
            GradientCheckWarning,
            stacklevel=3,
        )
    return check


def run_tuning(path, out_root="tuning", overrides=None, progress: bool = True) -> Path:
    """Tune as the tuning file at ``path`` says; returns the tuning folder."""
    from ._report import write_tuning_report

    cfg, base, study = load_tuning(path, overrides)
    t_start = time.perf_counter()
    problem, validation = build_problem(cfg, base, study)
    space, weights = problem.space, cfg.objective.weights
    # Strongly typed, as every later iterate is (a weakly typed start compiles twice).
    flat, unravel = ravel_pytree(space.initial(problem.loop))
    z0 = unravel(flat)
    timings = {}

    t0 = time.perf_counter()
    before = {"train": problem.evaluate(z0), "validation": problem.evaluate(z0, validation)}
    timings["score_start_s"] = time.perf_counter() - t0

    checks = {}
    if cfg.optimizer.steps > 0 and cfg.optimizer.gradient_check:
        t0 = time.perf_counter()
        checks["start"] = _check_gradient(cfg, problem, z0, "start")
        timings["gradient_check_s"] = time.perf_counter() - t0

    bar = tqdm(
        total=cfg.optimizer.steps, desc=f"tune {cfg.tuning.name}", unit="step", disable=not progress
    )

    def show(entry):
        aux = entry["aux"] if isinstance(entry["aux"], dict) else {}
        terms = aux.get("terms", {})
        parts = {k: f"{float(terms[k]):.3g}" for k in weights if k in terms}
        if "margin_penalty" in aux and (
            cfg.objective.margins is not None or cfg.objective.stability_guard is not None
        ):
            parts["margins"] = f"{float(aux['margin_penalty']):.3g}"
        bar.set_postfix(J=f"{entry['value']:.4g}", ok=entry["accepted"], **parts)
        bar.update(1)

    t0 = time.perf_counter()
    cases_start = problem.case_evaluations
    z_best, history, entries, gradient = _run_gradient(cfg, problem, z0, show)
    bar.close()
    timings["gradient_s"] = time.perf_counter() - t0
    gradient_cases = problem.case_evaluations - cases_start

    selection = None
    held_out = selection_cases(cfg, base, study, problem)
    if held_out is not None:
        t0 = time.perf_counter()
        chosen, rows = select_on_held_out(
            history, lambda z: problem.evaluate(z, held_out), cfg.selection.candidates
        )
        z_best = history[chosen]["z"]
        selection = {
            "seed": cfg.selection.seed,
            "cases": held_out.size,
            "chosen_step": history[chosen]["step"],
            "candidates": [
                {k: v for k, v in r.items() if k != "index"}
                | {"config_values": space.config_values(history[r["index"]]["z"], problem.loop)}
                for r in rows
            ],
        }
        timings["selection_s"] = time.perf_counter() - t0

    if checks:
        t0 = time.perf_counter()
        checks["tuned"] = _check_gradient(cfg, problem, z_best, "tuned point")
        timings["gradient_check_s"] += time.perf_counter() - t0

    t0 = time.perf_counter()
    after = {"train": problem.evaluate(z_best), "validation": problem.evaluate(z_best, validation)}
    timings["score_end_s"] = time.perf_counter() - t0

    baseline = None
    if cfg.baseline.method != "none":
        z_b, trace, seconds = _baseline(cfg, problem, z0, gradient_cases)
        timings["baseline_s"] = seconds
        scored = {"train": problem.evaluate(z_b), "validation": problem.evaluate(z_b, validation)}
        baseline = {
            "method": cfg.baseline.method,
            **(
                dict(zip(("population", "sigma"), _cmaes_settings(cfg, z0), strict=True))
                if cfg.baseline.method == "cmaes"
                else {}
            ),
            "evaluations": len(trace),
            "case_evaluations": len(trace) * problem.train.size,
            "trace": trace,
            "best_smooth": float(np.min(trace)),
            "train": _summary(scored["train"]),
            "validation": _summary(scored["validation"]),
            "config_values": space.config_values(z_b, problem.loop),
        }
        if cfg.optimizer.steps == 0:  # a derivative-free tuning: its best is the tuned one
            z_best, after = z_b, scored
    timings["total_s"] = time.perf_counter() - t_start

    kind = tuning_kind_of(base)
    tuned = tuned_config(
        base, space, z_best, f"{cfg.tuning.name}-tuned", cfg.tuning.controller, problem.loop
    )
    info = {
        "hash": hashlib.sha256(json.dumps(cfg.to_dict(), sort_keys=True).encode()).hexdigest()[:16],
        "tuning": cfg.to_dict(),
        "loop_kind": kind.name,
        "base_config_hash": kind.loop.base_hash(base),
        "tunables": {n: space.table[n].description for n in space.names},
        "config_section": kind.section(cfg),
        "config_keys": {n: space.table[n].config_key for n in space.names},
        "start": space.config_values(z0, problem.loop),
        "tuned": space.config_values(z_best, problem.loop),
        "tuned_by": (
            cfg.baseline.method
            if cfg.optimizer.steps == 0 and baseline is not None
            else cfg.optimizer.name
        ),
        "train_cases": problem.train.size,
        "validation_cases": validation.size,
        "before": {k: _summary(v) for k, v in before.items()},
        "after": {k: _summary(v) for k, v in after.items()},
        "gradient": {
            "steps": len(history) - 1,
            "rejected_steps": sum(not h["accepted"] for h in entries if h["step"] > 0),
            "case_evaluations": gradient_cases,
            **gradient,
        },
        "gradient_check": checks or None,
        "stability": (
            {"start": problem.stability(z0), "tuned": problem.stability(z_best)}
            if problem.objective.stability is not None
            else None
        ),
        "baseline": baseline,
        "selection": selection,
        "compiles": problem.traces,
        "timings": timings,
        "margin_columns": list(MARGIN_KEYS),
        "term_units": dict(kind.terms.units),
        "key_terms": [k for k in kind.key_terms if k in kind.terms.units],
        "surrogates": bool(kind.terms.smooth),
        "versions": package_versions(),
    }
    return _write_folder(
        Path(out_root),
        cfg,
        base,
        study,
        tuned,
        info,
        _history_rows(space, problem.loop, entries, weights),
        write_tuning_report,
    )


def validation_study(cfg: TuneConfig, study: S.StudyConfig, kind=PITCH_TUNING) -> dict:
    """The ``study.toml`` of a tuning folder: the tuned config (``tuned.toml``) flown on
    the tuning's validation cases, as a Monte Carlo study."""
    d = study.to_dict()
    d["study"] = {
        **kind.study_section(cfg),
        "name": f"{cfg.tuning.name}-tuned-validation",
        "base": "tuned.toml",
        "cases": cfg.validation.cases,
        "chunk_size": min(256, cfg.validation.cases),
        "seed": cfg.validation.seed,
        "sampling": d["study"].get("sampling", "random"),
    }
    return d


def _write_folder(out_root, cfg, base, study, tuned, info, rows, report) -> Path:
    out_root.mkdir(parents=True, exist_ok=True)
    final = out_root / cfg.tuning.name
    with atomic_folder(final) as tmp:
        kind = tuning_kind_of(base)
        (tmp / "tuned.toml").write_text(tomli_w.dumps(kind.portable(tuned)))
        (tmp / "study.toml").write_text(tomli_w.dumps(validation_study(cfg, study, kind)))
        (tmp / "tuning.json").write_text(json.dumps(info, indent=2))
        _write_csv(rows, tmp / "history.csv")
        if info["baseline"] is not None:
            b = info["baseline"]
            per = b.get("population")
            _write_csv(
                [
                    {"evaluation": i + 1, "objective_smooth": v}
                    | ({"generation": i // per + 1} if per else {})
                    for i, v in enumerate(b["trace"])
                ],
                tmp / "baseline.csv",
            )
        (tmp / "figures").mkdir()
        report(tmp, info, rows)
    return final
