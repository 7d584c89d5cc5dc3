"""Re-fly one case of a Monte Carlo study with full time histories and figures.

The case is rebuilt from the study folder alone (``study.json`` holds the resolved
study, base run and controllers), flown through the same batched code path as in the
study, and written as a run folder under ``<study>/reruns/``; its metrics are compared
with the stored ones.

The metrics come from the study's own chunk program, flying the case's whole chunk as the
study flew it (its chunk size, sharded over this machine's devices as a study shards it):
the float32 rounding depends on the batch width per device (a case alone and in a wide
chunk differ in the fifth digit), so the case is flown at the width it was stored from
and its metrics equal the stored ones bit for bit (:func:`reproduction_summary` says
whether they did); the time histories come from a second flight of the case by
the same code with recording switched on, a different compiled program whose metrics
agree with the first to float32 rounding (XLA may fuse, and so round, the two programs
differently).

A study with ``[study.margins]`` has its margin columns re-read too: the chunk program
that re-flies the case keeps its frozen loops at the margin times, as the study's did,
and their margins are compared with the stored columns like the loop's metrics (a
``nan``, a case lost before the time or an unstable frozen loop, equals a stored
``nan``).

The stored chunk that holds the case is verified first (:mod:`jaxfc.studies`): if it is
damaged (truncated, changed, copied in from another study), the rerun is refused with a
:class:`~jaxfc.studies.StoreError` naming it, rather than compared with numbers that are
not the study's; ``--resume`` repairs it. Other chunks are not read.

A launch-vehicle case is written as a run folder (:func:`jaxfc.studies.write_run_folder`,
with its figures); a landing case (:mod:`jaxfc.studies`) as a folder
``reruns/case<N>-<controller>/`` holding ``run.json`` (study, case, controller, sampled
parameters), ``metrics.json`` (the loop's declared metrics in report units, with their
units) and ``history.npz`` (the per-frame histories, SI).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np

from .. import config as C
from ..loops._pitch_metrics import to_report_units
from ..sim._simulate import SimulationResult
from . import _study_config as S
from ._comparisons import with_controller
from ._frozen_margins import margin_names, study_margin_times
from ._loop_kinds import KINDS, PITCH
from ._montecarlo import ChunkRunner
from ._runner import atomic_folder, package_versions, write_run_folder
from ._store import check_store, load_meta, read_chunks
from ._store import slug as _slug


def rerun_case(folder, case: int, controller: str | None = None) -> tuple[Path, dict]:
    folder = Path(folder)
    if not (folder / "study.json").is_file():
        raise C.ConfigError(f"{folder}: not a study folder (no study.json)")
    meta = load_meta(folder)
    kind = KINDS[meta.get("loop", "pitch")]
    study = S.parse_study(meta["study"], "study.json", kind)
    if not 0 <= case < study.study.cases:
        raise C.ConfigError(f"--case {case}: the study has cases 0..{study.study.cases - 1}")
    base = kind.parse_base(meta["base"], "study.json[base]")
    labels = list(meta["controllers"]) if controller is None else [controller]
    for lab in labels:
        if lab not in meta["controllers"]:
            raise C.ConfigError(f"--controller {lab!r}: the study has {list(meta['controllers'])}")
    spec = S.build_spec(study, kind.name)
    s = study.study
    table = spec.quasi_random_table(s.seed, s.cases) if s.sampling != "random" else None
    # The stored chunk of the case, verified, for every controller re-flown.
    check = check_store(folder, meta, {lab: {case // s.chunk_size} for lab in labels})
    check.raise_if_damaged(f"case {case} is not re-flown against a damaged chunk")
    stored = read_chunks(check) if any(check.intact.values()) else None
    diffs, out = {}, None
    for lab in labels:
        if kind is not PITCH:
            one, params, out = _rerun_system(folder, kind, base, meta, lab, spec, case, table)
            now = to_report_units(one.metrics, kind.metrics)
            _compare(stored, lab, case, now, diffs)
            continue
        cfg = with_controller(
            base, meta["controllers"][lab], save_history=True, name=f"case{case}-{_slug(lab)}"
        )
        runner = ChunkRunner(cfg, spec, 1, s.seed, table, devices=jax.local_devices()[:1])
        _, hist, values = runner.histories(np.array([case]))
        # [study.margins]: the chunk flown as the study flew it, its frozen loops kept and
        # their margins read again (the margin columns compared with the stored ones).
        times = study_margin_times(meta["study"])
        exact = ChunkRunner(
            with_controller(base, meta["controllers"][lab], save_history=False),
            spec,
            s.chunk_size,
            s.seed,
            table,
            margin_times=times,
        )
        metrics, *flown = _in_its_chunk(exact, case, s.chunk_size, s.cases)
        margins = {k: metrics.pop(k) for k in margin_names(times)}
        one = _one_case((metrics, *flown), hist)
        from ._plots import single_run_figures

        params = dict(zip(spec.names, map(float, values[0]), strict=True))
        out = write_run_folder(
            folder / "reruns",
            cfg,
            one,
            {"study": s.name, "case": case, "controller": lab, "parameters": params},
            figures=lambda res, d, t=cfg.run.name: single_run_figures(res, d, title=t),
        )
        _compare(stored, lab, case, to_report_units(one.metrics), diffs)
        _compare(stored, lab, case, {k: v[0] for k, v in margins.items()}, diffs)
    return out, diffs


def _in_its_chunk(runner: ChunkRunner, case: int, chunk_size: int, cases: int):
    """``runner.run`` of case ``case`` alone, from its whole chunk flown as the study flew
    it (``runner`` built with the study's chunk size, sharded over this machine's devices
    as a study shards it): the case sits in a batch of the width it was stored from, and
    the generated code, so the float32 rounding, depends on that width (a case of the
    default study flown alone differs in the fifth digit)."""
    start = (case // chunk_size) * chunk_size
    metrics, status, fail_time, values = runner.run(
        np.arange(start, min(start + chunk_size, cases))
    )
    i = slice(case - start, case - start + 1)
    return {k: v[i] for k, v in metrics.items()}, status[i], fail_time[i], values[i]


def _one_case(flown, hist) -> SimulationResult:
    """The result of a one-case chunk (``ChunkRunner.run``) with its recorded histories."""
    metrics, status, fail_time, _ = flown
    return SimulationResult(
        {k: v[0] for k, v in metrics.items()},
        status[0],
        fail_time[0],
        {k: (v[0] if v.ndim > 1 else v) for k, v in hist.items()},
    )


def _compare(stored, lab: str, case: int, now: dict, diffs: dict) -> None:
    """Add ``{"<lab>: <metric>": (stored, re-flown)}`` for the stored row of the case."""
    import pyarrow.compute as pc

    if stored is None:
        return
    row = stored.filter(
        pc.and_(pc.equal(stored["controller"], lab), pc.equal(stored["case"], case))
    )
    if row.num_rows:
        for k in now:
            diffs[f"{lab}: {k}"] = (float(row[k][0].as_py()), float(now[k]))


def _rerun_system(folder, kind, base, meta, lab, spec, case, table):
    """Re-fly ``case`` of controller ``lab`` of a study whose loop is not the pitch loop:
    its metrics from the study's chunk program (bit for bit the stored ones), its
    histories from a recording flight; written to ``reruns/case<N>-<lab>/``."""
    s = meta["study"]["study"]
    one_device = jax.local_devices()[:1]
    section = meta["controllers"][lab]
    runner = ChunkRunner(base, spec, 1, s["seed"], table, one_device, controller=section)
    exact = ChunkRunner(base, spec, s["chunk_size"], s["seed"], table, controller=section)
    flown = _in_its_chunk(exact, case, s["chunk_size"], s["cases"])
    _, hist, values = runner.histories(np.array([case]))
    one = _one_case(flown, hist)
    params = dict(zip(spec.names, map(float, values[0]), strict=True))
    report = to_report_units(one.metrics, kind.metrics)
    final = folder / "reruns" / f"case{case}-{_slug(lab)}"
    with atomic_folder(final) as tmp:
        info = {
            "study": s["name"],
            "study_hash": meta["hash"],
            "loop": kind.name,
            "case": case,
            "controller": lab,
            "parameters": params,
            "status": int(one.status),
            "fail_time_s": float(one.fail_time),
            "versions": package_versions(),
        }
        (tmp / "run.json").write_text(json.dumps(info, indent=2))
        (tmp / "metrics.json").write_text(
            json.dumps(
                {"metrics": {k: float(v) for k, v in report.items()}, "units": kind.units},
                indent=2,
            )
        )
        history = {k: np.asarray(v) for k, v in one.history.items()}
        np.savez_compressed(tmp / "history.npz", **history)
    return one, params, final


def reproduction_summary(diffs: dict) -> str:
    """One line on whether a re-flown case reproduced its stored metrics: exactly (every
    metric equal, bit for bit), or the largest relative difference and where."""

    def relative(a, b):
        if a == b or (np.isnan(a) and np.isnan(b)):
            return 0.0
        if not (np.isfinite(a) and np.isfinite(b)):  # nan or inf on one side only
            return float("inf")
        return abs(b - a) / max(abs(a), 1e-30)

    rel = {k: relative(a, b) for k, (a, b) in diffs.items()}
    worst = max(rel, key=rel.get)
    if rel[worst] == 0.0:
        return f"reproduced the stored case exactly: all {len(diffs)} metrics equal, bit for bit"
    return (
        f"not reproduced exactly: largest relative difference {rel[worst]:.2g} ({worst}); "
        f"{sum(v == 0.0 for v in rel.values())} of {len(diffs)} metrics equal"
    )
