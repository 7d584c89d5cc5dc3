"""Monte Carlo studies of the HL-20 approach-and-landing loop: per-case identity across
chunk sizes and resumption, reruns, the landing dispersion registry, refused configs and
the report (short horizons: 3 s of flight, 8 cases, one update law)."""

import os

import equinox as eqx
import jax
import numpy as np
import pytest
import stores

from jaxfc.config import ConfigError, build_landing, load_landing_config
from jaxfc.loops import LANDING_METRICS
from jaxfc.studies import _dispersion as D
from jaxfc.studies import load_study, run_study

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BASE = os.path.join(ROOT, "configs", "landing", "approach.toml").replace("\\", "/")

# The first gust (14 s in the base config) is shifted into the 3 s flight.
STUDY = """
[study]
name = "{name}"
base = "{base}"
controllers = ["barrier"]
cases = {cases}
chunk_size = {chunk}
seed = 11
envelope_cases = {envelopes}

[dispersions.Cm]
dist = "uniform"
low = -0.5
high = 0.5

[dispersions.Cl_da]
dist = "uniform"
low = -0.9
high = 0.0

[dispersions.mass]
dist = "truncnormal"
std = 0.03
sigmas = 3.0

[dispersions.inertia]
dist = "truncnormal"
std = 0.05
sigmas = 3.0

[[correlations]]
names = ["mass", "inertia"]
matrix = [[1.0, 0.8], [0.8, 1.0]]

[dispersions.gust_scale]
dist = "uniform"
low = 0.5
high = 1.5

[dispersions.gust_onset_shift]
dist = "uniform"
low = -13.5
high = -12.5

[dispersions.actuator_frequency]
dist = "uniform"
low = 20.0
high = 40.0

[requirements.peak_alpha_error]
max = 5.0
probability = 0.9
confidence = 0.5
{extra}
"""

SHORT = ["scenario.t_final_s=3.0"]


def _study(tmp_path, name="s", cases=8, chunk=4, envelopes=0, extra=""):
    p = tmp_path / f"{name}.toml"
    p.write_text(
        STUDY.format(
            name=name, base=BASE, cases=cases, chunk=chunk, envelopes=envelopes, extra=extra
        )
    )
    return p


_table = stores.table
_assert_same = stores.assert_same


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted 8-case landing study in chunks of 4, with envelopes of 4 cases."""
    tmp = tmp_path_factory.mktemp("ref")
    folder = run_study(_study(tmp, envelopes=4), tmp / "out", SHORT, progress=False)
    return folder, _table(folder)


def test_the_store_holds_the_landing_metrics_and_parameters(reference):
    import json

    folder, ref = reference
    meta = json.loads((folder / "study.json").read_text())
    assert meta["loop"] == "landing" and list(meta["controllers"]) == ["barrier"]
    for m in LANDING_METRICS:
        assert m.name in ref and np.isfinite(ref[m.name]).all(), m.name
    assert {"param.Cm", "param.gust_onset_shift", "param.actuator_frequency"} <= ref.keys()
    assert list(ref["case"]) == list(range(8))
    # Gusts into the drop at low dynamic pressure: some cases lose control, flagged and
    # frozen with their failure time, while the others fly on.
    failed = ref["status"] != "OK"
    assert set(ref["status"]) <= {"OK", "ATTITUDE_ERROR_EXCEEDED", "ANGLE_OF_ATTACK_EXCEEDED"}
    assert np.all((ref["fail_time_s"][failed] > 0) & (ref["fail_time_s"][failed] <= 3.0))
    assert np.all(np.isnan(ref["fail_time_s"][~failed]))
    # Report units: the peak alpha error of a 3 s flight is degrees, not radians.
    assert 0.05 < ref["peak_alpha_error"].max() < 10.0
    timings = json.loads((folder / "timings.json").read_text())
    assert [t["compiles"] for t in timings[0].values()] == [1]


def test_chunk_size_invariance_bit_for_bit(tmp_path, reference):
    _, ref = reference
    study = _study(tmp_path, name="c2", chunk=2)
    folder = run_study(study, tmp_path / "out", SHORT, progress=False)
    _assert_same(_table(folder), ref)


def test_resume_after_a_partial_store_gives_the_same_store(tmp_path, reference):
    from jaxfc.studies import record_file

    _, ref = reference
    study, out = _study(tmp_path, name="partial", chunk=2), tmp_path / "out"
    folder = run_study(study, out, SHORT, progress=False)
    # A study stopped after its first two chunks: the last two are not in the store.
    for chunk in sorted(folder.glob("results/*/chunk-*.parquet"))[2:]:
        record_file(chunk).unlink()
        chunk.unlink()
    with pytest.raises(ConfigError, match="--resume"):
        run_study(study, out, SHORT, progress=False)
    run_study(study, out, SHORT, resume=True, progress=False)
    assert len(list(folder.glob("results/*/chunk-*.parquet"))) == 4
    _assert_same(_table(folder), ref)


def test_rerun_reproduces_the_stored_case(reference):
    import json

    from jaxfc.studies import rerun_case

    folder, _ = reference
    out, diffs = rerun_case(folder, 5)
    assert len(diffs) == len(LANDING_METRICS)
    assert all(a == b for a, b in diffs.values()), diffs
    assert (out / "history.npz").is_file()
    run = json.loads((out / "run.json").read_text())
    assert run["case"] == 5 and run["controller"] == "barrier" and "Cm" in run["parameters"]


def test_report_and_cli_on_a_landing_study(tmp_path, reference):
    from jaxfc.app import main
    from jaxfc.studies import write_report

    folder, _ = reference
    report = write_report(folder).read_text()
    assert "## barrier" in report and "Worst cases by tracking IAE" in report
    for m in LANDING_METRICS:
        assert f"| {m.name} | {m.report_unit} |" in report, m.name
    assert "peak_alpha_error | <= 5 deg" in report
    for f in ("metrics_distributions.png", "tracking_iae_vs_parameters.png", "envelopes.png"):
        assert (folder / "figures" / f).is_file(), f
    # The command line picks the loop kind from the study's base config.
    study = _study(tmp_path, name="cli", cases=4, chunk=4)
    assert main(["mc", str(study), *SHORT, "--out", str(tmp_path / "out")]) == 0
    assert "tracking_iae" in (tmp_path / "out" / "cli" / "report.md").read_text()
    assert main(["report", str(tmp_path / "out" / "cli")]) == 0


# --------------------------------------------------------------------------------------
# The registry of dispersable landing quantities
# --------------------------------------------------------------------------------------

_NAMED = {
    "mass": {".plant.vehicle.mass"},
    "inertia": {".plant.vehicle.ixx", ".plant.vehicle.iyy", ".plant.vehicle.izz"},
    "gust_scale": {".gusts.alpha", ".gusts.beta"},
    "gust_onset_shift": {".gusts.onset"},
    "gust_duration": {".gusts.duration"},
    "actuator_frequency": {".actuators.natural_frequency"},
    "actuator_damping": {".actuators.damping"},
    "actuator_rate_limit": {".actuators.rate_limit"},
}
"""Quantity -> the leaves it must change (the HL-20's Ixz is 0: a factor leaves it 0)."""


@pytest.fixture(scope="module")
def loop():
    return build_landing(load_landing_config(BASE), "barrier")


def _leaves(loop):
    flat, _ = jax.tree_util.tree_flatten_with_path(eqx.filter(loop, eqx.is_array))
    return {jax.tree_util.keystr(p): np.asarray(v) for p, v in flat}


def test_every_dispersable_landing_quantity_changes_the_field_it_names_and_only_it(loop):
    from jaxfc.vehicles import perturbation_target

    base = _leaves(loop)
    assert set(D.LANDING_QUANTITIES) == set(_NAMED) | {
        k for k in D.LANDING_QUANTITIES if k[0] == "C"
    }
    for name, q in D.LANDING_QUANTITIES.items():
        value = 0.37 if q.unit == "-" else 12.5
        changed = _leaves(jax.jit(lambda lp, v, q=q: q.apply(lp, v))(loop, np.float32(value)))
        diff = {k for k in base if not np.array_equal(base[k], changed[k])}
        if name in _NAMED:
            assert diff == _NAMED[name], (name, diff)
            continue
        kind, index = perturbation_target(name)
        field = ".plant.vehicle.aero." + ("datum_factor" if kind == "datum" else "control_factor")
        assert diff == {field}, (name, diff)
        moved = np.argwhere(base[field] != changed[field])
        assert [tuple(i) for i in moved] == [index], name
        np.testing.assert_allclose(changed[field][index], base[field][index] * 1.37, rtol=1e-6)
    # Values in config units: deg/s for the rate limit, the value itself for the bandwidth.
    lp = D.LANDING_QUANTITIES["actuator_rate_limit"].apply(loop, 45.0)
    np.testing.assert_allclose(lp.actuators.rate_limit, np.radians([45.0] * 3), rtol=1e-6)
    lp = D.LANDING_QUANTITIES["gust_onset_shift"].apply(loop, 2.0)
    np.testing.assert_allclose(lp.gusts.onset, loop.gusts.onset + 2.0)


def test_landing_quantities_are_vmappable(loop):
    names = ("Cm_de", "mass", "actuator_frequency")
    values = np.array([[0.1, 0.02, 25.0], [-0.2, -0.03, 35.0]], dtype=np.float32)
    batch = jax.vmap(lambda v: D.apply_quantities(names, loop, v, "landing"))(values)
    np.testing.assert_allclose(batch.actuators.natural_frequency, [[25.0] * 3, [35.0] * 3])
    np.testing.assert_allclose(
        batch.plant.vehicle.mass, float(loop.plant.vehicle.mass) * np.array([1.02, 0.97]), rtol=1e-6
    )


# --------------------------------------------------------------------------------------
# Bad study input, refused before anything is traced
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "extra, match",
    [
        (
            '[dispersions.thrust]\ndist = "uniform"\nlow = -0.1\nhigh = 0.1',
            r"dispersions.thrust: unknown quantity 'thrust' for the landing loop",
        ),
        (
            '[dispersions.Cm_dq]\ndist = "uniform"\nlow = -0.1\nhigh = 0.1',
            r"dispersions.Cm_dq: unknown quantity 'Cm_dq' for the landing loop",
        ),
        (
            "[requirements.iae]\nmax = 1.0",
            r"requirements.iae: unknown metric of the landing loop; metrics: tracking_iae",
        ),
        (
            '[dispersions.Cn]\ndist = "uniform"\nlow = 0.3\nhigh = 0.1',
            r"dispersions.Cn: high \(0.1\) must exceed low \(0.3\)",
        ),
        (
            '[dispersions.Cn]\ndist = "uniform"\nlow = -1.2\nhigh = 0.1',
            r"dispersions.Cn: reaches -1.2; a factor 1 \+ value must stay > 0",
        ),
        (
            '[dispersions.gust_duration]\ndist = "normal"\nmean = 2.0\nstd = 0.5',
            r"dispersions.gust_duration: reaches -inf; .* must stay > 0",
        ),
    ],
)
def test_bad_landing_studies_are_refused_naming_field_value_and_rule(tmp_path, extra, match):
    with pytest.raises(ConfigError, match=match):
        load_study(_study(tmp_path, extra=extra))


def test_landing_study_rules_against_the_base_config(tmp_path):
    text = _study(tmp_path).read_text()
    fast = tmp_path / "fast.toml"
    fast.write_text(text.replace("low = 20.0\nhigh = 40.0", "low = 20.0\nhigh = 50.0"))
    with pytest.raises(
        ConfigError, match=r"actuator_frequency: reaches 50 rad/s, omega dt = 0.25 .* <= 0.2"
    ):
        load_study(fast)
    law = tmp_path / "law.toml"
    law.write_text(text.replace('controllers = ["barrier"]', 'controllers = ["lyapunov"]'))
    with pytest.raises(ConfigError, match=r"study.controllers: 'lyapunov' is not an update law"):
        load_study(law)
    cset = tmp_path / "cset.toml"
    cset.write_text(text.replace("[study]\n", '[study]\ncontroller_set = "chapter2.toml"\n'))
    with pytest.raises(ConfigError, match=r"study.controller_set = 'chapter2.toml': a landing"):
        load_study(cset)
