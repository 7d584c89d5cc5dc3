"""Monte Carlo engine: per-case identity, resume, divergence, statistics, bad specs."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
import stores
from scipy import stats as sps

from jaxfc.config import ConfigError
from jaxfc.studies import _dispersion as D
from jaxfc.studies import _stats as stats
from jaxfc.studies import build_spec, load_study, run_study

ROOT, BASE, STUDY, SHORT, _study = (
    stores.ROOT,
    stores.BASE,
    stores.STUDY,
    stores.SHORT,
    stores.study,
)
_table = stores.table
_assert_same = stores.assert_same
reference = stores.reference


def test_one_compile_per_study_not_per_chunk(reference):
    import json

    folder, _ = reference
    timings = json.loads((folder / "timings.json").read_text())
    assert [t["compiles"] for t in timings[0].values()] == [1]
    assert len(list(folder.glob("results/*/chunk-*.parquet"))) == 2


def test_chunk_size_invariance_bit_for_bit(tmp_path, reference):
    _, ref = reference
    for chunk in (2, 8):
        folder = run_study(
            _study(tmp_path, name=f"c{chunk}", chunk=chunk), tmp_path / "out", SHORT, progress=False
        )
        _assert_same(_table(folder), ref)


def test_device_count_invariance_bit_for_bit(tmp_path, reference):
    _, ref = reference
    study = _study(tmp_path, name="dev2")
    code = textwrap.dedent(
        f"""
        import jaxfc  # first, as documented: it sets its XLA option before JAX starts
        import jax
        assert jax.device_count() == 2, jax.devices()
        from jaxfc.studies import run_study
        run_study({str(study)!r}, {str(tmp_path / "out")!r}, {SHORT!r}, progress=False)
        """
    )
    env = dict(
        os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu"
    )
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=300)
    _assert_same(_table(tmp_path / "out" / "dev2"), ref)


def test_resume_after_a_kill_gives_the_same_store(tmp_path, reference):
    _, ref = reference
    study = _study(tmp_path, name="killed", cases=8, chunk=2)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "jaxfc", "mc", str(study), *SHORT, "--out", str(out)]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    results = out / "killed" / "results"
    deadline = time.time() + 240
    while time.time() < deadline and len(list(results.glob("*/chunk-*.parquet"))) < 1:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(list(results.glob("*/chunk-*.parquet")))
    assert 1 <= done < 4, f"the kill should land mid-study (found {done} of 4 chunks)"
    with pytest.raises(ConfigError, match="--resume"):
        run_study(study, out, SHORT, progress=False)
    run_study(study, out, SHORT, resume=True, progress=False)
    _assert_same(_table(out / "killed"), ref)


def test_a_diverging_case_is_flagged_while_the_others_complete(tmp_path):
    extra = (
        '\n[dispersions.inertia]\ndist = "choice"\nvalues = [0.0, -0.97]\nweights = [0.75, 0.25]\n'
    )
    folder = run_study(
        _study(tmp_path, name="div", cases=8, chunk=8, extra=extra),
        tmp_path / "out",
        ["run.t_final_s=60.0"],
        progress=False,
    )
    t = _table(folder)
    bad = t["param.inertia"] < -0.5
    assert bad.any() and (~bad).any()
    assert np.all(t["status"][~bad] == "OK")
    assert np.all(t["status"][bad] != "OK")
    assert np.all(np.isfinite(t["fail_time_s"][bad]))
    assert all(np.isfinite(t[m]).all() for m in ("iae", "peak_deflection", "control_effort"))


def test_rerun_reproduces_the_stored_case(reference):
    from jaxfc.studies import rerun_case

    folder, ref = reference
    out, diffs = rerun_case(folder, 5)
    assert (out / "figures" / "time_histories.png").is_file()
    assert diffs and all(a == b for a, b in diffs.values())


def test_order_statistic_bound_agrees_with_the_binomial_formula():
    from math import comb

    assert stats.required_cases(0.9973, 0.9) == 852
    assert stats.required_cases(0.99, 0.95) == 299
    rng = np.random.default_rng(0)
    x = rng.normal(size=1000)
    p, c = 0.99, 0.9
    bound, r = stats.tolerance_bound(x, p, c)

    def coverage(rank):  # P(F(x_(rank)) >= p) = P(Binomial(n, p) <= rank - 1)
        return sum(comb(1000, k) * p**k * (1 - p) ** (1000 - k) for k in range(rank))

    assert coverage(r) >= c > coverage(r - 1)
    assert bound == np.sort(x)[r - 1]
    assert stats.tolerance_bound(x[:100], 0.9973, 0.9) == (None, 100)
    # Coverage holds empirically: over many studies, the bound exceeds the true 99 %
    # quantile in at least ~90 % of them.
    q99 = sps.norm.ppf(0.99)
    hits = [stats.tolerance_bound(rng.normal(size=400), 0.99, 0.9)[0] >= q99 for _ in range(400)]
    assert np.mean(hits) >= 0.87


def _sample(spec, n=4000, seed=3):
    import jax

    u = (
        spec.uniforms(seed, np.arange(n))
        if spec.sampling == "random"
        else spec.quasi_random_table(seed, n)
    )
    return np.asarray(jax.vmap(spec.transform)(u))


def test_sampled_marginals_match_their_distributions():
    spec = D.DispersionSpec(
        ("thrust", "mass", "aero", "inertia", "rate_noise"),
        (
            D.Uniform(-0.1, 0.1),
            D.Normal(0.0, 0.05),
            D.TruncatedNormal(0.0, 0.1, -0.2, 0.2),
            D.Choice((-1.0, 1.0), (0.3, 0.7)),
            D.Fixed(0.05),
        ),
        None,
    )
    v = _sample(spec)
    assert sps.kstest(v[:, 0], sps.uniform(-0.1, 0.2).cdf).pvalue > 0.01
    assert sps.kstest(v[:, 1], sps.norm(0, 0.05).cdf).pvalue > 0.01
    assert sps.kstest(v[:, 2], sps.truncnorm(-2, 2, 0, 0.1).cdf).pvalue > 0.01
    assert v[:, 2].min() >= -0.2 and v[:, 2].max() <= 0.2
    assert abs(np.mean(v[:, 3] == 1.0) - 0.7) < 0.03
    assert np.all(v[:, 4] == np.float32(0.05))


@pytest.mark.parametrize("sampling", ["random", "sobol", "lhs"])
def test_correlated_group_has_the_rank_correlation(sampling):
    rho = 0.8
    full = np.array([[1.0, rho], [rho, 1.0]])
    spec = D.DispersionSpec(
        ("mass", "inertia"),
        (D.Normal(0.0, 0.05), D.Uniform(-0.15, 0.15)),
        np.linalg.cholesky(full),
        sampling,
    )
    v = _sample(spec, n=4096)
    expected = 6 / np.pi * np.arcsin(rho / 2)  # Spearman of a Gaussian copula
    assert stats.spearman(v[:, 0], v[:, 1]) == pytest.approx(expected, abs=0.03)
    assert sps.kstest(v[:, 1], sps.uniform(-0.15, 0.3).cdf).pvalue > 0.01


def test_a_case_does_not_depend_on_the_batch_it_is_sampled_in():
    spec = D.DispersionSpec(("thrust",), (D.Normal(0.0, 0.05),), None)
    a = _sample(spec, n=64)
    b = np.asarray(spec.uniforms(3, np.arange(40, 64)))
    import jax

    assert np.asarray(jax.vmap(spec.transform)(b)).tobytes() == a[40:].tobytes()


@pytest.mark.parametrize(
    "extra, match",
    [
        (
            '[dispersions.warp_drive]\ndist = "uniform"\nlow = 0\nhigh = 1',
            r"unknown quantity 'warp_drive'",
        ),
        (
            '[dispersions.mass]\ndist = "normal"\nstd = -0.05',
            r"dispersions.mass.std = -0.05: a standard deviation must be > 0",
        ),
        (
            '[dispersions.mass]\ndist = "uniform"\nlow = 0.2\nhigh = -0.2',
            r"high \(-0.2\) must exceed low \(0.2\)",
        ),
        (
            '[dispersions.mass]\ndist = "truncnormal"\nstd = 0.1\nlow = 0.3\nhigh = 0.1',
            r"high \(0.1\) must exceed low \(0.3\)",
        ),
        (
            '[[correlations]]\nnames = ["thrust", "aero"]\nmatrix = [[1.0, 1.2], [1.2, 1.0]]',
            r"not positive definite",
        ),
        (
            '[[correlations]]\nnames = ["thrust", "nope"]\nmatrix = [[1.0, 0.1], [0.1, 1.0]]',
            r"'nope' is not a dispersed quantity",
        ),
        ("[requirements.happiness]\nmax = 1.0", r"requirements.happiness: unknown metric"),
    ],
)
def test_bad_dispersion_specs_are_rejected_before_compiling(tmp_path, extra, match):
    with pytest.raises(ConfigError, match=match):
        load_study(_study(tmp_path, extra=extra))


def test_wind_quantity_needs_a_synthetic_wind(tmp_path):
    with pytest.raises(ConfigError, match="needs wind.kind = 'synthetic'"):
        load_study(_study(tmp_path), ["wind.kind=none"])


def test_cli_mc_and_report(tmp_path):
    from jaxfc.app import main

    study = (
        _study(tmp_path, name="cli", cases=4, chunk=4, extra="")
        .read_text()
        .replace("envelope_cases = 0", "envelope_cases = 4")
    )
    p = tmp_path / "cli.toml"
    p.write_text(study)
    assert main(["mc", str(p), *SHORT, "--out", str(tmp_path / "out")]) == 0
    folder = tmp_path / "out" / "cli"
    report = (folder / "report.md").read_text()
    assert (
        "## Adaptive PID" in report and "Sensitivity" in report and "Worst cases by IAE" in report
    )
    for f in ("metrics_distributions.png", "envelopes.png"):
        assert (folder / "figures" / f).is_file()
    table = pq.read_table(next(folder.glob("results/*/chunk-000000.parquet")))
    assert table.num_rows == 4 and "param.thrust" in table.column_names
    assert main(["report", str(folder)]) == 0


def test_every_dispersable_quantity_changes_its_physical_field():
    import equinox as eqx
    import jax

    from jaxfc.config import build_closed_loop, load_config

    flexible = build_closed_loop(load_config(BASE, ["vehicle.plant=flexible"]))
    # the turbulence and wind-profile quantities on a loop that has them
    windy = build_closed_loop(
        load_config(os.path.join(ROOT, "configs", "runs", "ch2_profile_turbulence.toml"))
    )
    delayed = build_closed_loop(
        load_config(BASE, ["vehicle.plant=flexible", "actuator.delay_buffer_s=0.5"])
    )
    for name, q in D.QUANTITIES.items():
        loop = windy if q.needs in ("TurbulentWind", "ProfileWind") else flexible
        loop = delayed if q.needs == "TransportDelay" else loop
        if q.needs == "CoefficientVehicle":  # a factor on a coefficient vehicle's tables
            loop = build_closed_loop(
                load_config(
                    BASE, ["vehicle.plant=flexible", "vehicle.file=slv_generic_coefficients.csv"]
                )
            )
        base_leaves = jax.tree_util.tree_leaves(eqx.filter(loop, eqx.is_array))
        value = 0.37 if q.unit == "-" else 12.5
        changed = jax.jit(lambda lp, v, q=q: q.apply(lp, v))(loop, value)
        leaves = jax.tree_util.tree_leaves(eqx.filter(changed, eqx.is_array))
        diff = [
            i
            for i, (a, b) in enumerate(zip(base_leaves, leaves, strict=True))
            if not np.array_equal(a, b)
        ]
        assert len(diff) >= 1, f"{name} changed nothing"


def test_flexible_study_case_is_bit_for_bit_the_same_alone_and_in_a_chunk():
    """The default study's loop (slosh, bending, sensor blend) over its full 100 s: case 17
    flown alone equals case 17 inside a chunk of 8, to the bit (a short horizon would not
    show a last-bit difference growing through the flight)."""
    import jax

    from jaxfc.studies import ChunkRunner, with_controller
    from jaxfc.vehicles import PROJECT_CONFIGS

    study, base, controllers = load_study(PROJECT_CONFIGS / "studies" / "default.toml")
    cfg = with_controller(base, controllers["Adaptive PID, BLF"], save_history=False)
    one_device = jax.local_devices()[:1]
    alone = ChunkRunner(cfg, build_spec(study), 1, 0, devices=one_device).run(np.array([17]))
    chunk = ChunkRunner(cfg, build_spec(study), 8, 0, devices=one_device).run(np.arange(14, 22))
    for name, value in alone[0].items():
        assert value[0].tobytes() == chunk[0][name][3].tobytes(), name
    assert alone[1][0] == chunk[1][3]


FLEX_CHUNKS = """
def flex_chunks(devices):
    \"\"\"32 cases of the default study's loop over 2 s, in two chunks of 16 on ``devices``.\"\"\"
    import numpy as np
    from jaxfc.vehicles import PROJECT_CONFIGS
    from jaxfc.studies import ChunkRunner
    from jaxfc.studies import with_controller
    from jaxfc.studies import build_spec, load_study
    study, base, controllers = load_study(
        PROJECT_CONFIGS / "studies" / "default.toml", ["run.t_final_s=2.0"]
    )
    cfg = with_controller(base, controllers["Gain-scheduled PID"], save_history=False)
    runner = ChunkRunner(cfg, build_spec(study), 16, 0, devices=devices)
    assert len(runner.devices) == len(devices), runner.devices
    runs = [runner.run(np.arange(i, i + 16)) for i in (0, 16)]
    metrics = {k: np.concatenate([r[0][k] for r in runs]) for k in runs[0][0]}
    status, values = (np.concatenate([r[j] for r in runs]) for j in (1, 3))
    return {"status": status, "values": values, **metrics}
"""

# The same chunks in a process of N host devices: python -c FLEX_DEVICES N out.npz
FLEX_DEVICES = (
    FLEX_CHUNKS
    + """
import sys, jax, numpy as np
jax.config.update("jax_num_cpu_devices", int(sys.argv[1]))
import jaxfc  # before the device query below starts JAX's backend (jaxfc.xla_setup)
np.savez(sys.argv[2], **flex_chunks(jax.local_devices()))
"""
)


def test_flexible_study_is_bit_for_bit_the_same_on_one_and_two_devices(tmp_path):
    """The default study's loop (slosh, bending, sensor blend): 32 cases on one device and
    sharded over two agree to the bit. (One SPMD-partitioned program over both devices
    already differed here in the last bits after 2 s of flight.) One device is this
    process's; two are a subprocess's, which sets its device count before JAX starts."""
    import jax

    out = tmp_path / "dev2.npz"
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env.pop("XLA_FLAGS", None)  # the device count is set by jax_num_cpu_devices
    subprocess.run(
        [sys.executable, "-c", FLEX_DEVICES, "2", str(out)], check=True, env=env, timeout=300
    )
    two = np.load(out)
    namespace: dict = {}
    exec(FLEX_CHUNKS, namespace)
    one = namespace["flex_chunks"](jax.local_devices()[:1])
    assert sorted(one) == sorted(two.files)
    for name in two.files:
        assert one[name].tobytes() == two[name].tobytes(), name


def test_every_default_study_loop_is_free_of_library_and_host_calls():
    """No LAPACK call and no host callback inside the flight's loops, for every autopilot
    of the default study: XLA's CPU backend compiles such a loop whole rather than kernel
    by kernel (``jaxfc.xla_setup``), which is about half of the study's speed."""
    import jax
    import jax.numpy as jnp

    from jaxfc.studies import ChunkRunner, with_controller
    from jaxfc.vehicles import PROJECT_CONFIGS

    study, base, controllers = load_study(
        PROJECT_CONFIGS / "studies" / "default.toml", ["run.t_final_s=0.1"]
    )
    for label, controller in controllers.items():
        cfg = with_controller(base, controller, save_history=False)
        runner = ChunkRunner(cfg, build_spec(study), 8, 0, devices=jax.local_devices()[:1])
        cases = jnp.arange(8, dtype=jnp.int32)
        text = jax.jit(runner._chunk).lower(runner.loop, cases).as_text()
        assert "custom_call" not in text, label


def test_rerun_reproduces_a_default_study_case_at_a_real_chunk_size(tmp_path):
    """The default study's loop (flexible vehicle, 100 s) stored from a chunk of 256: a
    case flown alone differs from it in the fifth digit (the generated code, and so the
    float32 rounding, depends on the batch width), so ``rerun`` flies the case's chunk as
    the study flew it and reproduces every stored metric bit for bit."""
    import jax

    from jaxfc.loops import to_report_units
    from jaxfc.studies import (
        ChunkRunner,
        read_results,
        reproduction_summary,
        rerun_case,
        with_controller,
    )
    from jaxfc.vehicles import PROJECT_CONFIGS

    path = PROJECT_CONFIGS / "studies" / "default.toml"
    overrides = [
        "study.cases=256",
        "study.chunk_size=256",
        'study.controllers=["adaptive_quadratic"]',
        "study.envelope_cases=0",
    ]
    folder = run_study(path, tmp_path / "out", overrides, progress=False)
    out, diffs = rerun_case(folder, 16)
    assert diffs and all(a == b for a, b in diffs.values()), diffs
    assert reproduction_summary(diffs).startswith("reproduced the stored case exactly")
    # What the rerun would have missed by flying the case alone.
    study, base, controllers = load_study(path, overrides)
    cfg = with_controller(base, controllers["Adaptive PID, quadratic"], save_history=False)
    alone = ChunkRunner(
        cfg, build_spec(study), 1, study.study.seed, None, devices=jax.local_devices()[:1]
    )
    iae = float(to_report_units(alone.run(np.array([16]))[0])["iae"][0])
    stored = read_results(folder).filter(pc.equal(read_results(folder)["case"], 16))["iae"][0]
    assert iae != stored.as_py()
    assert iae == pytest.approx(stored.as_py(), rel=1e-4)
