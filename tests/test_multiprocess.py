"""Studies flown by several processes into one folder: a job array (no coordinator) and
``jax.distributed`` (a localhost coordinator), each leaving the one-process store bit for
bit, also after one of its processes is killed and the study resumed."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import stores

from jaxfc.config import ConfigError

ROOT, BASE, SHORT, _study = stores.ROOT, stores.BASE, stores.SHORT, stores.study
_table = stores.table
_assert_same = stores.assert_same
reference = stores.reference


def _chunk_files(results) -> dict:
    """Each chunk file's ``(inode, modification time)``: what re-flying or rewriting a
    chunk changes."""
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in results.glob("*/*.parquet")}


def _assert_completed_without_reflying(folder, before: dict, ref) -> None:
    """The 16-case, 8-chunk store is complete, every chunk file of ``before`` is as it was,
    its cases are the one-process study's bit for bit, and its report is complete."""
    after = _chunk_files(folder / "results")
    assert sorted(after) == [f"chunk-{j:06d}.parquet" for j in range(8)]
    assert {n: after[n] for n in before} == before  # none re-flown or rewritten
    t = _table(folder)
    assert list(t["case"]) == list(range(16)) and set(t["status"]) == {"OK"}
    _assert_same({k: v[:8] for k, v in t.items()}, ref)  # case i is case i of any study
    assert (folder / "report.md").is_file()
    assert "Incomplete study" not in (folder / "report.md").read_text()


def test_a_killed_job_array_process_resumes_its_share_and_nothing_is_flown_twice(
    tmp_path, reference
):
    """Two job-array processes started at once over eight chunks (``--process-id K
    --num-processes 2``, no coordinator: process k flies chunks k, k + 2, ... into one
    folder); process 1 is killed after its first chunk while process 0 completes its
    share, with one compile. The study is then incomplete and has no report. Process 1
    resumed flies only its missing chunks: every chunk file written before the kill is
    left as it was, the store is complete, its cases are the one-process study's bit for
    bit, and the process that completes it writes the report."""
    _, ref = reference
    study = _study(tmp_path, name="array_killed", cases=16, chunk=2)
    out = tmp_path / "out"
    folder = out / "array_killed"
    results = folder / "results"

    def cmd(k, *extra):
        return [
            sys.executable, "-m", "jaxfc", "mc", str(study), *SHORT, "--out", str(out),
            "--devices", "1", "--process-id", str(k), "--num-processes", "2", *extra,
        ]  # fmt: skip

    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first = subprocess.Popen(cmd(0), **quiet)
    second = subprocess.Popen(cmd(1), start_new_session=True, **quiet)
    deadline = time.time() + 240
    while time.time() < deadline and not list(results.glob("*/chunk-000001.parquet")):
        time.sleep(0.01)
    os.killpg(second.pid, signal.SIGKILL)
    second.wait()
    assert first.wait(timeout=300) == 0
    before = _chunk_files(results)
    odd = sorted(n for n in before if int(n[6:12]) % 2)
    assert {"chunk-000000.parquet", "chunk-000002.parquet"} <= set(before)
    assert 1 <= len(odd) < 4, f"the kill should land mid-share (process 1 wrote {odd})"
    assert not (folder / "report.md").exists()
    (timing,) = json.loads((folder / "timings.process-0.json").read_text())
    assert [t["compiles"] for t in timing.values()] == [1]
    resumed = subprocess.run(cmd(1, "--resume"), capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    _assert_completed_without_reflying(folder, before, ref)
    assert "wrote" in resumed.stdout


def test_job_array_numbers_come_from_flags_or_the_scheduler_and_are_checked(monkeypatch):
    from jaxfc.studies import job_array_share

    for var in (
        "JAXFC_PROCESS_ID",
        "JAXFC_NUM_PROCESSES",
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_MIN",
        "SLURM_ARRAY_TASK_COUNT",
    ):
        monkeypatch.delenv(var, raising=False)
    assert job_array_share() is None
    assert job_array_share(1, 3) == (1, 3)
    monkeypatch.setenv("SLURM_ARRAY_TASK_ID", "12")
    monkeypatch.setenv("SLURM_ARRAY_TASK_MIN", "10")
    monkeypatch.setenv("SLURM_ARRAY_TASK_COUNT", "4")
    assert job_array_share() == (2, 4)  # task ids 10..13 are processes 0..3
    monkeypatch.setenv("JAXFC_PROCESS_ID", "0")
    monkeypatch.setenv("JAXFC_NUM_PROCESSES", "2")
    assert job_array_share() == (0, 2)  # jaxfc's own variables come before the scheduler's
    with pytest.raises(ConfigError, match=r"--process-id = 2: must be in 0 \.\. 1"):
        job_array_share(2, 2)
    with pytest.raises(ConfigError, match=r"--num-processes = 0: must be at least 1"):
        job_array_share(0, 0)
    with pytest.raises(ConfigError, match=r"give both"):
        job_array_share(1, None)
    monkeypatch.setenv("JAXFC_PROCESS_ID", "x")
    with pytest.raises(ConfigError, match=r"JAXFC_PROCESS_ID = 'x': must be a whole number"):
        job_array_share()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_a_killed_jax_distributed_process_is_resumed_and_nothing_is_flown_twice(
    tmp_path, reference
):
    """Two ``JAXFC_DISTRIBUTED=1`` processes over eight chunks; process 1 is killed
    (``SIGKILL``) after its first chunk. With ``JAXFC_DISTRIBUTED_HEARTBEAT_S=5`` JAX's
    coordinator (in process 0) declares it dead after 5 s and aborts process 0, whether it
    is still flying or waiting for process 1 at shutdown. The two processes started again
    with ``--resume`` complete the store, as two processes fill one (process k flies
    chunks k, k + 2, ...): every chunk file written before is left as it was (same inode
    and modification time: nothing flown twice), the cases are the uninterrupted
    one-process study's, bit for bit, and process 1 flew its share with one compile."""
    _, ref = reference
    study = _study(tmp_path, name="dist_killed", cases=16, chunk=2)
    out = tmp_path / "out"
    folder = out / "dist_killed"
    results = folder / "results"

    def start(k, port, *extra):
        env = dict(
            os.environ,
            JAXFC_DISTRIBUTED="1",
            JAXFC_DISTRIBUTED_HEARTBEAT_S="5",
            JAX_PLATFORMS="cpu",
            JAX_COORDINATOR_ADDRESS=f"localhost:{port}",
            JAX_NUM_PROCESSES="2",
            JAX_PROCESS_ID=str(k),
        )
        cmd = [sys.executable, "-m", "jaxfc", "mc", str(study), *SHORT, "--out", str(out)]
        return subprocess.Popen(
            [*cmd, "--devices", "1", *extra],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )

    port = _free_port()
    first, second = start(0, port), start(1, port)
    deadline = time.time() + 240
    while time.time() < deadline and not list(results.glob("*/chunk-000001.parquet")):
        time.sleep(0.01)
    os.killpg(second.pid, signal.SIGKILL)
    second.communicate()
    try:  # JAX's default heartbeat timeout would keep it waiting for 100 s
        _, stderr = first.communicate(timeout=90)
    except subprocess.TimeoutExpired:
        os.killpg(first.pid, signal.SIGKILL)
        first.communicate()
        pytest.fail("process 0 still ran 90 s after the kill: the 5 s heartbeat was not used")
    assert first.returncode in (0, -signal.SIGABRT), stderr[-3000:]
    before = _chunk_files(results)
    odd = sorted(n for n in before if int(n[6:12]) % 2)
    assert 1 <= len(odd) < 4, f"the kill should land mid-share (process 1 wrote {odd})"
    assert not (folder / "report.md").exists()
    port = _free_port()
    resumed = [start(k, port, "--resume") for k in range(2)]
    for p in resumed:
        _, stderr = p.communicate(timeout=300)
        assert p.returncode == 0, stderr[-3000:]
    _assert_completed_without_reflying(folder, before, ref)
    # Process 1 (killed before it logged) flew its missing chunks with one compile.
    (timing,) = json.loads((folder / "timings.process-1.json").read_text())
    assert [t["compiles"] for t in timing.values()] == [1]


def test_the_distributed_timeouts_come_from_the_environment_and_are_checked():
    from jaxfc.studies import distributed_timeouts

    assert distributed_timeouts({}) == {}
    assert distributed_timeouts({"JAXFC_DISTRIBUTED_HEARTBEAT_S": "7"}) == {
        "heartbeat_timeout_seconds": 7
    }
    assert distributed_timeouts({"JAXFC_DISTRIBUTED_SHUTDOWN_S": "900"}) == {
        "shutdown_timeout_seconds": 900
    }
    for var in ("JAXFC_DISTRIBUTED_HEARTBEAT_S", "JAXFC_DISTRIBUTED_SHUTDOWN_S"):
        for bad, rule in (("0", "must be at least 1"), ("2.5", "must be a whole number")):
            with pytest.raises(ConfigError, match=f"{var} = .*{rule}"):
                distributed_timeouts({var: bad})
