"""What tests/test_pinned_results.py flies and compares: shared with the script that
regenerates its reference file (tests/data/make_pinned.py), so both fly the same code.

* The default study (``configs/studies/default.toml``): every autopilot, the cases of
  :data:`CASES`, flown over the full horizon through the study's own chunk program
  (:class:`~jaxfc.studies.ChunkRunner`) in ONE chunk of :data:`CHUNK` cases on one
  device. Per-case results are bit for bit the same across small chunks (2, 4, 8: a small
  chunk is padded to 8 at run time) and device counts, but not necessarily between a chunk
  of 8 and the study's chunk of 512, so the reference is what this chunk flies. Every
  output is kept as the hex of its bit pattern (float32 metrics, dispersed values and
  failure times; int32 status).
* Chapter tables, recomputed by the code path of their experiment and compared with the
  committed tables: Table 2.1 (``experiments/ch2_guidance.py`` ->
  :func:`jaxfc.studies.comparison_study`) for the autopilots of :data:`CH2_CONTROLLERS`,
  and Table 4.2 (``experiments/ch4_landing.py``: ``fly`` then ``write_tables``) for the
  update law :data:`CH4_CONTROLLER`, all six of its cases in one batch as the experiment
  flies them.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = Path(__file__).resolve().parent / "data" / "pinned_default_study.json"
DEFAULT_STUDY = ROOT / "configs" / "studies" / "default.toml"

# Spread over the study's 1024 cases (both of its chunks of 512); 8 fill one chunk.
CASES = (0, 1, 17, 100, 333, 511, 512, 1023)
CHUNK = 8

CH2_CONFIG = ROOT / "configs" / "runs" / "ch2_guidance.toml"
CH2_CONTROLLER_SET = ROOT / "configs" / "controllers" / "chapter2.toml"
CH2_TABLE = ROOT / "experiments" / "results" / "ch2_guidance" / "table.csv"
CH2_CONTROLLERS = ("adaptive_pid",)  # keys of chapter2.toml

CH4_CONFIG = ROOT / "configs" / "landing" / "approach.toml"
CH4_TABLE = ROOT / "experiments" / "results" / "ch4_landing" / "table.csv"
CH4_CONTROLLER = "barrier"
CH4_GUST = "nominal + gusts"  # the experiment's name of the gust case


def bits(a) -> dict:
    """``a`` as ``{"dtype", "hex"}``: the hex of each element's bit pattern."""
    a = np.ascontiguousarray(np.asarray(a))
    if a.dtype.kind == "f":
        raw = a.view(np.dtype(f"u{a.dtype.itemsize}"))
    elif a.dtype.kind in "iu":
        raw = a.astype(np.dtype(f"i{a.dtype.itemsize}")).view(np.dtype(f"u{a.dtype.itemsize}"))
    else:
        raise TypeError(f"bits: unsupported dtype {a.dtype}")
    width = 2 * a.dtype.itemsize
    return {"dtype": str(a.dtype), "hex": [f"{int(x):0{width}x}" for x in raw.reshape(-1)]}


def study_hash(study_path=DEFAULT_STUDY) -> str:
    """The study's hash as :func:`jaxfc.studies.run_study` stores it (the resolved
    study, base run config with its vehicle file's contents, and autopilots)."""
    from jaxfc.studies import load_study
    from jaxfc.studies import study_hash as hash_of

    return hash_of(*load_study(study_path))


def study_runners(study_path=DEFAULT_STUDY):
    """``{label: ChunkRunner}``: one runner (one compile) per autopilot, as
    :func:`jaxfc.studies.run_study` builds them, on one device, chunk :data:`CHUNK`."""
    import jax

    from jaxfc.studies import ChunkRunner, build_spec, load_study, with_controller

    study, base, controllers = load_study(study_path)
    s = study.study
    spec = build_spec(study)
    table = spec.quasi_random_table(s.seed, s.cases) if s.sampling != "random" else None
    return {
        label: ChunkRunner(
            with_controller(base, section, save_history=False),
            spec,
            CHUNK,
            s.seed,
            table,
            devices=jax.local_devices()[:1],
        )
        for label, section in controllers.items()
    }


def fly_cases(runner, cases=CASES) -> dict:
    """One chunk of ``cases`` -> ``{"metrics": {name: bits}, "status", "fail_time",
    "values"}`` (values: the dispersed quantities, one row per case)."""
    metrics, status, fail_time, values = runner.run(np.asarray(cases))
    return {
        "metrics": {k: bits(v) for k, v in sorted(metrics.items())},
        "status": bits(np.asarray(status, dtype=np.int32)),
        "fail_time": bits(fail_time),
        "values": bits(values),
    }


def ch2_rows(controllers=CH2_CONTROLLERS) -> list[dict]:
    """Rows of Table 2.1 as :func:`jaxfc.studies.comparison_study` computes them, for the
    named autopilots only (its table, without writing files or figures)."""
    from jaxfc.config import _run as C
    from jaxfc.studies import compare_controllers, load_controllers
    from jaxfc.studies._comparisons import _table_rows

    cfg = C.load_config(CH2_CONFIG)
    table = load_controllers(CH2_CONTROLLER_SET, keyed=True)
    chosen = dict(table[k] for k in controllers)
    return _table_rows(compare_controllers(cfg, chosen))


def ch4_rows(controller=CH4_CONTROLLER) -> list[dict]:
    """Rows of Table 4.2 for one update law as ``experiments/ch4_landing.py`` computes
    them: the Table 4.1 cases and the nominal vehicle with gusts as ONE batch (``fly``),
    then ``table_metrics`` per case (``write_tables``)."""
    from jaxfc.config import build_landing, load_landing_config
    from jaxfc.studies import run_cases, table_metrics

    cfg = load_landing_config(CH4_CONFIG)
    cases = [c.name for c in cfg.cases]
    loops = [build_landing(cfg, controller, c, gusts=False) for c in cases]
    loops.append(build_landing(cfg, controller, "nominal", gusts=True))
    result = run_cases(cfg, loops, cfg.scenario.t_final_s)
    return [
        {"case": name, "controller": controller, **table_metrics(cfg, result, i)}
        for i, name in enumerate([*cases, CH4_GUST])
    ]


def read_table(path: Path) -> list[dict[str, str]]:
    with Path(path).open(newline="") as f:
        return list(csv.DictReader(f))


def same_cell(stored: str, value, rtol: float = 0.0) -> bool:
    """``value`` written as the experiment writes it (``csv`` of the Python value) equals
    the committed cell: floats to every digit stored (within ``rtol`` if given), others
    as text."""
    if isinstance(value, bool) or not isinstance(value, float):
        return str(value) == stored
    s = float(stored)
    if np.isnan(s) or np.isnan(value):
        return bool(np.isnan(s) and np.isnan(value))
    return s == value or abs(value - s) <= rtol * abs(s)


# Between CPUs of different instruction sets (jaxfc.studies.cpu_isa) XLA emits different
# code (vector width, fused multiply-adds), and a 6-DoF landing of 60 s carries the last-bit
# differences to about 1e-6 relative: seen between an AVX-512 and an AVX2 machine, at most
# 2.5e-6 over Table 4.2. On the instruction set that made a table, it must match to the bit.
CROSS_ISA_RTOL = 1e-5


def made_on(table: Path) -> str | None:
    """The ``cpu_isa`` recorded in ``provenance.json`` beside a committed table."""
    import json

    path = Path(table).parent / "provenance.json"
    return json.loads(path.read_text())["cpu_isa"] if path.exists() else None
