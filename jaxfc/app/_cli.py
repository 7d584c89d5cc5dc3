"""Command line.

* ``jaxfc run [CONFIG] [key=value ...]``: one closed-loop run -> a run folder. Without
  CONFIG, the embedded default run (``jaxfc/presets/default_run.toml``).
* ``jaxfc mc [STUDY] [key=value ...] [--resume] [--portable-bits]``: a Monte Carlo
  dispersion study -> a study folder with a Parquet results store and its report.
  Without STUDY, the default study (``configs/studies/default.toml``). The study's base
  config picks the loop: a run config flies the launch vehicle, a landing config
  (``[scenario]``, no ``[run]``) the HL-20's approach and landing
  (``configs/studies/landing.toml``; :mod:`jaxfc.studies`).
  ``jaxfc report`` reads the loop kind from the study folder's ``study.json``.
* ``jaxfc mc rerun STUDY_FOLDER --case N [--controller LABEL]``: re-fly one case of a
  study with full time histories and figures.
* ``jaxfc mc worst STUDY --metric NAME [--controller ID] [--starts S] [--steps K]``:
  the worst case of a metric within the study's dispersion bounds, by projected gradient
  ascent from many starts (:mod:`jaxfc.tuning`), written with its parameters, the
  metric per step, its flight and a one-case study that flies it again.
* ``jaxfc report STUDY_FOLDER``: (re)write the study report.
* ``jaxfc tune [CONFIG] [key=value ...]``: tune an autopilot's hyperparameters by
  gradients through the closed loop -> a tuning folder with the tuned config (a run
  config, or a landing config for a landing base) and its report (see
  :mod:`jaxfc.tuning`). Without CONFIG, the small default tuning
  (``configs/tuning/quick_rigid.toml``).

* ``jaxfc vehicle export VEHICLE --out FILE.csv [--step S] [--start T0] [--end T1]``:
  tabulate a physical vehicle's frozen-time coefficients as a coefficient vehicle file
  (:func:`jaxfc.vehicles.export_coefficients`).

The defaults, the vehicle files and every file under ``configs/`` ship with the package
(:data:`jaxfc.vehicles.PROJECT_CONFIGS`), so an installed jaxfc runs them from any folder.

Errors in a config are reported, with the field, the value and the rule, before
anything is compiled, and exit with status 2. Errors of a study folder's store (a
damaged chunk, a failed write such as a full disk, a folder another study is writing
into; see :mod:`jaxfc.studies`) are reported naming the file and exit with status 3.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from importlib import resources
from pathlib import Path

from ..config._run import ConfigError, load_config
from ..studies._store import StoreError

DEFAULT_CONFIG = "default_run.toml"
DEFAULT_STUDY = ("studies", "default.toml")  # under jaxfc.vehicles.PROJECT_CONFIGS
DEFAULT_TUNING = ("tuning", "quick_rigid.toml")


def _default_config_path() -> Path:
    return Path(str(resources.files("jaxfc") / "presets" / DEFAULT_CONFIG))


def _cmd_run(args) -> int:
    from ..studies._runner import run_config

    path = Path(args.config) if args.config else _default_config_path()
    cfg = load_config(path, args.overrides)
    print(
        f"jaxfc run: {cfg.run.name} ({cfg.controller.kind}, {cfg.run.t_final_s:g} s, "
        f"dt {cfg.run.dt_s:g} s) ...",
        flush=True,
    )
    folder = run_config(cfg, args.out, plots=not args.no_plots)
    summary = json.loads((folder / "metrics.json").read_text())["metrics"]
    for k, v in summary.items():
        print(f"  {k:24s} {v:.6g}" if isinstance(v, float) else f"  {k:24s} {v}")
    print(f"wrote {folder}")
    return 0


def _use_cpu_cores(requested: int | None) -> None:
    """Present the CPU to JAX as one device per core (or ``requested`` devices), so that a
    study's chunks are sharded over all of them; left alone when ``XLA_FLAGS`` already
    chooses a device count or JAX has started its backend."""
    import os

    import jax

    if requested is None:
        if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
            return
        requested = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    if requested < 1:
        raise ConfigError(f"--devices = {requested}: must be >= 1")
    try:
        jax.config.update("jax_num_cpu_devices", requested)
    except RuntimeError as err:  # the backend is already running (e.g. called from Python)
        print(f"jaxfc: note: keeping JAX's devices ({err})", file=sys.stderr)


def _cmd_mc(args) -> int:
    from ..studies._montecarlo import job_array_share, run_study, study_complete
    from ..studies._report import write_report
    from ..vehicles import PROJECT_CONFIGS

    path = Path(args.study) if args.study else PROJECT_CONFIGS.joinpath(*DEFAULT_STUDY)
    share = job_array_share(args.process_id, args.num_processes)  # refused before JAX starts
    if args.portable_bits:
        _portable_bits()
    _use_cpu_cores(args.devices)
    process_id, num_processes = share or (None, None)
    folder = run_study(
        path,
        args.out,
        args.overrides,
        resume=args.resume,
        process_id=process_id,
        num_processes=num_processes,
    )
    if not study_complete(folder):  # a process of several (a job array, jax.distributed)
        import jax

        k, n = share or (jax.process_index(), jax.process_count())
        print(
            f"process {k} of {n}: flew its chunks into {folder}; the study is not complete "
            f"yet: the process that completes it writes the report (or: jaxfc report {folder})"
        )
        return 0
    report = write_report(folder)
    print(f"wrote {folder} (report: {report})")
    return 0


def _portable_bits() -> None:
    """``--portable-bits``: cap XLA's CPU code at SSE4.2 (:mod:`jaxfc.xla_setup`)."""
    from .. import xla_setup

    try:
        xla_setup.use_portable_bits()
    except RuntimeError as err:
        raise ConfigError(f"--portable-bits: {err}") from None


def _cmd_rerun(args) -> int:
    import os

    from .. import xla_setup
    from ..studies._frozen_margins import margin_names, study_margin_times
    from ..studies._montecarlo import cpu_code, cpu_code_summary
    from ..studies._rerun import reproduction_summary, rerun_case

    study_json = Path(args.study) / "study.json"
    stored = None
    margin_columns: set[str] = set()
    if study_json.is_file():  # as many devices as the study was sharded over
        meta = json.loads(study_json.read_text())
        stored = meta.get("cpu", {}).get("xla_cpu_max_isa")
        # The study's own CPU code, unless JAXFC_PORTABLE_BITS or XLA_FLAGS choose one.
        chosen = xla_setup.PORTABLE_ENV in os.environ or xla_setup.max_isa() is not None
        if stored == xla_setup.PORTABLE_ISA and not chosen:
            try:
                xla_setup.use_portable_bits()
            except RuntimeError:  # JAX already runs (called from Python): said below
                pass
        _use_cpu_cores(len(meta.get("devices", [])) or None)
        margin_columns = set(margin_names(study_margin_times(meta.get("study", {}))))
    folder, diffs = rerun_case(args.study, args.case, args.controller)
    print(f"wrote {folder}")
    print(cpu_code_summary(stored, cpu_code()["xla_cpu_max_isa"]))
    for k, v in diffs.items():
        print(f"  {k:24s} stored {v[0]:.6g}  re-flown {v[1]:.6g}")
    if diffs:
        print(reproduction_summary(diffs))
        margins = {k: v for k, v in diffs.items() if k.split(": ", 1)[1] in margin_columns}
        if margins:
            print(f"margin columns: {reproduction_summary(margins)}")
    return 0


def _cmd_worst(args) -> int:
    from ..tuning._worst import run_worst_case

    result, folder, info = run_worst_case(
        args.study,
        args.metric,
        args.controller,
        args.starts,
        args.steps,
        args.out,
        progress=not args.no_progress,
        learning_rate=args.learning_rate,
        seed=args.seed,
        overrides=args.overrides,
        gradient=args.gradient,
    )
    w = info["worst"]
    print(
        f"worst {result.metric} of {result.controller}: {w['found']:.6g} {result.unit} "
        f"({w['status']}), start {w['start']} (seed {w['seed']}) at step {w['step']}; "
        f"{result.case_evaluations} case evaluations in {result.seconds:.1f} s"
    )
    for name, v in w["values"].items():
        print(f"  {name:28s} {v:.6g}")
    same = "the same metrics, bit for bit" if info["reproduced"] else "DIFFERENT metrics"
    print(f"  re-flown by jaxfc mc rerun: {same}")
    print(f"wrote {folder} (re-fly: jaxfc mc {folder / 'case.toml'})")
    return 0


def _cmd_report(args) -> int:
    from ..studies._report import write_report

    print(f"wrote {write_report(args.study)}")
    return 0


def _cli_warnings(show):
    """``show`` (a ``warnings.showwarning``) printing a tuning's gradient-check warning as
    ``jaxfc: warning: ...`` (no source line), and any other warning as ``show`` does."""
    from ..tuning._run import GradientCheckWarning

    def shown(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, GradientCheckWarning):
            print(f"jaxfc: warning: {message}", file=sys.stderr if file is None else file)
        else:
            show(message, category, filename, lineno, file, line)

    return shown


def _cmd_tune(args) -> int:
    from ..tuning._run import run_tuning
    from ..vehicles import PROJECT_CONFIGS

    path = Path(args.config) if args.config else PROJECT_CONFIGS.joinpath(*DEFAULT_TUNING)
    show = warnings.showwarning
    warnings.showwarning = _cli_warnings(show)
    try:
        folder = run_tuning(path, args.out, args.overrides, progress=not args.no_progress)
    finally:
        warnings.showwarning = show
    info = json.loads((folder / "tuning.json").read_text())
    for split in ("train", "validation"):
        print(
            f"  {split:10s} objective {info['before'][split]['objective']:.6g} -> "
            f"{info['after'][split]['objective']:.6g}"
        )
    print(f"  tuned      {info['tuned']}")
    print(f"wrote {folder} (tuned config: {folder / 'tuned.toml'})")
    return 0


def _cmd_vehicle(args) -> int:
    from ..vehicles._coefficient_vehicle import export_coefficients

    try:
        out = export_coefficients(args.vehicle, args.out, args.step, args.start, args.end)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    print(f"wrote {out}")
    return 0


def _split_overrides(args, positional: str) -> None:
    """``jaxfc run key=value`` (no file) is the default config with overrides."""
    first = getattr(args, positional)
    if first and "=" in first and not Path(first).exists():
        args.overrides = [first, *args.overrides]
        setattr(args, positional, None)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="jaxfc", description="jaxfc: flight-control simulation")
    sub = parser.add_subparsers(dest="command", required=True)
    p_run = sub.add_parser("run", help="simulate one config and write a run folder")
    p_run.add_argument("config", nargs="?", help="run config (TOML); default: embedded")
    p_run.add_argument("overrides", nargs="*", help="section.key=value overrides")
    p_run.add_argument("--out", default="runs", help="folder for run folders (default: runs)")
    p_run.add_argument("--no-plots", action="store_true", help="skip figures")
    p_mc = sub.add_parser(
        "mc",
        help="run a Monte Carlo study (or: mc rerun STUDY --case N, mc worst STUDY --metric M)",
    )
    p_mc.add_argument("study", nargs="?", help="study config (TOML); default: the default study")
    p_mc.add_argument("overrides", nargs="*", help="section.key=value overrides")
    p_mc.add_argument(
        "--out", default="studies", help="folder for study folders (default: studies)"
    )
    p_mc.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted study: fly the missing chunks, and re-fly any chunk "
        "found damaged (its checksum or row count differs from its record; the damaged "
        "file is kept in damaged/)",
    )
    p_mc.add_argument(
        "--devices",
        type=int,
        default=None,
        help="CPU devices to shard the cases over (default: one per core)",
    )
    p_mc.add_argument(
        "--process-id",
        type=int,
        default=None,
        help="job array: this process's number K of --num-processes P; it flies chunks "
        "K, K + P, ... into the shared study folder (default: JAXFC_PROCESS_ID, or a "
        "SLURM array's SLURM_ARRAY_TASK_ID)",
    )
    p_mc.add_argument(
        "--num-processes",
        type=int,
        default=None,
        help="job array: the number of processes P (default: JAXFC_NUM_PROCESSES, or "
        "SLURM_ARRAY_TASK_COUNT)",
    )
    p_mc.add_argument(
        "--portable-bits",
        action="store_true",
        help="compile the CPU code without AVX and FMA (XLA's --xla_cpu_max_isa=SSE4_2, as "
        "JAXFC_PORTABLE_BITS=1 does): a case's bits then do not depend on the batch width, "
        "at about 1.7x the flight time; recorded in study.json, and --resume keeps to it",
    )
    p_rerun = argparse.ArgumentParser(
        prog="jaxfc mc rerun",
        description="Re-fly one case of a study with full time histories and figures, and "
        "compare its metrics with the stored ones. The stored chunk holding the case is "
        "verified first; a damaged one is refused, naming it.",
    )
    p_rerun.add_argument(
        "study",
        help="study folder (re-flown with the CPU code it records: portable bits or not, "
        "unless JAXFC_PORTABLE_BITS or XLA_FLAGS choose)",
    )
    p_rerun.add_argument("--case", type=int, required=True)
    p_rerun.add_argument("--controller", default=None, help="controller label (default: all)")
    p_worst = argparse.ArgumentParser(
        prog="jaxfc mc worst",
        description="Search the worst case of a metric within a study's dispersion bounds "
        "by projected gradient ascent (Adam) from many starts flown as one batch; write the "
        "found case, its parameters, the metric per step, its flight and a one-case study "
        "that flies it again. An untruncated normal is searched over mean +- 3 std.",
    )
    p_worst.add_argument("study", help="study config (TOML)")
    p_worst.add_argument("overrides", nargs="*", help="section.key=value overrides")
    p_worst.add_argument("--metric", required=True, help="metric to maximise, e.g. peak_alpha")
    p_worst.add_argument(
        "--controller", default=None, help="controller label or key (default: the first)"
    )
    p_worst.add_argument("--starts", type=int, default=8, help="starts flown as one batch")
    p_worst.add_argument("--steps", type=int, default=20, help="ascent steps per start")
    p_worst.add_argument("--learning-rate", type=float, default=0.05, help="Adam's step")
    p_worst.add_argument("--seed", type=int, default=None, help="start s is case 0 of seed+s")
    p_worst.add_argument(
        "--gradient", default="auto", help="auto, forward or reverse (default: auto)"
    )
    p_worst.add_argument("--out", default="worst", help="folder for search folders")
    p_worst.add_argument("--no-progress", action="store_true", help="no progress bar")
    p_rep = sub.add_parser(
        "report",
        help="write the report of a study folder (a damaged store is refused, naming the chunks)",
        description="Write report.md and its figures into a study folder. Every chunk is "
        "verified against the checksum and row count recorded when it was written; a "
        "damaged store (a truncated, changed or foreign chunk) is refused, naming each "
        "damaged chunk, and `jaxfc mc STUDY --resume` repairs it. Stores written before "
        "checksums were recorded are checked for readability, row counts and cases.",
    )
    p_rep.add_argument("study", help="study folder")
    p_tune = sub.add_parser("tune", help="tune controller hyperparameters through the loop")
    p_tune.add_argument(
        "config",
        nargs="?",
        help="tuning config (TOML), e.g. configs/tuning/*.toml; default: quick_rigid.toml",
    )
    p_tune.add_argument("overrides", nargs="*", help="section.key=value overrides")
    p_tune.add_argument(
        "--out", default="tuning", help="folder for tuning folders (default: tuning)"
    )
    p_tune.add_argument("--no-progress", action="store_true", help="no progress bar")
    p_vehicle = sub.add_parser("vehicle", help="vehicle files: export a coefficient table")
    p_vsub = p_vehicle.add_subparsers(dest="vehicle_command", required=True)
    p_export = p_vsub.add_parser(
        "export",
        help="write a vehicle's frozen-time coefficients as a coefficient vehicle file (CSV)",
    )
    p_export.add_argument("vehicle", help="vehicle file (TOML) or a shipped vehicle's name")
    p_export.add_argument("--out", required=True, help="the CSV file to write")
    p_export.add_argument("--step", type=float, default=0.1, help="tabulation step, s")
    p_export.add_argument("--start", type=float, default=None, help="first time, s")
    p_export.add_argument("--end", type=float, default=None, help="last time, s")
    try:
        if argv[:2] == ["mc", "rerun"]:
            return _cmd_rerun(p_rerun.parse_args(argv[2:]))
        if argv[:2] == ["mc", "worst"]:
            return _cmd_worst(p_worst.parse_intermixed_args(argv[2:]))
        args = parser.parse_args(argv)
        if args.command == "run":
            _split_overrides(args, "config")
        if args.command == "mc":
            _split_overrides(args, "study")
        if args.command == "tune":
            _split_overrides(args, "config")
        commands = {"run": _cmd_run, "mc": _cmd_mc, "report": _cmd_report, "tune": _cmd_tune}
        commands["vehicle"] = _cmd_vehicle
        return commands[args.command](args)
    except (ConfigError, FileNotFoundError) as err:
        print(f"jaxfc: error: {err}", file=sys.stderr)
        return 2
    except StoreError as err:
        print(f"jaxfc: error: {err}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
