"""Stored results do not move: the default study's per-case metrics for a fixed subset of
cases, bit for bit, and rows of the committed chapter tables (Table 2.1, Table 4.2),
recomputed by their experiments' code paths. What is flown: ``tests/pinned.py``.

A failure here means a change altered results. If that is intended, say why, regenerate
the reference deliberately (``python tests/data/make_pinned.py``) or re-run the experiment
that writes the table, and commit both with the reason.
"""

import json
import os

import pinned as P
import pytest

from jaxfc import xla_setup
from jaxfc.studies import cpu_isa

REFERENCE = json.loads(P.REFERENCE.read_text())
LABELS = list(REFERENCE["controllers"])


@pytest.fixture(scope="module")
def runners():
    # One ChunkRunner (one compile) per autopilot, shared by the tests of this file.
    return P.study_runners()


def test_the_reference_is_of_the_default_study_as_configured_now(runners):
    """Same study (its hash covers the resolved study, base run, vehicle file contents and
    autopilots), every autopilot, the same XLA option and the same cases as pinned."""
    assert REFERENCE["study"] == P.DEFAULT_STUDY.relative_to(P.ROOT).as_posix()
    assert P.study_hash() == REFERENCE["study_hash"]
    assert list(runners) == LABELS
    assert (xla_setup.OPTION in os.environ.get("XLA_FLAGS", "")) == REFERENCE["xla_option"]
    assert REFERENCE["cases"] == list(P.CASES) and REFERENCE["chunk"] == P.CHUNK
    assert {r.cfg.run.t_final_s for r in runners.values()} == {REFERENCE["t_final_s"]}


@pytest.mark.parametrize("label", LABELS)
def test_default_study_cases_are_bit_for_bit_the_pinned_ones(runners, label):
    """Every metric, the status, the failure time and the dispersed values of each pinned
    case, as float32/int32 bit patterns, over the full flight."""
    want = REFERENCE["controllers"][label]
    got = P.fly_cases(runners[label])
    assert list(got["metrics"]) == list(want["metrics"]), "the set of metrics changed"
    changed = [
        f"{name}: case {case} {w} -> {g}"
        for name, (g_bits, w_bits) in {
            **{f"metrics.{k}": (got["metrics"][k], want["metrics"][k]) for k in want["metrics"]},
            "status": (got["status"], want["status"]),
            "fail_time": (got["fail_time"], want["fail_time"]),
        }.items()
        for case, g, w in zip(P.CASES, g_bits["hex"], w_bits["hex"], strict=True)
        if g != w
    ]
    assert not changed, f"{label}: {len(changed)} values changed:\n" + "\n".join(changed[:20])
    assert got["values"] == want["values"], f"{label}: the dispersed values changed"
    assert got == want


def _compare_rows(rows, stored, key, rtol: float = 0.0):
    by_key = {tuple(r[k] for k in key): r for r in stored}
    assert rows, "nothing was recomputed"
    for row in rows:
        k = tuple(str(row[c]) for c in key)
        assert k in by_key, f"{k}: not in the committed table"
        want = by_key[k]
        assert list(row) == list(want), f"{k}: the table's columns changed"
        changed = {c: (want[c], row[c]) for c in row if not P.same_cell(want[c], row[c], rtol)}
        assert not changed, f"{k}: committed -> recomputed {changed}"


def test_table_2_1_rows_reproduce_the_committed_table():
    """``experiments/results/ch2_guidance/table.csv`` (every column, to every digit it
    stores) for the autopilots of ``pinned.CH2_CONTROLLERS``."""
    rows = P.ch2_rows()
    assert len(rows) == len(P.CH2_CONTROLLERS)
    _compare_rows(rows, P.read_table(P.CH2_TABLE), ("controller",))


def test_table_4_2_rows_reproduce_the_committed_table():
    """``experiments/results/ch4_landing/table.csv`` (every column, to every digit it
    stores) for every case of the update law ``pinned.CH4_CONTROLLER``: to the bit on a
    CPU of the instruction set recorded beside the table, to ``pinned.CROSS_ISA_RTOL``
    on another (the text columns, status and remarks, exactly on both)."""
    rows = P.ch4_rows()
    stored = P.read_table(P.CH4_TABLE)
    assert len(rows) == sum(r["controller"] == P.CH4_CONTROLLER for r in stored) == 6
    made_on = P.made_on(P.CH4_TABLE)
    assert made_on is not None, "the table records the instruction set it was made on"
    rtol = 0.0 if made_on == cpu_isa() else P.CROSS_ISA_RTOL
    _compare_rows(rows, stored, ("case", "controller"), rtol)
