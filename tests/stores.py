"""Helpers shared by the tests of study stores: a store's table as arrays, the
bit-for-bit comparison of two of them, and the small rigid study (``STUDY``, ``study``)
with its uninterrupted reference store (the ``reference`` fixture)."""

from __future__ import annotations

import os

import pytest

from jaxfc.studies import read_results, run_study


def table(folder) -> dict:
    """A study folder's results as ``{column: numpy array}``."""
    t = read_results(folder)
    return {c: t[c].to_numpy(zero_copy_only=False) for c in t.column_names}


def assert_same(a: dict, b: dict) -> None:
    """Two stores' tables are the same: float columns to the bit, the others by value."""
    assert a.keys() == b.keys()
    for k in a:
        if a[k].dtype.kind == "f":
            assert a[k].tobytes() == b[k].tobytes(), k
        else:
            assert list(a[k]) == list(b[k]), k


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BASE = os.path.join(ROOT, "configs", "runs", "ch2_wind_guidance.toml").replace("\\", "/")

STUDY = """
[study]
name = "{name}"
base = "{base}"
controller_set = "{root}/configs/controllers/chapter2.toml"
controllers = ["adaptive_pid"]
cases = {cases}
chunk_size = {chunk}
seed = 7
envelope_cases = 0

[dispersions.thrust]
dist = "uniform"
low = -0.1
high = 0.1

[dispersions.aero]
dist = "truncnormal"
std = 0.1
sigmas = 3.0

[dispersions.rate_noise]
dist = "uniform"
low = 0.02
high = 0.1

[dispersions.wind_gust_amplitude]
dist = "uniform"
low = 0.0
high = 15.0
{extra}
"""


def study(tmp_path, name="s", cases=8, chunk=4, extra=""):
    """The 8-case rigid study file ``STUDY`` written to ``tmp_path``."""
    p = tmp_path / f"{name}.toml"
    p.write_text(
        STUDY.format(
            name=name,
            base=BASE,
            root=ROOT.replace("\\", "/"),
            cases=cases,
            chunk=chunk,
            extra=extra,
        )
    )
    return p


SHORT = ["run.t_final_s=3.0"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted 8-case study in chunks of 4: the result every variant must equal
    (module-scoped: a test module that imports it flies it once)."""
    tmp = tmp_path_factory.mktemp("ref")
    folder = run_study(study(tmp), tmp / "out", SHORT, progress=False)
    return folder, table(folder)
