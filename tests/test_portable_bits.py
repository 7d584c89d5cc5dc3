"""Portable bits (``JAXFC_PORTABLE_BITS=1``, ``jaxfc mc --portable-bits``): XLA's CPU code
capped at SSE4.2, so a Monte Carlo case's float32 bits do not depend on its batch width.

The default study's flexible loop over 5 s, case 0 flown alone (a chunk of 1, padded to
the narrow batch of 8) and in a chunk of 24 (the wide vector code): under default flags
on an AVX2/FMA CPU its peak deflection differs in the last bit between the two, with
portable bits every metric is the same bit for bit. Both processes run at once, each
compiling its two chunk programs.
"""

import json
import os
import platform
import subprocess
import sys

import pyarrow.compute as pc
import pytest

from jaxfc.studies import cpu_isa, read_results

OVERRIDES = [
    "study.controllers=['adaptive_quadratic']",
    "study.envelope_cases=0",
    "run.t_final_s=5.0",
]

PROBE = """
import json, os, sys
import jaxfc  # first: it sets XLA_FLAGS before JAX starts
from jaxfc.app import main
from jaxfc.studies import cpu_code, run_study
from jaxfc.vehicles import PROJECT_CONFIGS

out, portable, overrides = sys.argv[1], sys.argv[2] == "1", json.loads(sys.argv[3])
path = str(PROJECT_CONFIGS / "studies" / "default.toml")
wide = ["study.name='wide'", "study.cases=24", "study.chunk_size=24", *overrides]
flag = ["--portable-bits"] if portable else []
assert main(["mc", path, *wide, "--out", out, "--devices", "1", *flag]) == 0
one = ["study.name='one'", "study.cases=1", "study.chunk_size=1", *overrides]
run_study(path, out, one, progress=False)
print(json.dumps({"xla_flags": os.environ.get("XLA_FLAGS", ""), "cpu": cpu_code()}))
"""

METRICS = ("iae", "peak_alpha", "control_effort", "peak_deflection")


def _case0(folder) -> dict:
    t = read_results(folder)
    row = t.filter(pc.equal(t["case"], 0))
    return {m: row[m][0].as_py() for m in METRICS}


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="an x86-64 option")
def test_portable_bits_make_a_case_the_same_at_every_batch_width(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAXFC_PORTABLE_BITS")}
    env["JAX_PLATFORMS"] = "cpu"
    procs = {
        p: subprocess.Popen(
            [sys.executable, "-c", PROBE, str(tmp_path / p), p, json.dumps(OVERRIDES)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for p in ("0", "1")
    }
    probes = {}
    for p, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=600)
        assert proc.returncode == 0, stderr[-3000:]
        probes[p] = json.loads(stdout.strip().splitlines()[-1])
    assert "--xla_cpu_max_isa=SSE4_2" in probes["1"]["xla_flags"]
    assert "xla_cpu_max_isa" not in probes["0"]["xla_flags"]
    for p, cap in (("0", None), ("1", "SSE4_2")):
        for name in ("wide", "one"):
            meta = json.loads((tmp_path / p / name / "study.json").read_text())
            assert meta["cpu"] == {"isa": cpu_isa(), "xla_cpu_max_isa": cap}
    default = {w: _case0(tmp_path / "0" / w) for w in ("one", "wide")}
    portable = {w: _case0(tmp_path / "1" / w) for w in ("one", "wide")}
    assert portable["one"] == portable["wide"]  # bit for bit (float64 columns of float32s)
    for m in METRICS:  # the same flight, rounded differently
        assert portable["one"][m] == pytest.approx(default["one"][m], rel=1e-4)
    if cpu_isa() == "x86_64-avx2-fma":  # where the difference was measured
        assert default["one"] != default["wide"]
        assert default["one"]["peak_deflection"] != default["wide"]["peak_deflection"]
