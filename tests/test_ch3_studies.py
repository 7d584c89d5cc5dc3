"""The chapter-3 study functions: perturbation corners (symmetric and one-sided), the batched
nominal-plus-corners solve against direct single runs, the worst-case rule, and the
vectorised threshold search behind the robustness limit (thesis section 3.5.3)."""

import numpy as np
import pytest

from jaxfc.config import ConfigError, load_config
from jaxfc.loops import to_report_units
from jaxfc.studies import (
    corner_values,
    find_threshold,
    fly_perturbed,
    nominal_and_corners,
    perturbed_configs,
    simulate_config,
    with_controller,
    worst_case,
)

ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent
RAMP = ROOT / "configs" / "runs" / "ch3_ramp.toml"


# --- threshold search -------------------------------------------------------------------


class Batched:
    """A monotone toy predicate ``a < threshold`` that records every batch it is asked."""

    def __init__(self, threshold):
        self.threshold = threshold
        self.batches = []

    def __call__(self, mags):
        self.batches.append(np.array(mags))
        return np.asarray(mags) < self.threshold


@pytest.mark.parametrize("threshold", [0.37, 0.05, 1.93])
@pytest.mark.parametrize("points, rounds", [(9, 3), (2, 6), (5, 2)])
def test_threshold_search_brackets_a_known_threshold(threshold, points, rounds):
    pred = Batched(threshold)
    s = find_threshold(pred, 0.0, 2.0, points, rounds)
    lo, hi = s.bracket
    assert lo < threshold <= hi
    assert s.threshold == lo
    # the width the doc promises: one grid, then (points + 1)-section per round
    assert hi - lo <= 2.0 / ((points - 1) * (points + 1) ** (rounds - 1)) * (1 + 1e-9)
    # each round is ONE batch of `points` magnitudes
    assert len(pred.batches) == rounds
    assert all(b.shape == (points,) for b in pred.batches)
    assert np.array_equal(s.magnitudes, np.concatenate(pred.batches))
    assert np.array_equal(s.tolerated, s.magnitudes < threshold)


def test_threshold_search_at_the_ends_of_the_range():
    everything = find_threshold(lambda m: np.ones(m.shape, bool), 0.0, 1.5, 4, 3)
    assert everything.threshold == 1.5 and everything.bracket == (1.5, np.inf)
    nothing = find_threshold(lambda m: np.zeros(m.shape, bool), 0.0, 1.5, 4, 3)
    assert np.isnan(nothing.threshold) and nothing.bracket[1] == 0.0
    # nothing to refine: one batch each
    assert everything.magnitudes.size == nothing.magnitudes.size == 4


def test_threshold_search_stops_at_the_first_failure():
    """Tolerated again above a failure does not count: the answer is conservative."""
    s = find_threshold(lambda m: (m < 0.5) | (m > 1.2), 0.0, 2.0, 9, 3)
    assert s.bracket[0] < 0.5 <= s.bracket[1]


@pytest.mark.parametrize(
    "args, match",
    [
        ((1.0, 1.0, 9, 3), r"low = 1.0, high = 1.0: need finite bounds with low < high"),
        ((0.0, np.inf, 9, 3), r"high = inf"),
        ((0.0, 1.0, 1, 3), r"points = 1: need a whole number >= 2"),
        ((0.0, 1.0, 9, 0), r"rounds = 0: need a whole number >= 1"),
    ],
)
def test_threshold_search_refuses_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        find_threshold(lambda m: m < 0.5, *args)


def test_threshold_search_refuses_a_predicate_of_the_wrong_shape():
    with pytest.raises(ValueError, match=r"returned shape \(\) for 9 magnitudes"):
        find_threshold(lambda m: np.all(m < 0.5), 0.0, 1.0, 9, 2)


# --- corners and the worst case ---------------------------------------------------------


def test_corners_symmetric_and_one_sided():
    corners = corner_values({"thrust": 0.1, "sensor_slope": (-2.0, 1.0), "mass": 0.15})
    assert len(corners) == 8
    assert corners[0] == {"thrust": -0.1, "sensor_slope": -2.0, "mass": -0.15}
    assert corners[-1] == {"thrust": 0.1, "sensor_slope": 1.0, "mass": 0.15}
    assert {c["sensor_slope"] for c in corners} == {-2.0, 1.0}
    assert len({tuple(c.values()) for c in corners}) == 8  # all distinct


@pytest.mark.parametrize(
    "ranges, match",
    [
        (
            {"aero": (0.3, -0.3)},
            r"aero = \(0.3, -0.3\): the corners \(0.3, -0.3\) must be finite with low < high",
        ),
        ({"aero": "big"}, r"aero = 'big': must be a magnitude r"),
        ({"aero": (0.1, 0.2, 0.3)}, r"must be a magnitude r \(corners -r, \+r\) or a pair"),
    ],
)
def test_corners_refuse_bad_ranges(ranges, match):
    with pytest.raises(ConfigError, match=match):
        corner_values(ranges)


def test_a_perturbation_out_of_bounds_is_refused_before_building():
    cfg = load_config(RAMP)
    with pytest.raises(ConfigError, match=r"perturbation 1.*perturbation.thrust = -1.5"):
        perturbed_configs(cfg, [{"thrust": 0.1}, {"thrust": -1.5}])


def test_worst_case_puts_divergence_first():
    rows = [
        {"iae": 3.0, "status": "OK"},
        {"iae": 0.5, "status": "ATTITUDE_ERROR_EXCEEDED"},
        {"iae": 9.0, "status": "OK"},
    ]
    assert worst_case(rows) == 1
    assert worst_case([rows[0], rows[2]]) == 1
    with pytest.raises(ValueError, match="no rows"):
        worst_case([])


# --- the batched study reproduces single runs -------------------------------------------


SECTION = {
    "kind": "adaptive_pid",
    "integral_pole_rad_s": 3.5,
    "zero_lag_reference": True,
    "gamma": [1e4, 1e4, 1e4, 1e4],
    "law": "projection",
    "theta_max": 30.0,
}
RANGES = {"aero": 0.3, "sensor_slope": (-2.0, 1.0)}


@pytest.fixture(scope="module")
def short_study():
    cfg = load_config(RAMP, ["run.t_final_s=1.0"])
    return cfg, nominal_and_corners(cfg, SECTION, RANGES)


def _single(cfg, perturbation):
    c = with_controller(cfg, SECTION, save_history=False)
    (c,) = perturbed_configs(c, [perturbation])
    _, r = simulate_config(c)
    return {k: float(v) for k, v in to_report_units(r.metrics).items()}


def _alone(cfg, batch, index):
    r = fly_perturbed(with_controller(cfg, SECTION, save_history=False), batch)
    return {k: float(v[index]) for k, v in to_report_units(r.metrics).items()}


def test_a_corner_is_the_same_in_any_batch_bit_for_bit(short_study):
    """The study's row of a corner is that corner flown in another batch (other cases, at
    another position) to the last bit: batch composition never leaks into a case. (Same
    batch size, so the compiled study program is reused.)"""
    cfg, (nominal, corners) = short_study
    assert len(corners) == 4
    assert [(c["aero"], c["sensor_slope"]) for c in corners] == [
        (-0.3, -2.0),
        (-0.3, 1.0),
        (0.3, -2.0),
        (0.3, 1.0),
    ]
    others = [{"aero": a, "sensor_slope": 0.5 * a} for a in (0.1, -0.2, 0.25, 0.05)]
    batch = [others[0], others[1], {"aero": 0.3, "sensor_slope": -2.0}, others[2], others[3]]
    for k, v in _alone(cfg, batch, 2).items():
        assert corners[2][k] == v, k
    assert nominal["status"] == "OK" and np.isnan(nominal["fail_time_s"])
    # the perturbation reaches the plant: corners differ from the nominal case
    assert all(c["iae"] != nominal["iae"] for c in corners)


def test_nominal_and_corners_agree_with_direct_single_runs(short_study):
    """The batched rows against the unbatched run of the same config: the same case, equal
    to float32 rounding (XLA rounds the vmapped and the unbatched programs differently)."""
    cfg, (nominal, corners) = short_study
    for row, pert in ((nominal, {}), (corners[1], {"aero": -0.3, "sensor_slope": 1.0})):
        direct = _single(cfg, pert)
        for k, v in direct.items():
            assert row[k] == pytest.approx(v, rel=1e-5, abs=1e-9), k
