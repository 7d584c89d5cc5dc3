"""The study store under faults: damaged chunks named, refused and re-flown; a full disk;
one writer at a time; a study's precision (``run.precision``) in its hash and never mixed.

Every study here flies the same program (same base run, dispersions, seed and chunk
width), so the module compiles it once and shares it (``shared_program``); the studies
then cost milliseconds of flight each.
"""

import errno
import json
import os
import shutil
import socket
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest
from stores import SHORT
from stores import assert_same as _assert_same
from stores import study as _study
from stores import table as _table

from jaxfc.app import main
from jaxfc.config import ConfigError, config_hash
from jaxfc.studies import ChunkRunner, StoreError, StudyLock, check_store, read_results
from jaxfc.studies import _montecarlo as M
from jaxfc.studies import _store as store

FLOWN = []  # the first case of every chunk flown, in order


@pytest.fixture(scope="module", autouse=True)
def shared_program():
    """One compiled chunk program for the module, keyed by what determines it."""
    cache, real = {}, ChunkRunner

    def runner(
        base, spec, chunk_size, seed, table=None, devices=None, controller=None, margin_times=()
    ):
        key = (config_hash(base), json.dumps(spec.summary()), chunk_size, seed, table is None)
        key += (json.dumps(controller, sort_keys=True), tuple(margin_times))
        if key not in cache:
            r = cache[key] = real(
                base, spec, chunk_size, seed, table, devices, controller, margin_times
            )
            run = r.run
            r.run = lambda cases: (FLOWN.append(int(cases[0])), run(cases))[1]
        return cache[key]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(M, "ChunkRunner", runner)
        yield


def _fly(tmp, out, name="s", cases=8, resume=False):
    study = _study(tmp, name=name, cases=cases, chunk=2)
    return M.run_study(study, tmp / out, SHORT, resume=resume, progress=False)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The undamaged store: 8 cases in 4 chunks of 2; and a second study's store (16
    cases, another name, so another hash) to copy foreign chunks from."""
    tmp = tmp_path_factory.mktemp("store")
    ref = _fly(tmp, "ref")
    other = _fly(tmp, "other", name="other", cases=16)
    return ref, other


def _files(folder):
    """Every file under ``folder`` (hidden ones too) -> its bytes."""
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _copy(ref, tmp_path):
    """A copy of the reference store where ``jaxfc mc STUDY --out OUT --resume`` finds it."""
    dst = tmp_path / "out" / "s"
    shutil.copytree(ref, dst)
    return dst


def _cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err


RESULTS = "results/adaptive_pid"


def _damage(folder, other):
    """Chunk 1 truncated to 100 bytes, four bytes flipped in chunk 2, chunk 3 replaced by
    chunk 5 of another study."""
    d = folder / RESULTS
    c1 = d / "chunk-000001.parquet"
    c1.write_bytes(c1.read_bytes()[:100])
    c2 = d / "chunk-000002.parquet"
    b = bytearray(c2.read_bytes())
    mid = len(b) // 2
    b[mid : mid + 4] = bytes(x ^ 0xFF for x in b[mid : mid + 4])
    c2.write_bytes(bytes(b))
    shutil.copy(other / RESULTS / "chunk-000005.parquet", d / "chunk-000003.parquet")


DAMAGE = {
    "chunk-000001.parquet": "truncated: 100 bytes",
    "chunk-000002.parquet": "its contents differ from what was written",
    "chunk-000003.parquet": "it is chunk 5 of 'Adaptive PID' of another study",
}


def test_every_chunk_has_a_record_of_its_rows_and_checksum(reference):
    ref, _ = reference
    meta = json.loads((ref / "study.json").read_text())
    assert meta["store"]["checksum"] == "sha256"
    for j in range(4):
        chunk = ref / RESULTS / f"chunk-{j:06d}.parquet"
        rec = json.loads(chunk.with_suffix(".json").read_text())
        assert rec["rows"] == pq.read_metadata(chunk).num_rows == 2
        assert rec["cases"] == [2 * j, 2 * j + 2] and rec["study_hash"] == meta["hash"]
        assert rec["bytes"] == chunk.stat().st_size
    assert not list(ref.rglob(".*"))  # no temporary file and no lock left behind


def test_report_and_rerun_refuse_a_damaged_store_naming_each_chunk(reference, tmp_path, capsys):
    ref, other = reference
    folder = _copy(ref, tmp_path)
    _damage(folder, other)
    rc, err = _cli(capsys, "report", folder)
    assert rc == 3 and err.startswith("jaxfc: error: ")
    for name, problem in DAMAGE.items():
        assert f"{RESULTS}/{name}: {problem}" in err
    assert "chunk-000000.parquet" not in err and "--resume" in err
    assert not (folder / "report.md").exists()
    with pytest.raises(StoreError, match="3 damaged chunk"):
        read_results(folder)
    rc, err = _cli(capsys, "mc", "rerun", folder, "--case", 3)  # case 3 is in chunk 1
    assert rc == 3 and f"{RESULTS}/chunk-000001.parquet: truncated" in err
    assert "chunk-000002" not in err  # only the case's own chunk is read
    assert not (folder / "reruns").exists()


def test_resume_re_flies_exactly_the_damaged_chunks_and_restores_the_store(
    reference, tmp_path, capsys
):
    ref, other = reference
    folder = _copy(ref, tmp_path)
    _damage(folder, other)
    study = _study(tmp_path, name="s", cases=8, chunk=2)
    FLOWN.clear()
    rc, err = _cli(capsys, "mc", study, *SHORT, "--out", tmp_path / "out", "--resume")
    assert rc == 0, err
    assert FLOWN == [2, 4, 6]  # chunks 1, 2, 3 and nothing else
    for name, problem in DAMAGE.items():
        assert f"damaged chunk {RESULTS}/{name} ({problem}" in err
    now, before = _files(folder / "results"), _files(ref / "results")
    assert now == before  # bit for bit, chunks and records
    assert sorted(p.name for p in (folder / "damaged" / "adaptive_pid").iterdir()) == [
        "chunk-000001.json",
        "chunk-000001.parquet",
        "chunk-000002.json",
        "chunk-000002.parquet",
        "chunk-000003.json",
        "chunk-000003.parquet",
    ]
    assert (folder / "report.md").is_file() and not (folder / "study.lock").exists()


def test_a_full_disk_leaves_the_finished_chunks_and_no_part_of_the_failed_one(
    reference, tmp_path, capsys, monkeypatch
):
    ref, _ = reference
    real, calls = store._write_parquet, []

    def disk_full_on_the_second_chunk(table, path):
        calls.append(path)
        if len(calls) == 2:
            real(table, path)
            path.write_bytes(path.read_bytes()[:700])  # what made it to disk
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        real(table, path)

    monkeypatch.setattr(store, "_write_parquet", disk_full_on_the_second_chunk)
    study = _study(tmp_path, name="s", cases=8, chunk=2)
    rc, err = _cli(capsys, "mc", study, *SHORT, "--out", tmp_path / "out")
    assert rc == 3 and "jaxfc: error: writing chunk 1 of 'Adaptive PID'" in err
    assert "no space left on the device" in err and "--resume" in err
    folder = tmp_path / "out" / "s"
    assert sorted(str(p) for p in _files(folder)) == [
        f"{RESULTS}/chunk-000000.json",
        f"{RESULTS}/chunk-000000.parquet",
        "study.json",
    ]
    assert check_store(folder).damaged == []
    rc, err = _cli(capsys, "report", folder)  # an unfinished study is reported as such
    assert rc == 0, err
    assert "not yet flown: 6 cases of Adaptive PID" in (folder / "report.md").read_text()
    monkeypatch.setattr(store, "_write_parquet", real)
    M.run_study(study, tmp_path / "out", SHORT, resume=True, progress=False)
    assert _files(folder / "results") == _files(ref / "results")


def _legacy(folder):
    """``folder`` as stores were written before records: no records, no chunk identity in
    the Parquet metadata, no "store" entry in study.json."""
    meta = json.loads((folder / "study.json").read_text())
    del meta["store"]
    (folder / "study.json").write_text(json.dumps(meta))
    for chunk in (folder / RESULTS).glob("chunk-*.parquet"):
        chunk.with_suffix(".json").unlink()
        pq.write_table(pq.read_table(chunk).replace_schema_metadata(None), chunk)


def test_a_store_written_before_records_is_read_and_checked_for_rows_and_cases(reference, tmp_path):
    ref, _ = reference
    folder = _copy(ref, tmp_path)
    _legacy(folder)
    _assert_same(_table(folder), _table(ref))
    d = folder / RESULTS
    (d / "chunk-000001.parquet").write_bytes((d / "chunk-000001.parquet").read_bytes()[:100])
    shutil.copy(d / "chunk-000000.parquet", d / "chunk-000002.parquet")
    problems = {x.path.name: x.problem for x in check_store(folder).damaged}
    assert problems.keys() == {"chunk-000001.parquet", "chunk-000002.parquet"}
    assert problems["chunk-000001.parquet"].startswith("unreadable as Parquet")
    assert problems["chunk-000002.parquet"] == "holds cases 0..1; the chunk is cases 4..5"
    FLOWN.clear()
    _fly(tmp_path, "out", resume=True)
    assert FLOWN == [2, 4]
    assert check_store(folder).damaged == []
    _assert_same(_table(folder), _table(ref))
    assert (d / "chunk-000001.json").is_file() and not (d / "chunk-000000.json").exists()


def test_a_second_writer_is_refused_with_the_holders_pid_and_host(tmp_path, capsys):
    study = _study(tmp_path, name="s", cases=8, chunk=2)
    folder = tmp_path / "out" / "s"
    folder.mkdir(parents=True)
    with StudyLock(folder):  # a live study holds the folder
        for extra in ([], ["--resume"]):
            rc, err = _cli(capsys, "mc", study, *SHORT, "--out", tmp_path / "out", *extra)
            assert rc == 3
            assert (
                f"held by another study: process {os.getpid()} on host {socket.gethostname()}"
                in err
            )
        assert [p.name for p in folder.iterdir()] == ["study.lock"]  # nothing else written
    assert not (folder / "study.lock").exists()


def _lock_file(folder, **holder):
    info = {"pid": os.getpid(), "host": socket.gethostname(), "run": "another run"}
    (folder / "study.lock").write_text(json.dumps({**info, **holder}))


def _dead_pid():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_lock_left_by_a_dead_process_is_taken_over(reference, tmp_path, capsys):
    ref, _ = reference
    folder = _copy(ref, tmp_path)
    pid = _dead_pid()
    _lock_file(folder, pid=pid)
    FLOWN.clear()
    _fly(tmp_path, "out", resume=True)  # a complete store: nothing to fly
    assert FLOWN == []
    assert (
        f"taking over {folder / 'study.lock'}: its holder, process {pid}" in capsys.readouterr().err
    )
    assert not (folder / "study.lock").exists()


def test_lock_holders_alive_gone_reused_remote_and_of_the_same_run(tmp_path, monkeypatch):
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        _lock_file(tmp_path, pid=live.pid, process_start=store._start_time(live.pid))
        with pytest.raises(StoreError, match=f"process {live.pid} on host .* still running"):
            StudyLock(tmp_path).acquire()
        # The same pid, started at another time: the pid was reused, the holder is gone.
        _lock_file(tmp_path, pid=live.pid, process_start="S:1")
        StudyLock(tmp_path).acquire().release()
        assert not (tmp_path / "study.lock").exists()
    finally:
        live.kill()
        live.wait()
    _lock_file(tmp_path, pid=1, host="elsewhere.example")
    with pytest.raises(StoreError, match="process 1 on host elsewhere.example .* another host"):
        StudyLock(tmp_path).acquire()
    (tmp_path / "study.lock").unlink()
    # The processes of one distributed run share the folder; another run does not.
    monkeypatch.setenv("JAXFC_DISTRIBUTED", "1")
    monkeypatch.setenv("JAX_COORDINATOR_ADDRESS", "localhost:4321")
    first = StudyLock(tmp_path).acquire()
    second = StudyLock(tmp_path).acquire()
    assert first.owner and not second.owner and "localhost:4321" in first.run
    second.release()
    assert (tmp_path / "study.lock").exists()
    monkeypatch.delenv("JAXFC_DISTRIBUTED")
    with pytest.raises(StoreError, match="held by another study"):
        StudyLock(tmp_path).acquire()
    first.release()
    assert not (tmp_path / "study.lock").exists()


def test_run_precision_is_validated_and_hashed_and_the_default_hash_is_unchanged():
    import hashlib
    from pathlib import Path

    from stores import BASE

    from jaxfc.config import ConfigError, load_config

    with pytest.raises(ConfigError, match=r"run\.precision.*float16"):
        load_config(BASE, ["run.precision='float16'"])
    f32, f64 = load_config(BASE), load_config(BASE, ["run.precision='float64'"])
    assert f32.run.precision == "float32" and config_hash(f32) != config_hash(f64)
    # A float32 config hashes as it did before run.precision (and the coefficient
    # vehicles' table factors) existed.
    from jaxfc.vehicles import PERTURBATIONS

    d = f32.to_dict()
    del d["run"]["precision"]
    for k, p in PERTURBATIONS.items():
        if p.vehicle == "coefficients":
            del d["perturbation"][k]
    d["vehicle"] = {**d["vehicle"], "file": Path(f32.vehicle.file).name}
    old = hashlib.sha256(json.dumps(d, sort_keys=True).encode())
    old.update(Path(f32.vehicle.file).read_bytes())
    assert config_hash(f32) == old.hexdigest()[:16]


def test_a_float64_study_builds_and_traces_in_float64_and_cannot_resume_a_float32_one(
    reference, tmp_path, capsys
):
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from jaxfc.studies import build_spec, load_study, study_hash, with_controller

    ref, _ = reference
    folder = _copy(ref, tmp_path)
    study = _study(tmp_path, name="s", cases=8, chunk=2)
    rc, err = _cli(
        capsys,
        "mc",
        study,
        *SHORT,
        "run.precision='float64'",
        "--out",
        tmp_path / "out",
        "--resume",
    )
    assert rc == 2 and "flown with run.precision = 'float32'" in err
    assert "cannot be mixed into it" in err
    assert _files(folder / "results") == _files(ref / "results")
    s, base, controllers = load_study(study, [*SHORT, "run.precision='float64'"])
    assert study_hash(s, base, controllers) != json.loads((ref / "study.json").read_text())["hash"]
    cfg = with_controller(base, controllers["Adaptive PID"], save_history=False)
    runner = ChunkRunner(cfg, build_spec(s), 2, 7, devices=jax.local_devices()[:1])
    leaves = jax.tree_util.tree_leaves(eqx.filter(runner.loop, eqx.is_inexact_array))
    assert {str(leaf.dtype) for leaf in leaves} == {"float64"}
    assert str(runner.values(np.arange(4)).dtype) == "float64"
    with runner.precision():
        out = jax.eval_shape(runner._chunk, runner.loop, jnp.arange(8, dtype=jnp.int32))
    assert {str(x.dtype) for x in jax.tree_util.tree_leaves(out)} == {"float64", "int32"}


@pytest.mark.skipif(
    "xla_cpu_max_isa" in os.environ.get("XLA_FLAGS", ""), reason="this process caps the ISA"
)
def test_a_study_records_its_cpu_code_and_resume_refuses_to_mix_it(
    reference, tmp_path, capsys, monkeypatch
):
    """``study.json`` records the CPU code (the machine's ISA, XLA's ``xla_cpu_max_isa``);
    a resume compiled with the other setting (portable bits or not) is refused, naming
    both, and leaves the store as it was; a matching one goes on."""
    from jaxfc.studies import cpu_code_summary, cpu_isa

    ref, _ = reference
    meta = json.loads((ref / "study.json").read_text())
    assert meta["cpu"] == {"isa": cpu_isa(), "xla_cpu_max_isa": None}
    study = _study(tmp_path, name="s", cases=8, chunk=2)
    resume = ("mc", study, *SHORT, "--out", tmp_path / "out", "--resume")
    folder = _copy(ref, tmp_path)
    meta["cpu"]["xla_cpu_max_isa"] = "SSE4_2"  # as if flown with JAXFC_PORTABLE_BITS=1
    (folder / "study.json").write_text(json.dumps(meta))
    rc, err = _cli(capsys, *resume)
    assert rc == 2 and "flown with xla_cpu_max_isa = SSE4_2 (portable bits" in err
    assert "compiles with xla_cpu_max_isa not set" in err
    assert "resume with JAXFC_PORTABLE_BITS=1 (or --portable-bits)" in err
    rc, err = _cli(capsys, *resume, "--portable-bits")  # too late: JAX runs in this process
    assert rc == 2 and "--portable-bits: portable bits" in err and "before JAX starts" in err
    assert _files(folder / "results") == _files(ref / "results")
    # The same process as if started with JAXFC_PORTABLE_BITS=1.
    monkeypatch.setenv("JAXFC_PORTABLE_BITS", "1")
    with pytest.raises(ConfigError, match="JAX started its backend before jaxfc could set it"):
        M.cpu_code()
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", "") + " --xla_cpu_max_isa=SSE4_2")
    assert M.run_study(study, tmp_path / "out", SHORT, resume=True, progress=False) == folder
    shutil.copy(ref / "study.json", folder / "study.json")  # flown uncapped
    rc, err = _cli(capsys, *resume)
    assert rc == 2 and "flown with xla_cpu_max_isa not set" in err
    assert "compiles with xla_cpu_max_isa = SSE4_2" in err
    assert "resume with JAXFC_PORTABLE_BITS=0 and without --portable-bits" in err
    monkeypatch.setenv("JAXFC_PORTABLE_BITS", "maybe")
    rc, err = _cli(capsys, *resume)
    assert rc == 2 and "JAXFC_PORTABLE_BITS = 'maybe': must be 1 (portable bits) or 0" in err
    # What jaxfc mc rerun prints about it.
    assert "they differ" in cpu_code_summary("SSE4_2", None)
    same = cpu_code_summary("SSE4_2", "SSE4_2")
    assert "they differ" not in same and same.count("xla_cpu_max_isa = SSE4_2") == 2
