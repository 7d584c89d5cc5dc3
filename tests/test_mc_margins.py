"""Frozen-time margins as Monte Carlo metrics: ``simulate(save_at=...)`` keeps a flight's
state without changing a bit of it; a study's stored margins equal python-control's
margins of the same frozen-time loops (each case's dispersed loop with its adapted gains at
``t``); adaptive augmenting control's frozen gain shifts the gain margins by its own size
and an excessive one is flagged unstable; ``[study.margins]`` is validated; the report
counts a nan margin as failing."""

import math
from typing import ClassVar

import control
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pyarrow.parquet as pq
import pytest

from jaxfc.analysis import frozen_margins, loop_matrices
from jaxfc.config import ConfigError, build_closed_loop, parse_config
from jaxfc.loops import to_report_units
from jaxfc.sim import (
    NON_FINITE,
    AbstractSystem,
    BatchedSystem,
    Metric,
    Status,
    StatusCheck,
    first_failure,
    simulate,
)
from jaxfc.studies import (
    ChunkRunner,
    build_spec,
    load_controllers,
    load_study,
    run_study,
    tolerance_bound,
    with_controller,
    write_report,
)

# The simplified plant (cheapest to compile) on a 3 s ramp: the adaptive PID's gains move.
SHORT = {
    "run": {"t_final_s": 3.0, "dt_s": 0.002},
    "vehicle": {"plant": "simplified"},
    "command": {"kind": "ramp", "start_s": 0.2, "rate_deg_s": 2.0, "duration_s": 2.0},
    "controller": {"kind": "adaptive_pid", "zero_lag_reference": True, "gamma": [1e5] * 4},
}
TIMES = (1.0, 2.0, 3.0)
TOL_DB, TOL_DEG = 1e-3, 1e-3  # jaxfc's 2 000-points-a-decade grid against python-control


def _reference(a, b, c):
    """``(lower GM dB, upper GM dB, PM deg, crossover rad/s)`` of python-control's
    ``stability_margins`` of the loop transfer ``L(s) = -C (sI - A)^-1 B``."""
    sys = control.ss(a, b[:, None], -c[None, :], np.zeros((1, 1)))
    gm, pm, _, _, wpc, _ = control.stability_margins(sys, returnall=True)
    gm, pm, wpc = (np.atleast_1d(np.asarray(x, dtype=float)) for x in (gm, pm, wpc))
    low = 20 * np.log10(gm[gm < 1].max()) if (gm < 1).any() else -np.inf
    high = 20 * np.log10(gm[gm > 1].min()) if (gm > 1).any() else np.inf
    i = int(np.argmin(np.abs(pm)))
    return low, high, pm[i], wpc[i]


def _assert_agree(ours: dict, a, b, c, where: str):
    low, high, pm, wc = _reference(a, b, c)
    assert abs(ours["gain_margin_low_db"] - low) < TOL_DB, where
    assert abs(ours["gain_margin_high_db"] - high) < TOL_DB, where
    assert abs(ours["phase_margin_deg"] - pm) < TOL_DEG, where
    assert abs(ours["crossover_rad_s"] - wc) < 1e-4 * wc, where


def _study_file(tmp_path, margins: str, extra: str = "", base: str | None = None):
    base_file = tmp_path / "base.toml"
    if base is None:
        import tomli_w

        base_file.write_text(tomli_w.dumps(SHORT))
    path = tmp_path / "study.toml"
    path.write_text(
        f"""
[study]
name = "margins"
base = "{base or base_file}"
cases = 8
chunk_size = 8
envelope_cases = 0
{margins}
[dispersions.aero]
dist = "uniform"
low = -0.3
high = 0.3

[dispersions.actuator_frequency]
dist = "uniform"
low = 30.0
high = 60.0
{extra}
"""
    )
    return path


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """An 8-case study of the adaptive PID with margins at 1, 2, 3 s, flown and reported;
    the same chunk re-flown by a runner with margins (the same program: its frozen loops
    kept) and by one without."""
    tmp = tmp_path_factory.mktemp("margins")
    path = _study_file(
        tmp,
        "[study.margins]\ntimes_s = [1.0, 2.0, 3.0]\n",
        "[requirements.phase_margin_deg_t2]\nmin = 30.0\nprobability = 0.5\nconfidence = 0.5\n",
    )
    folder = run_study(path, tmp / "out", progress=False)
    write_report(folder)
    stored = pq.read_table(folder / "results" / "adaptive_pid" / "chunk-000000.parquet")
    s, base, _ = load_study(path)
    spec = build_spec(s)
    with_m = ChunkRunner(base, spec, 8, 0, margin_times=TIMES)
    plain = ChunkRunner(base, spec, 8, 0)
    cases = np.arange(8)
    return {
        "folder": folder,
        "stored": stored.to_pydict(),
        "margins": with_m.run(cases),
        "matrices": [tuple(np.asarray(m, float) for m in abc) for abc in with_m.matrices],
        "plain": plain.run(cases),
        "runner": with_m,
    }


def test_margins_do_not_change_the_flight_and_are_python_controls(study):
    """The loop's metrics are the bits of the study without margins; every case's stored
    margins at every time equal python-control's of its frozen loop (A, B, C)."""
    metrics, status, _, _ = study["margins"]
    plain, plain_status, _, _ = study["plain"]
    for name, v in plain.items():
        np.testing.assert_array_equal(metrics[name], v, err_msg=name)
        stored = to_report_units({name: v})[name]
        np.testing.assert_array_equal(
            study["stored"][name], np.asarray(stored, float), err_msg=name
        )
    np.testing.assert_array_equal(status, plain_status)
    assert (status == 0).all()
    compared = unstable = 0
    for j, t in enumerate(TIMES):
        a, b, c = study["matrices"][j]
        assert a.shape[0] == 8
        for i in range(8):
            ours = {
                k: study["stored"][f"{k}_t{t:g}"][i]
                for k in ("gain_margin_low_db", "gain_margin_high_db", "phase_margin_deg")
            }
            ours["crossover_rad_s"] = study["stored"][f"crossover_rad_s_t{t:g}"][i]
            real = study["stored"][f"closed_loop_max_real_t{t:g}"][i]
            sys = control.ss(a[i], b[i][:, None], -c[i][None, :], np.zeros((1, 1)))
            closed = control.poles(control.feedback(sys, 1))
            assert real == pytest.approx(closed.real.max(), abs=1e-9)
            if real < 0:
                _assert_agree(ours, a[i], b[i], c[i], f"case {i}, t = {t}")
                compared += 1
            else:  # flagged: an unstable frozen loop has no classical margins
                assert all(np.isnan(v) for v in ours.values())
                unstable += 1
    # At 1 and 2 s every frozen loop is stable; at 3 s the fast adaptation (Gamma 1e5) has
    # left gains that do not stabilise the frozen loop, while the flight is still fine.
    assert compared == 16 and unstable == 8
    # The frozen loops are the cases' own: dispersed vehicles and actuators differ ...
    pm = np.asarray(study["stored"]["phase_margin_deg_t2"])
    assert np.unique(pm).size == 8
    # ... and the adapted gains at t are the flight's: the loop at 1 s and at 3 s differ in
    # its controller block, beyond the plant's own change over those seconds.
    a1, a3 = study["matrices"][0][0], study["matrices"][2][0]
    assert not np.allclose(a1, a3)


class Lag(AbstractSystem):
    """``x' = (1 - x) / tau`` from ``x(0) = 0``: ``x(t) = 1 - exp(-t / tau)``; a case fails
    once ``x > limit``. The cheapest system to fly (``save_at`` is the simulator's)."""

    metrics: ClassVar[tuple[Metric, ...]] = (
        Metric("lag_iae", "integral", "s", "s", False, "integral of |1 - x|"),
        Metric("peak_output", "peak", "1", "1", False, "max |x|"),
    )
    status_checks: ClassVar[tuple[StatusCheck, ...]] = (
        NON_FINITE,
        StatusCheck(Status.ATTITUDE_ERROR_EXCEEDED, "x exceeded limit"),
    )
    tau: jax.Array
    limit: jax.Array
    sample_period: float = eqx.field(static=True, default=0.1)

    def init(self):
        return {"x": jnp.zeros(()), "metrics": jnp.zeros(1)}

    def sample_noise(self, key, num_frames: int):
        return jnp.zeros((num_frames,))

    def measure(self, t, y, noise):
        return y["x"] + noise

    def vector_field(self, t, y, meas):
        return {"x": (1.0 - y["x"]) / self.tau, "metrics": jnp.abs(1.0 - y["x"])[None]}

    def peak_signals(self, t, y):
        return jnp.abs(y["x"])[None]

    def status(self, t, y):
        return first_failure(
            y, self.status_checks, {Status.ATTITUDE_ERROR_EXCEEDED: y["x"] > self.limit}
        )

    def record(self, t, y, meas):
        return {"x": y["x"]}


def test_save_at_keeps_the_state_of_the_flight_stopped_there_and_refuses_bad_times():
    """The states kept at 0.5 s and 2 s are those of the flights stopped there, bit for
    bit, case by case in a batch (a failed case's frozen at its failure); keeping them
    changes no metric's bit; bad times are refused."""
    lags = [Lag(jnp.asarray(tau), jnp.asarray(limit)) for tau, limit in ((0.5, 2.0), (1.0, 0.3))]
    batch = BatchedSystem.stacked(lags)
    keys = jax.random.split(jax.random.key(0), 2)
    fly = eqx.filter_jit(simulate)
    kept = fly(batch, keys, 2.0, 0.01, "heun", save_at=(0.5, 2.0))
    plain = fly(batch, keys, 2.0, 0.01, "heun")
    stopped = fly(batch, keys, 0.5, 0.01, "heun")
    for name, v in plain.metrics.items():
        np.testing.assert_array_equal(kept.metrics[name], v, err_msg=name)
    pairs = ((kept.saved_states[0], stopped.final_state), (kept.saved_states[1], plain.final_state))
    for saved, final in pairs:
        assert all(jax.tree_util.tree_leaves(jax.tree_util.tree_map(np.array_equal, saved, final)))
    x = np.asarray(kept.saved_states[0]["x"])
    assert x[0] == pytest.approx(1 - np.exp(-1.0), rel=1e-4)  # tau 0.5 at 0.5 s
    # Case 1 passes x = 0.3 at 0.36 s: flagged at 0.4 s, its state frozen from 0.3 s on.
    assert int(kept.status[1]) == Status.ATTITUDE_ERROR_EXCEEDED
    assert x[1] == pytest.approx(1 - np.exp(-0.3), rel=1e-4)
    assert kept.saved_states[1]["x"][1] == x[1]
    assert plain.saved_states is None
    for bad, message in (
        ((0.0,), r"save_at\[0\] = 0.0 s: must be finite, in 0 < t <= 2.0 s"),
        ((4.0,), r"save_at\[0\] = 4.0 s: must be finite"),
        ((math.nan,), r"save_at\[0\] = nan s: must be finite"),
        ((1.005,), r"save_at\[0\] = 1.005 s: must be a whole number of autopilot frames"),
        ((2.0, 1.0), r"save_at\[1\] = 1.0 s: the times must increase"),
    ):
        with pytest.raises(ValueError, match=message):
            simulate(lags[0], keys[0], 2.0, 0.01, "heun", save_at=bad)


def test_the_frozen_loop_holds_the_flights_adapted_gains(study):
    """Case 0's frozen loop at 1 s is not the loop with the initial gains: the chunk froze
    the gains its flight had adapted by then (Gamma 1e5 on the ramp)."""
    runner = study["runner"]
    loop = runner.spec.apply(runner.loop, runner.values(np.arange(1))[0])
    initial = [np.asarray(m, float) for m in eqx.filter_jit(loop_matrices)(loop, 1.0)]
    frozen = [m[0] for m in study["matrices"][0]]
    assert initial[0].shape == frozen[0].shape
    assert not (np.allclose(initial[0], frozen[0]) and np.allclose(initial[2], frozen[2]))
    # The actuator's and the plant's rows (first and last: the state is raveled by key,
    # actuator, controller, plant) are the same loop's; only the autopilot's part differs.
    n_act, n_plant = loop.actuator.init().shape[0], loop.plant.init().shape[0]
    for rows in (slice(0, n_act), slice(-n_plant, None)):
        np.testing.assert_allclose(frozen[0][rows], initial[0][rows], rtol=1e-6)


@pytest.fixture(scope="module")
def aac_loop(root):
    table = load_controllers(root / "configs/controllers/turbulence_margins.toml", keyed=True)
    cfg = with_controller(parse_config(SHORT), table["aac"][1])
    return build_closed_loop(cfg)


def test_aac_gain_frozen_at_t_shifts_the_gain_margins_and_too_much_is_unstable(aac_loop):
    """k_T multiplies the loop: frozen at k_T, the gain margins are those at k_T = 1 less
    20 log10 k_T (python-control agrees at each); beyond the upper margin the frozen loop
    is unstable, flagged by its closed-loop real part, its margins nan."""
    state = aac_loop.init()["controller"]
    linearise = jax.jit(lambda k: loop_matrices(aac_loop, 2.0, {**state, "gain": k[None]}))
    rows = {}
    for k in (1.0, 1.3, 0.7):
        a, b, c = (np.asarray(m, float) for m in linearise(np.float32(k)))
        m = {key: float(v) for key, v in frozen_margins(a, b, c).items()}
        _assert_agree(m, a, b, c, f"k_T = {k}")
        rows[k] = m
    for k in (1.3, 0.7):
        shift = 20 * np.log10(k)
        for side in ("gain_margin_low_db", "gain_margin_high_db"):
            assert rows[k][side] == pytest.approx(rows[1.0][side] - shift, abs=2 * TOL_DB)
    too_much = 10 ** ((rows[1.0]["gain_margin_high_db"] + 3.0) / 20)
    a, b, c = (np.asarray(m, float) for m in linearise(np.float32(too_much)))
    m = frozen_margins(a[None], b[None], c[None])
    assert m["closed_loop_max_real"][0] > 0.0
    sys = control.ss(a, b[:, None], -c[None, :], np.zeros((1, 1)))
    assert np.max(control.poles(control.feedback(sys, 1)).real) > 0.0
    for key in ("gain_margin_low_db", "gain_margin_high_db", "phase_margin_deg"):
        assert np.isnan(m[key][0])


def test_the_report_states_the_margins_and_counts_nan_as_failing(study):
    text = (study["folder"] / "report.md").read_text()
    assert "**Frozen-time margins** at t = 1, 2, 3 s" in text
    assert "| phase_margin_deg_t2 | >= 30 deg | 0.5 / 0.5 |" in text
    assert "figures/margins_distributions.png" in text
    assert (study["folder"] / "figures" / "margins_distributions.png").is_file()
    assert (
        "Unstable frozen loops (largest closed-loop real part >= 0): 0 at 1 s, 0 at 2 s, 8 at 3 s"
        in text
    )
    assert "| 3 | phase_margin_deg | deg | 0 | 8 | 0 |" in text  # 0 finite, 8 nan, 0 inf
    # A nan (an unstable frozen loop) is the worst value of either bound.
    v = np.r_[np.arange(1.0, 300.0), np.nan]
    assert tolerance_bound(v, 0.99, 0.9, upper=False)[0] < 2.0
    assert tolerance_bound(v[::-1], 0.99, 0.9, upper=True)[0] > 290.0
    assert tolerance_bound(np.r_[np.full(299, 40.0), np.nan], 0.99, 0.5, upper=False)[0] == 40.0
    assert tolerance_bound(np.r_[np.full(230, 40.0), np.nan], 0.99, 0.9, upper=False)[0] == -np.inf


@pytest.mark.parametrize(
    "margins, extra, message",
    [
        (
            "[study.margins]\ntimes_s = [2.0, 1.0]\n",
            "",
            r"study.margins.times_s = \[2.0, 1.0\]: must increase",
        ),
        ("[study.margins]\ntimes_s = []\n", "", r"study.margins.times_s"),
        ("[study.margins]\ntimes_s = [nan]\n", "", r"study.margins.times_s.0"),
        (
            "[study.margins]\ntimes_s = [1.0, 5.0]\n",
            "",
            r"times_s\[1\] = 5: must be inside the flight, 0 < t <= run.t_final_s = 3 s",
        ),
        ("[study.margins]\ntimes_s = [0.0]\n", "", r"times_s\[0\] = 0: must be inside the flight"),
        (
            "[study.margins]\ntimes_s = [1.005]\n",
            "",
            r"times_s\[0\] = 1.005: must be a whole number of autopilot frames of 0.01 s",
        ),
        ("[study.margins]\ntimes = [1.0]\n", "", r"unknown key 'study.margins.times'"),
        (
            "[study.margins]\ntimes_s = [1.0]\n",
            "[requirements.phase_margin_deg_t2]\nmin = 30.0\n",
            r"requirements.phase_margin_deg_t2: unknown metric",
        ),
        (
            "",
            "[requirements.phase_margin_deg_t1]\nmin = 30.0\n",
            r"requirements.phase_margin_deg_t1: unknown metric",
        ),
    ],
)
def test_bad_margin_sections_are_refused(tmp_path, margins, extra, message):
    with pytest.raises(ConfigError, match=message):
        load_study(_study_file(tmp_path, margins, extra))


def test_a_landing_study_cannot_ask_for_margins(tmp_path, root):
    path = tmp_path / "landing.toml"
    text = (root / "configs/studies/landing.toml").read_text()
    text = text.replace('base = "../landing/', f'base = "{root}/configs/landing/')
    path.write_text(text.replace("[study]\n", "[study]\nmargins = { times_s = [10.0] }\n", 1))
    with pytest.raises(ConfigError, match=r"study.margins: frozen-time margins are of the"):
        load_study(path)


def test_rerun_re_reads_the_margin_columns_and_says_whether_they_reproduced(study, capsys):
    """``jaxfc mc rerun`` of a study with margins flies the case's chunk with its frozen
    loops and compares the margin columns too: all equal, bit for bit (the 3 s columns are
    nan, unstable frozen loops, and equal the stored nan); a value that differs is named."""
    from jaxfc.app._cli import main
    from jaxfc.studies import margin_names
    from jaxfc.studies._rerun import reproduction_summary

    assert main(["mc", "rerun", str(study["folder"]), "--case", "5"]) == 0
    out = capsys.readouterr().out
    names = margin_names(TIMES)
    for name in names:
        assert f"adaptive_pid: {name}" in out or f"Adaptive PID: {name}" in out, name
    assert f"margin columns: reproduced the stored case exactly: all {len(names)} metrics" in out
    lines = [x for x in out.splitlines() if x.startswith("reproduced the stored case exactly")]
    assert len(lines) == 1 and f"all {len(names) + 8} metrics equal, bit for bit" in lines[0]
    stored = {k: study["stored"][k][5] for k in names}
    assert math.isnan(stored["phase_margin_deg_t3"])
    diffs = {f"x: {k}": (v, v) for k, v in stored.items()}
    assert reproduction_summary(diffs).startswith("reproduced the stored case exactly")
    diffs["x: phase_margin_deg_t3"] = (stored["phase_margin_deg_t3"], 41.0)
    assert reproduction_summary(diffs).startswith(
        "not reproduced exactly: largest relative difference inf (x: phase_margin_deg_t3)"
    )
