"""Monte Carlo dispersion studies: chunked, sharded, resumable, one trace per controller.

Execution. For each controller the study traces ONE chunk function of fixed size:
case indices -> uniforms -> dispersed quantities -> a
:class:`~jaxfc.sim.BatchedSystem` -> one batched simulation -> per-case metrics,
status and failure time. A chunk is placed on the local devices as one case-sharded
array (``jax.sharding``; ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` or
``jax_num_cpu_devices`` gives N host devices on one CPU), and every device runs the
same single-device program on its shard, all devices at once. The last chunk is padded
with copies of its last case, which are dropped. Because case ``i``'s numbers and noise
come only from ``i`` (see :mod:`jaxfc.studies`), results do not depend on the chunk
size, the device count or resumption.

Why not one SPMD-partitioned program over the devices: XLA's partitioned program is a
different program, fused differently, and XLA's CPU code rounds by fusion (``a * b +
c`` becomes one fused multiply-add only when both sit in one fusion), so its last bits
differ from the single-device program's; over a 100 s flexible-vehicle flight those
grow to ~1e-5 of the IAE and per-case results would depend on the device count. One
single-device program per shard is bit for bit the same on any number of devices; with
the flight's loops compiled whole (:mod:`jaxfc.xla_setup`) the partitioned program,
compiled differently, runs faster, a price we pay for the invariance
(``benchmarks/bench_montecarlo.py`` times both; docs/benchmarks.md gives the figures).

Results. Each finished chunk is written as one Parquet file (pyarrow), under a temporary
name and then renamed, with a record of its row count and sha256 beside it
(:mod:`jaxfc.studies`), so a study killed at any moment keeps every finished chunk and
``--resume`` recomputes only the missing ones, and re-flies any chunk found damaged
(truncated, changed, copied in from another study), keeping the damaged file in
``damaged/``. A write that fails (a full disk) leaves the finished chunks and no part of
the failed one, and stops the study with a :class:`~jaxfc.studies.StoreError`.
``study.json`` holds the resolved study, its hash and the package versions; a resume
refuses a study whose hash differs. A study holds ``study.lock`` in its folder while it
runs: a second study into the same folder is refused with the holder's process id and
host, and a lock left by a process that is gone is taken over.

Precision. A study flies in its base run's ``run.precision``: ``"float32"`` (the
default) or ``"float64"`` (for long horizons or verification), the chunk program built,
traced and run inside ``jax.enable_x64``. The precision is part of the study hash (a
float32 study hashes as before the option existed), and ``--resume`` refuses to fly a
study's remaining chunks in another precision than its finished ones.

Across hosts. Run the same command on every host after ``jax.distributed.initialize()``
(jaxfc calls it when ``JAXFC_DISTRIBUTED=1``, with ``JAX_NUM_PROCESSES`` and
``JAX_PROCESS_ID`` when set; JAX reads ``JAX_COORDINATOR_ADDRESS``); process ``k`` of
``P`` takes chunks ``k, k + P, ...`` and writes them into the same (shared) study folder.
The processes of one run share the folder's lock (:func:`jaxfc.studies.run_id`). A process
that dies is declared dead by JAX's coordinator after ``JAXFC_DISTRIBUTED_HEARTBEAT_S``
seconds without a heartbeat (:func:`distributed_timeouts`), which then aborts the others;
the chunks finished are kept and the processes started again with ``--resume`` fly the
rest. A job array does the same without a coordinator (:func:`job_array_share`).

CPU code. ``study.json`` records how the CPU code was compiled (:func:`cpu_code`: the
machine's instruction set and ``xla_cpu_max_isa``, which ``JAXFC_PORTABLE_BITS=1`` caps
at SSE4.2 so that a case's bits do not depend on the batch width; :mod:`jaxfc.xla_setup`),
and ``--resume`` refuses to mix chunks compiled with and without the cap
(:func:`check_cpu_code`).

Loop kinds. The same engine, store, lock, resume and report fly the launch vehicle's pitch
loop and the HL-20's approach-and-landing loop: the study's base config says which
(:mod:`jaxfc.studies`), and the stored metric columns are the loop's declared metrics
in report units. ``study.json`` records the kind (``"loop"``; a store without it is a
launch-vehicle study).
"""

from __future__ import annotations

import json
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from tqdm import tqdm

from .. import config as C
from .. import xla_setup
from ..analysis._margins import loop_matrices
from ..loops._pitch_metrics import to_report_units
from ..sim._simulate import BatchedSystem, simulate
from ..sim._system import Status
from . import _study_config as S
from ._dispersion import NOISE_STREAM, DispersionSpec, case_key, flight_key
from ._frozen_margins import margin_columns, study_margin_times
from ._loop_kinds import LoopKind, kind_of_config
from ._runner import cpu_isa, package_versions
from ._store import (
    StudyLock,
    quarantine,
    remove_stale_temporaries,
    store_meta,
    write_atomic,
)
from ._store import check_store as _check_store
from ._store import slug as _slug
from ._store import write_chunk as _write_chunk

if TYPE_CHECKING:
    import pyarrow as pa

MIN_BATCH = 8  # cases per device below which a chunk is padded (see ChunkRunner)

STATUS_NAMES = {int(s): s.name for s in Status}


class ChunkRunner:
    """Compiles and runs the chunk function of one controller of a study.

    ``base`` is the base config (a run config or a landing config, :mod:`jaxfc.studies`);
    ``controller`` the controller section to fly, for a landing config (a run config
    carries its own: pass ``None``). ``margin_times`` (s): a study's ``[study.margins]``;
    the chunk program then also keeps each case's state at those times and linearises its
    frozen loop there (:mod:`jaxfc.studies`), and :meth:`run` adds the margin columns
    (the last chunk's frozen loops stay in ``matrices``, one ``(A, B, C)`` per time).
    """

    def __init__(
        self,
        base,
        spec: DispersionSpec,
        chunk_size: int,
        seed: int,
        table=None,
        devices=None,
        controller: dict | None = None,
        margin_times: tuple[float, ...] = (),
    ):
        self.cfg = base
        # [study.margins]: frozen-time margins at these flight times (s), per case.
        self.margin_times = tuple(float(t) for t in margin_times)
        self.kind: LoopKind = kind_of_config(base)
        self.spec = spec
        self.seed = seed
        self.horizon = self.kind.horizon(base)  # (t_final s, dt s, solver)
        # run.precision: everything is built, traced and run inside this (thread-local)
        # setting, so a float64 study's program is float64 throughout.
        self.x64 = self.kind.precision(base) == "float64"
        with self.precision():
            self.loop = self.kind.build(base, controller)
        if devices is None:
            # As many local devices as divide the chunk evenly (all of them, for the usual
            # power-of-two chunks on a power-of-two number of cores).
            devices = jax.local_devices()
            devices = devices[: max(k for k in range(1, len(devices) + 1) if chunk_size % k == 0)]
        if chunk_size % len(devices):
            raise C.ConfigError(
                f"study.chunk_size = {chunk_size}: must be a multiple of the {len(devices)} "
                "devices it is sharded over"
            )
        # XLA compiles a very small batch (a case alone, a pair) as different, narrower
        # code, which may round differently in the last bit from the vector code of a
        # larger one: a small chunk is flown padded with copies of its last case (given at
        # run time, so XLA cannot see they are copies), at least MIN_BATCH per device, so
        # a case is bit for bit the same alone and in any chunk of up to 16 per device.
        # Wider batches (24 and more per device) get other vector code again, which agrees
        # with itself at every width measured but not with the narrow one (docs: Monte
        # Carlo, per-case identity); jaxfc mc rerun flies a case in its stored chunk.
        self.chunk_size = max(chunk_size, MIN_BATCH * len(devices))
        self.devices = tuple(devices)
        self.mesh = Mesh(np.asarray(devices), ("cases",))
        self.sharding = NamedSharding(self.mesh, PartitionSpec("cases"))
        with self.precision():
            self.table = None if table is None else jnp.asarray(table)
        self.traces = 0
        self.margin_seconds = 0.0  # host time reading margins off the loops' responses
        self.matrices = None
        # One single-device program, run on every device's shard (see the module notes).
        self._fn = jax.jit(self._chunk)
        self._loops = None  # the closed loop, one copy per device

    def precision(self):
        """The context ``run.precision`` asks for (``jax.enable_x64``)."""
        return jax.enable_x64(self.x64)

    def _on_devices(self, sharded):
        """``self._fn`` on every shard of ``sharded`` at once -> per-device outputs, in
        case order. One trace; XLA compiles the same program once per device."""
        shards = sorted(sharded.addressable_shards, key=lambda sh: sh.index[0].start)
        if self._loops is None:
            self._loops = {sh.device: jax.device_put(self.loop, sh.device) for sh in shards}
            self._fn.trace(self._loops[shards[0].device], shards[0].data)  # trace once

        def one(sh):
            with self.precision():  # per thread: JAX's setting is thread-local
                return jax.block_until_ready(self._fn(self._loops[sh.device], sh.data))

        if len(shards) == 1:
            return [one(shards[0])]
        # Each device's execution releases the GIL: one host thread per device runs them
        # concurrently.
        with ThreadPoolExecutor(len(shards)) as pool:
            return list(pool.map(one, shards))

    def values(self, cases):
        """Dispersed quantity values ``(len(cases), d)`` of the given case indices, bit
        for bit the ones a chunk flies."""
        with self.precision():
            return self.spec.case_values(self.seed, cases, self.table)

    def _values(self, cases):
        return self.spec.sample(self.seed, cases, self.table)

    def _simulate(self, loop, cases, save_history: bool):
        values = self._values(cases)
        keys = jax.vmap(
            lambda i: flight_key(self.loop, case_key(self.seed, i, NOISE_STREAM), self.seed, i)
        )(cases)
        system = BatchedSystem(loop, values, self.spec.apply, len(cases))
        t_final, dt, solver = self.horizon
        save_at = () if save_history else self.margin_times
        return simulate(system, keys, t_final, dt, solver, save_history, save_at=save_at), values

    def _chunk(self, loop, cases):
        self.traces += 1  # counts traces (Python runs only while tracing): one program per study
        r, values = self._simulate(loop, cases, False)
        if not self.margin_times:
            return r.metrics, r.status, r.fail_time, values
        # Each case's loop frozen at t with its own adapted gains at t, linearised (vmapped).
        matrices = tuple(
            jax.vmap(lambda v, y, t=t: loop_matrices(self.spec.apply(loop, v), t, y["controller"]))(
                values, state
            )
            for t, state in zip(self.margin_times, r.saved_states, strict=True)
        )
        return r.metrics, r.status, r.fail_time, values, matrices

    def histories(self, cases: np.ndarray, every: int = 1):
        """Time histories of ``cases`` (one batch, unsharded), every ``every``-th frame."""
        n = len(cases)
        fn = eqx.filter_jit(lambda loop, c: self._simulate(loop, c, True))
        with self.precision():
            r, values = jax.block_until_ready(fn(self.loop, _padded(cases, max(n, MIN_BATCH))))
        r = r.first(n)
        hist = {k: np.asarray(v)[..., ::every] for k, v in r.history.items()}
        return r, hist, np.asarray(values)[:n]

    def run(self, cases: np.ndarray):
        """Run up to ``chunk_size`` cases (padded); returns numpy arrays for those cases."""
        n = len(cases)
        with self.precision():
            sharded = jax.device_put(_padded(cases, self.chunk_size), self.sharding)
            outs = self._on_devices(sharded)
        metrics, status, fail_time, values, *matrices = jax.tree_util.tree_map(
            lambda *parts: np.concatenate([np.asarray(p) for p in parts])[:n], *outs
        )
        if self.margin_times:
            self.matrices = matrices[0]  # the chunk's frozen loops, one (A, B, C) per time
            t0 = time.perf_counter()
            metrics = {
                **metrics,
                **margin_columns(matrices[0], self.margin_times, status, fail_time),
            }
            self.margin_seconds += time.perf_counter() - t0
        return metrics, status, fail_time, values


def _padded(cases: np.ndarray, size: int) -> np.ndarray:
    """``cases`` followed by copies of its last case up to ``size`` (int32): copies given
    at run time, which XLA cannot see are copies."""
    cases = np.asarray(cases)
    return np.concatenate([cases, np.full(size - len(cases), cases[-1])]).astype(np.int32)


def _chunk_table(label, cases, metrics, status, fail_time, values, names, declared) -> pa.Table:
    import pyarrow as pa

    report = to_report_units(metrics, declared)
    cols = {"case": cases.astype(np.int64), "controller": [label] * len(cases)}
    cols["status"] = [STATUS_NAMES[int(s)] for s in status]
    cols["fail_time_s"] = fail_time.astype(np.float64)
    for k, v in report.items():
        cols[k] = np.asarray(v, dtype=np.float64)
    for j, name in enumerate(names):
        cols[f"param.{name}"] = values[:, j].astype(np.float64)
    return pa.table(cols)


def _whole(name: str, text) -> int:
    try:
        return int(str(text))
    except ValueError:
        raise C.ConfigError(f"{name} = {text!r}: must be a whole number") from None


def job_array_share(
    process_id: int | None = None, num_processes: int | None = None
) -> tuple[int, int] | None:
    """``(k, P)`` of a job-array process: the arguments, else ``JAXFC_PROCESS_ID`` and
    ``JAXFC_NUM_PROCESSES``, else a SLURM array's ``SLURM_ARRAY_TASK_ID`` (less
    ``SLURM_ARRAY_TASK_MIN``) of ``SLURM_ARRAY_TASK_COUNT``; ``None`` when none is given.
    Refused unless ``0 <= k < P``, naming where the numbers came from."""
    env = os.environ
    if process_id is not None or num_processes is not None:
        source = ("--process-id", "--num-processes")
        k, n = process_id, num_processes
    elif "JAXFC_PROCESS_ID" in env or "JAXFC_NUM_PROCESSES" in env:
        source = ("JAXFC_PROCESS_ID", "JAXFC_NUM_PROCESSES")
        k, n = env.get("JAXFC_PROCESS_ID"), env.get("JAXFC_NUM_PROCESSES")
    elif "SLURM_ARRAY_TASK_ID" in env:
        source = ("SLURM_ARRAY_TASK_ID", "SLURM_ARRAY_TASK_COUNT")
        k = _whole("SLURM_ARRAY_TASK_ID", env["SLURM_ARRAY_TASK_ID"]) - _whole(
            "SLURM_ARRAY_TASK_MIN", env.get("SLURM_ARRAY_TASK_MIN", "0")
        )
        n = env.get("SLURM_ARRAY_TASK_COUNT")
    else:
        return None
    if k is None or n is None:
        raise C.ConfigError(f"{source[0]} and {source[1]}: give both (a job array's process)")
    k, n = _whole(source[0], k), _whole(source[1], n)
    if n < 1:
        raise C.ConfigError(f"{source[1]} = {n}: must be at least 1")
    if not 0 <= k < n:
        raise C.ConfigError(f"{source[0]} = {k}: must be in 0 .. {n - 1} ({source[1]} = {n})")
    return k, n


HEARTBEAT_ENV = "JAXFC_DISTRIBUTED_HEARTBEAT_S"
SHUTDOWN_ENV = "JAXFC_DISTRIBUTED_SHUTDOWN_S"
_TIMEOUTS = {
    HEARTBEAT_ENV: "heartbeat_timeout_seconds",
    SHUTDOWN_ENV: "shutdown_timeout_seconds",
}


def distributed_timeouts(environ=None) -> dict:
    """Keyword arguments of ``jax.distributed.initialize`` that ``JAXFC_DISTRIBUTED=1``
    passes from the environment, each a whole number of seconds, at least 1:
    ``JAXFC_DISTRIBUTED_HEARTBEAT_S`` as ``heartbeat_timeout_seconds``, the time after
    which the coordinator declares a silent process dead and ends the run (JAX's default:
    100 s), and ``JAXFC_DISTRIBUTED_SHUTDOWN_S`` as ``shutdown_timeout_seconds``, the time
    a finished process waits at exit for the others to finish (JAX's default: 300 s).
    Those not set are left to JAX; a bad value raises :class:`~jaxfc.config.ConfigError`."""
    environ = os.environ if environ is None else environ
    out = {}
    for var, arg in _TIMEOUTS.items():
        text = environ.get(var)
        if text is None or text == "":
            continue
        seconds = _whole(var, text)
        if seconds < 1:
            raise C.ConfigError(f"{var} = {seconds}: must be at least 1 (seconds)")
        out[arg] = seconds
    return out


def _process_share(job_array: tuple[int, int] | None):
    if job_array is not None:
        return job_array
    if os.environ.get("JAXFC_DISTRIBUTED") == "1":
        # JAX reads the coordinator's address from JAX_COORDINATOR_ADDRESS itself; the
        # process count and id from these variables, else from its cluster detection.
        env = os.environ
        jax.distributed.initialize(
            num_processes=int(env["JAX_NUM_PROCESSES"]) if "JAX_NUM_PROCESSES" in env else None,
            process_id=int(env["JAX_PROCESS_ID"]) if "JAX_PROCESS_ID" in env else None,
            **distributed_timeouts(),
        )
    return jax.process_index(), jax.process_count()


def run_study(
    path,
    out_root="studies",
    overrides=None,
    resume=False,
    progress=True,
    process_id: int | None = None,
    num_processes: int | None = None,
) -> Path:
    """Run (or resume) a study file; returns the study folder.

    The study holds the folder's lock (:class:`~jaxfc.studies.StudyLock`) while it runs; a
    folder held by another live study raises :class:`~jaxfc.studies.StoreError` with the
    holder's process id and host. With ``resume``, the finished chunks are verified
    against their records first: damaged ones (named on stderr) are moved to
    ``damaged/`` and flown again with the missing ones. A failed write raises
    :class:`~jaxfc.studies.StoreError` and leaves the finished chunks.

    A job-array process (``process_id`` ``k`` of ``num_processes`` ``P``, or the
    environment variables of :func:`job_array_share`) flies chunks ``k, k + P, ...`` and
    shares the folder with the other processes of the same study and ``P``; no process
    talks to another. Each may run on its own host, at its own time."""
    job_array = job_array_share(process_id, num_processes)
    rank, size = _process_share(job_array)  # before JAX starts its backend
    study, base, controllers = S.load_study(path, overrides)
    spec = S.build_spec(study, kind_of_config(base).name)
    digest = S.study_hash(study, base, controllers)
    folder = Path(out_root) / study.study.name
    folder.mkdir(parents=True, exist_ok=True)
    run = None if job_array is None else f"job array x{size} of study {digest}"
    # A job array's other processes may have written chunks already: join the study as a
    # resume does (same hash, same precision, its own damaged chunks re-flown).
    resume = resume or job_array is not None
    with StudyLock(folder, run=run):
        _run_locked(study, base, controllers, spec, digest, folder, resume, progress, rank, size)
    return folder


def _run_locked(study, base, controllers, spec, digest, folder, resume, progress, rank, size):
    meta_path = folder / "study.json"
    if not resume and any(folder.glob("results/*/*.parquet")):
        raise C.ConfigError(
            f"study folder {folder} already holds results; pass --resume to continue it "
            "or choose another --out / study.name"
        )
    if resume and meta_path.is_file():
        old = json.loads(meta_path.read_text())
        kind = kind_of_config(base)
        flown = old["base"].get("run", {}).get("precision", "float32")
        if old.get("loop", "pitch") != kind.name:
            raise C.ConfigError(
                f"--resume: {folder} holds a {old.get('loop', 'pitch')} study; this study "
                f"flies the {kind.name} loop"
            )
        if flown != kind.precision(base):
            raise C.ConfigError(
                f"--resume: {folder} was flown with run.precision = {flown!r}; "
                f"run.precision = {kind.precision(base)!r} cannot be mixed into it (all of a "
                f"study's cases are flown in one precision): resume with "
                f"run.precision={flown}, or start a new study (another --out or study.name)"
            )
        check_cpu_code(old, folder)
        if old["hash"] != digest:
            raise C.ConfigError(
                f"{folder} was made by a different study (hash {old['hash']}, this one "
                f"{digest}); --resume and a job array's processes continue only the same study"
            )
        remove_stale_temporaries(folder)
        check = _check_store(folder, old)
        # Each process repairs its own share of the chunks (see "Across hosts").
        n_chunks = len(_plan(study))
        for d in quarantine(check, lambda d: _owned(d.path, n_chunks, rank, size)):
            print(
                f"jaxfc: damaged chunk {d.path.relative_to(folder)} ({d.problem}): "
                "moved to damaged/, flying it again",
                file=sys.stderr,
            )
    (folder / "results").mkdir(exist_ok=True)
    s = study.study
    kind = kind_of_config(base)
    table = spec.quasi_random_table(s.seed, s.cases) if s.sampling != "random" else None
    meta = {
        "hash": digest,
        "loop": kind.name,
        "study": study.to_dict(),
        "base": kind.base_dict(base),
        "controllers": controllers,
        "dispersions": spec.summary(),
        "versions": package_versions(),
        "devices": [str(d) for d in jax.devices()],
        "cpu": cpu_code(),
        "store": store_meta(),
    }
    if not meta_path.is_file():
        text = json.dumps(meta, indent=2)
        write_atomic(meta_path, lambda tmp: tmp.write_text(text), "study.json")
    chunks = [np.arange(a, b) for a, b in _plan(study)]
    timings = {}
    for label, section in controllers.items():
        out_dir = folder / "results" / _slug(label)
        out_dir.mkdir(exist_ok=True)
        todo = [
            (j, c)
            for j, c in enumerate(chunks)
            if j % size == rank and not (out_dir / f"chunk-{j:06d}.parquet").is_file()
        ]
        if not todo:
            continue
        cfg, controller = kind.runner_config(base, section)
        runner = ChunkRunner(
            cfg,
            spec,
            s.chunk_size,
            s.seed,
            table,
            controller=controller,
            margin_times=study_margin_times(study.to_dict()),
        )
        bar = tqdm(
            total=sum(len(c) for _, c in todo), desc=label, unit="case", disable=not progress
        )
        t_start = time.perf_counter()
        for j, cases in todo:
            metrics, status, fail_time, values = runner.run(cases)
            _write_chunk(
                _chunk_table(
                    label, cases, metrics, status, fail_time, values, spec.names, kind.metrics
                ),
                out_dir / f"chunk-{j:06d}.parquet",
                digest,
                label,
                j,
                cases,
            )
            bar.update(len(cases))
        bar.close()
        timings[label] = {"seconds": time.perf_counter() - t_start, "compiles": runner.traces}
        if runner.margin_times:
            timings[label]["margins_host_seconds"] = runner.margin_seconds
        if s.envelope_cases and rank == 0:
            every = max(1, int(round(1.0 / (s.envelope_rate_hz * runner.loop.sample_period))))
            subset = np.arange(min(s.envelope_cases, s.cases))
            _, hist, _ = runner.histories(subset, every)
            (folder / "envelopes").mkdir(exist_ok=True)

            def save(tmp, subset=subset, hist=hist):
                with open(tmp, "wb") as f:
                    np.savez_compressed(f, cases=subset, **hist)

            write_atomic(folder / "envelopes" / f"{_slug(label)}.npz", save, "envelopes")
    if timings:
        # A job array's processes write at once: each keeps its own log.
        log = folder / ("timings.json" if size == 1 else f"timings.process-{rank}.json")
        old = json.loads(log.read_text()) if log.is_file() else []
        text = json.dumps(old + [timings], indent=2)
        write_atomic(log, lambda tmp: tmp.write_text(text), "timings")


def cpu_code() -> dict:
    """How this process's CPU code is compiled, as ``study.json`` records it: ``isa``
    (:func:`~jaxfc.studies.cpu_isa`, the machine's) and ``xla_cpu_max_isa`` (the cap
    ``JAXFC_PORTABLE_BITS=1`` sets, ``"SSE4_2"``; ``None`` when uncapped). A bad
    ``JAXFC_PORTABLE_BITS``, or one set after JAX started, raises
    :class:`~jaxfc.config.ConfigError`."""
    try:
        portable = xla_setup.portable_requested()
    except ValueError as err:
        raise C.ConfigError(str(err)) from None
    cap = xla_setup.max_isa()
    if portable and cap is None:
        raise C.ConfigError(
            f"{xla_setup.PORTABLE_ENV}=1, but XLA_FLAGS has no --xla_cpu_max_isa: JAX "
            "started its backend before jaxfc could set it (import jaxfc first)"
        )
    return {"isa": cpu_isa(), "xla_cpu_max_isa": cap}


def describe_cpu_code(cap: str | None) -> str:
    """``xla_cpu_max_isa`` ``cap`` in words, with the setting that gives it."""
    if cap is None:
        return f"xla_cpu_max_isa not set (the CPU's own instructions; {xla_setup.PORTABLE_ENV}=0)"
    if cap == xla_setup.PORTABLE_ISA:
        return f"xla_cpu_max_isa = {cap} (portable bits, {xla_setup.PORTABLE_ENV}=1)"
    return f"xla_cpu_max_isa = {cap} (from XLA_FLAGS)"


def cpu_code_summary(stored: str | None, now: str | None) -> str:
    """What ``jaxfc mc rerun`` prints about the CPU code: the ``xla_cpu_max_isa`` it
    flew with (``now``) and the one the study was flown with (``stored``)."""
    lines = [
        f"  CPU code: re-flown with {describe_cpu_code(now)}",
        f"            the study was flown with {describe_cpu_code(stored)}",
    ]
    if now != stored:
        lines.append(
            "  they differ, and a case's float32 bits depend on it: expect differences in "
            "the last digits (run the rerun from a shell: it takes the study's setting)"
        )
    return "\n".join(lines)


def check_cpu_code(meta: dict, folder) -> None:
    """Refuse to add to the study in ``folder`` (its ``study.json`` ``meta``) chunks
    compiled with another ``xla_cpu_max_isa`` than its finished ones: a case's float32
    bits depend on it (a store without the record was flown uncapped)."""
    stored = meta.get("cpu", {}).get("xla_cpu_max_isa")
    now = cpu_code()["xla_cpu_max_isa"]
    if stored != now:
        want = (
            f"{xla_setup.PORTABLE_ENV}=1 (or --portable-bits)"
            if stored == xla_setup.PORTABLE_ISA
            else f"{xla_setup.PORTABLE_ENV}=0 and without --portable-bits"
        )
        raise C.ConfigError(
            f"--resume: {folder} was flown with {describe_cpu_code(stored)}; this process "
            f"compiles with {describe_cpu_code(now)}. A case's float32 bits depend on it, "
            f"so a study is flown with one setting: resume with {want}, or start a new "
            "study (another --out or study.name)"
        )


def study_complete(folder) -> bool:
    """Whether every chunk of every controller of the study in ``folder`` is stored
    (damaged ones count as missing)."""
    check = _check_store(Path(folder))
    return not any(check.missing.values()) and not check.damaged


def _plan(study) -> list[tuple[int, int]]:
    s = study.study
    return [(i, min(i + s.chunk_size, s.cases)) for i in range(0, s.cases, s.chunk_size)]


def _owned(path: Path, n_chunks: int, rank: int, size: int) -> bool:
    """Whether this process (``rank`` of ``size``) repairs the chunk file ``path``: the
    one that flies that chunk; files that are no chunk of the study go to process 0."""
    index = path.stem.removeprefix("chunk-")
    if index.isdigit() and int(index) < n_chunks and path.name == f"chunk-{int(index):06d}.parquet":
        return int(index) % size == rank
    return rank == 0
