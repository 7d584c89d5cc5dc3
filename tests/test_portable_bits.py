"""Portable bits (``JAXFC_PORTABLE_BITS=1``, ``jaxfc mc --portable-bits``): XLA's CPU code
capped at SSE4.2, so a Monte Carlo case's float32 bits do not depend on its batch width.

The default study's loop (flexible vehicle, gain-scheduled PID, 100 s), case 0
flown alone (a chunk of 1, padded to the narrow batch of 8) and in a chunk of 24 (the
wide vector code). Under default flags (this process) on an AVX2/FMA CPU its metrics
differ between the two; with ``--portable-bits`` (a subprocess, run meanwhile: XLA reads
its flags when JAX starts) they are the same bit for bit. The gain-scheduled PID's chunk
program is the cheapest of the default study's to compile (about 16 s of CPU each).
"""

import json
import os
import platform
import subprocess
import sys

import jax
import numpy as np
import pyarrow.compute as pc
import pytest

from jaxfc.loops import to_report_units
from jaxfc.studies import (
    ChunkRunner,
    build_spec,
    cpu_isa,
    load_study,
    read_results,
    with_controller,
)
from jaxfc.vehicles import PROJECT_CONFIGS

DEFAULT = PROJECT_CONFIGS / "studies" / "default.toml"
LABEL = "Gain-scheduled PID"

PROBE = """
import sys
import jaxfc  # first: it sets XLA_FLAGS before JAX starts
from jaxfc.app import main
from jaxfc.studies import run_study

path, out = sys.argv[1], sys.argv[2]
overrides = ["study.controllers=['gain_scheduled_pid']", "study.envelope_cases=0"]
wide = ["study.name='wide'", "study.cases=24", "study.chunk_size=24", *overrides]
assert main(["mc", path, *wide, "--out", out, "--devices", "1", "--portable-bits"]) == 0
run_study(path, out, ["study.name='one'", "study.cases=1", "study.chunk_size=1", *overrides])
"""

METRICS = ("iae", "peak_alpha", "control_effort", "peak_deflection")


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="an x86-64 option")
@pytest.mark.skipif(
    "xla_cpu_max_isa" in os.environ.get("XLA_FLAGS", ""), reason="this process caps the ISA"
)
def test_portable_bits_make_a_case_the_same_at_every_batch_width(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAXFC_PORTABLE_BITS")}
    env["JAX_PLATFORMS"] = "cpu"
    portable = subprocess.Popen(
        [sys.executable, "-c", PROBE, str(DEFAULT), str(tmp_path)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # Meanwhile, under default flags: the same case at the two widths.
    study, base, controllers = load_study(DEFAULT)
    cfg = with_controller(base, controllers[LABEL], save_history=False)
    device = jax.local_devices()[:1]
    narrow = ChunkRunner(cfg, build_spec(study), 1, 0, devices=device).run(np.array([0]))[0]
    wide = ChunkRunner(cfg, build_spec(study), 24, 0, devices=device).run(np.arange(24))[0]
    narrow = {k: float(v[0]) for k, v in to_report_units(narrow).items() if k in METRICS}
    wide = {k: float(v[0]) for k, v in to_report_units(wide).items() if k in METRICS}
    _, stderr = portable.communicate(timeout=600)
    assert portable.returncode == 0, stderr[-3000:]

    stored = {}
    for name in ("one", "wide"):
        meta = json.loads((tmp_path / name / "study.json").read_text())
        assert meta["cpu"] == {"isa": cpu_isa(), "xla_cpu_max_isa": "SSE4_2"}
        t = read_results(tmp_path / name)
        row = t.filter(pc.equal(t["case"], 0))
        stored[name] = {m: row[m][0].as_py() for m in METRICS}
    assert stored["one"] == stored["wide"]  # bit for bit (float64 columns of float32s)
    for m in METRICS:  # the same flight, rounded differently
        assert stored["one"][m] == pytest.approx(narrow[m], rel=1e-4)
    if cpu_isa() == "x86_64-avx2-fma":  # where the difference was measured
        assert narrow != wide
