"""``jaxfc tune CONFIG``: tune an autopilot and write its tuning folder.

::

    <out>/<name>/
        tuned.toml          the tuned run config (``jaxfc run tuned.toml`` flies it)
        study.toml          the validation dispersion as a study of the tuned config
                            (``jaxfc mc study.toml``)
        tuning.json         resolved tuning config, hash, versions, wall times, compiles,
                            objectives before/after (train and validation), baseline
        history.csv         per step: objective (smooth and exact), accepted, learning
                            rate, every tunable (config units), every weighted term
        baseline.csv        the derivative-free baseline's evaluations
        report.md           the tuning report
        figures/trajectories.png, figures/baseline.png

Like a run folder (:mod:`jaxfc.runner`), it is written under a temporary name and
renamed when complete.

What happens: the base loop, the tunables and the objective make a
:class:`~jaxfc.tuning.problem.TuningProblem` (two compiles: gradient and forward);
the start is scored on the training and validation cases; the optax loop runs with a
progress bar showing the objective and its parts; the best iterate is re-scored with
the exact metrics on both sets; the derivative-free baseline minimises the same
training objective over the same parameters with (by default) the same budget of
closed-loop case evaluations.
"""

from __future__ import annotations

import csv
import hashlib
import json
import time
from pathlib import Path

import jax
import numpy as np
import tomli_w
from tqdm import tqdm

from .. import config as C
from .. import study_config as S
from ..build import build_closed_loop
from ..runner import atomic_folder, package_versions
from ..tune_config import TuneConfig, load_tuning
from .objective import MARGIN_KEYS, TERMS, MarginRequirement, Objective
from .optimise import nelder_mead, optimise, random_search
from .parameters import TUNABLES, Bounds, ParameterSpace
from .problem import TuningProblem, dispersed_cases

__all__ = ["build_problem", "run_tuning", "tuned_config"]


def build_problem(cfg: TuneConfig, base: C.RunConfig, study: S.StudyConfig):
    """``(problem, validation cases)`` of a validated tuning config."""
    loop = build_closed_loop(base)
    names = tuple(cfg.tunables)
    bounds = []
    for n in names:
        b, scale = cfg.tunables[n], TUNABLES[n].scale
        bounds.append(
            Bounds(
                None if b.lower is None else b.lower * scale,
                None if b.upper is None else b.upper * scale,
            )
        )
    space = ParameterSpace(names, tuple(bounds), base.controller.design_time_s)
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
    objective = Objective(
        dict(o.weights),
        o.aggregation,
        o.k,
        o.alpha,
        o.divergence_penalty,
        margins,
        o.smoothing_band,
    )
    spec = S.build_spec(study) if study.dispersions else None
    train = dispersed_cases(spec, cfg.train.seed, cfg.train.cases)
    validation = dispersed_cases(spec, cfg.validation.seed, cfg.validation.cases)
    run = base.run
    opt = cfg.optimizer
    if opt.block_frames is not None:
        frames = round(run.t_final_s / loop.sample_period)
        if frames % opt.block_frames:
            raise C.ConfigError(
                f"optimizer.block_frames = {opt.block_frames}: must divide the flight's "
                f"{frames} autopilot frames (run.t_final_s = {run.t_final_s} s at "
                f"{loop.sample_period} s)"
            )
    problem = TuningProblem(
        loop,
        space,
        objective,
        train,
        run.t_final_s,
        run.dt_s,
        run.solver,
        gradient=opt.gradient,
        block=opt.block_frames,
    )
    return problem, validation


def _portable(d: dict) -> dict:
    """A config dict whose vehicle file is named as the project names it (no machine path)."""
    f = Path(d["vehicle"]["file"])
    if f.parent.resolve() == (C.PROJECT_CONFIGS / "vehicles").resolve():
        d["vehicle"]["file"] = f.stem
    return d


def tuned_config(base: C.RunConfig, space: ParameterSpace, z, name: str) -> C.RunConfig:
    """The base run config with the tuned numbers in its controller section, validated."""
    d = base.to_dict()
    d["controller"].update(space.config_values(z))
    d["run"]["name"] = name
    d["run"]["save_history"] = True
    return C.parse_config(d, source=f"tuned {name}")


def _summary(e: dict) -> dict:
    return {
        "objective": e["exact"],
        "objective_smooth": e["smooth"],
        "margin_penalty": e["margin_penalty"],
        "diverged_fraction": e["diverged"],
        "terms": e["terms"],
        "margins": np.asarray(e["margins"]).tolist(),
    }


def _history_rows(space, history, weights) -> list[dict]:
    rows = []
    for h in history:
        row = {
            "step": h["step"],
            "objective_smooth": h["value"],
            "objective_exact": float(h["aux"]["exact"]),
            "accepted": h["accepted"],
            "learning_rate": h["learning_rate"],
        }
        for key, v in space.config_values(h["z"]).items():
            for i, x in enumerate(np.atleast_1d(v)):
                row[key if np.ndim(v) == 0 else f"{key}[{i}]"] = x
        for term in weights:
            row[f"term.{term}"] = float(h["aux"]["terms"][term])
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
    if b.method == "nelder_mead":
        z, trace = nelder_mead(problem.smooth_value, z0, evaluations, b.initial_step)
    else:
        key = jax.random.key(b.seed)
        z, trace = random_search(problem.smooth_value, z0, evaluations, key, b.initial_step)
    return z, trace, time.perf_counter() - t0


def run_tuning(path, out_root="tuning", overrides=None, progress: bool = True) -> Path:
    """Tune as the tuning file at ``path`` says; returns the tuning folder."""
    from .report import write_tuning_report

    cfg, base, study = load_tuning(path, overrides)
    t_start = time.perf_counter()
    problem, validation = build_problem(cfg, base, study)
    space, weights = problem.space, cfg.objective.weights
    z0 = space.initial(problem.loop)
    timings = {}

    t0 = time.perf_counter()
    before = {"train": problem.evaluate(z0), "validation": problem.evaluate(z0, validation)}
    timings["score_start_s"] = time.perf_counter() - t0

    bar = tqdm(
        total=cfg.optimizer.steps, desc=f"tune {cfg.tuning.name}", unit="step", disable=not progress
    )

    def show(entry):
        aux = entry["aux"]
        parts = {k: f"{float(aux['terms'][k]):.3g}" for k in weights}
        if cfg.objective.margins is not None:
            parts["margins"] = f"{float(aux['margin_penalty']):.3g}"
        bar.set_postfix(J=f"{entry['value']:.4g}", ok=entry["accepted"], **parts)
        bar.update(1)

    t0 = time.perf_counter()
    cases_start = problem.case_evaluations
    o = cfg.optimizer
    z_best, history = optimise(
        problem.value_and_grad,
        z0,
        o.steps,
        o.name,
        o.learning_rate,
        o.lr_decay,
        o.patience,
        o.min_improvement,
        callback=show,
    )
    bar.close()
    timings["gradient_s"] = time.perf_counter() - t0
    gradient_cases = problem.case_evaluations - cases_start

    t0 = time.perf_counter()
    after = {"train": problem.evaluate(z_best), "validation": problem.evaluate(z_best, validation)}
    timings["score_end_s"] = time.perf_counter() - t0

    baseline = None
    if cfg.baseline.method != "none":
        z_b, trace, seconds = _baseline(cfg, problem, z0, gradient_cases)
        timings["baseline_s"] = seconds
        baseline = {
            "method": cfg.baseline.method,
            "evaluations": len(trace),
            "case_evaluations": len(trace) * problem.train.size,
            "trace": trace,
            "best_smooth": float(np.min(trace)),
            "train": _summary(problem.evaluate(z_b)),
            "validation": _summary(problem.evaluate(z_b, validation)),
            "config_values": space.config_values(z_b),
        }
    timings["total_s"] = time.perf_counter() - t_start

    tuned = tuned_config(base, space, z_best, f"{cfg.tuning.name}-tuned")
    info = {
        "hash": hashlib.sha256(json.dumps(cfg.to_dict(), sort_keys=True).encode()).hexdigest()[:16],
        "tuning": cfg.to_dict(),
        "base_config_hash": C.config_hash(base),
        "tunables": {n: TUNABLES[n].description for n in space.names},
        "start": space.config_values(z0),
        "tuned": space.config_values(z_best),
        "train_cases": problem.train.size,
        "validation_cases": validation.size,
        "before": {k: _summary(v) for k, v in before.items()},
        "after": {k: _summary(v) for k, v in after.items()},
        "gradient": {
            "steps": len(history) - 1,
            "rejected_steps": sum(not h["accepted"] for h in history),
            "case_evaluations": gradient_cases,
            "trace": [h["value"] if h["accepted"] else None for h in history],
        },
        "baseline": baseline,
        "compiles": problem.traces,
        "timings": timings,
        "margin_columns": list(MARGIN_KEYS),
        "term_units": {k: TERMS[k] for k in TERMS},
        "versions": package_versions(),
    }
    return _write_folder(
        Path(out_root),
        cfg,
        base,
        study,
        tuned,
        info,
        _history_rows(space, history, weights),
        write_tuning_report,
    )


def _study_toml(cfg: TuneConfig, study: S.StudyConfig) -> dict:
    d = study.to_dict()
    d["study"] = {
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
        (tmp / "tuned.toml").write_text(tomli_w.dumps(_portable(tuned.to_dict())))
        (tmp / "study.toml").write_text(tomli_w.dumps(_study_toml(cfg, study)))
        (tmp / "tuning.json").write_text(json.dumps(info, indent=2))
        _write_csv(rows, tmp / "history.csv")
        if info["baseline"] is not None:
            _write_csv(
                [
                    {"evaluation": i + 1, "objective_smooth": v}
                    for i, v in enumerate(info["baseline"]["trace"])
                ],
                tmp / "baseline.csv",
            )
        (tmp / "figures").mkdir()
        report(tmp, info, rows)
    return final
