"""The HL-20 vehicle file and aero model reproduce the TM-4302 data's check values.

Everything is read from ``configs/vehicles/hl20.toml`` (the repository's own copy); only
the converter round trip needs the shared JSON, located next to the repository.
"""

import copy
import importlib.util
import math
import tomllib
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tomli_w
from scipy.optimize import brentq, minimize_scalar

from jaxfc.vehicles import COEFFICIENTS, EFFECTORS, ControlMixer, deflections, load_reentry_vehicle

ROOT = Path(__file__).resolve().parent.parent
TOML = ROOT / "configs" / "vehicles" / "hl20.toml"
SHARED_JSON = ROOT.parent / "shared" / "data" / "hl20_tm4302.json"
# Vehicle-file effector sections -> jaxfc effector names.
FILE_EFFECTOR = {
    "elevator_symmetric_wing_flaps": "elevator",
    "aileron_differential_wing_flaps": "aileron",
    "rudder": "rudder",
    "positive_body_flaps": "lower_body_flap",
    "negative_body_flaps": "upper_body_flap",
    "differential_body_flaps": "differential_body_flap",
}
DEG = math.pi / 180.0


def assert_published(actual, published, name=""):
    """``actual`` rounds to ``published`` at the digits it is printed with.

    The check values are rounded to 6 significant figures (some, e.g. L/D, to 5): the
    tolerance is half a unit in the last printed digit, so "about 5 figures" is exact.
    """
    actual, published = float(np.asarray(actual)), float(published)
    if published == 0.0:
        assert abs(actual) < 1e-12, name
        return
    mantissa = repr(abs(published)).split("e")[0].replace(".", "").lstrip("0")
    digits = max(len(mantissa), 1)
    half_unit = 0.5 * 10.0 ** (math.floor(math.log10(abs(published))) - digits + 1)
    assert abs(actual - published) <= half_unit * (1 + 1e-9), (
        f"{name}: {actual!r} does not round to the published {published!r} "
        f"({digits} significant figures)"
    )


@pytest.fixture(scope="module", autouse=True)
def x64():
    with jax.enable_x64(True):
        yield


@pytest.fixture(scope="module")
def data():
    with TOML.open("rb") as f:
        return tomllib.load(f)


@pytest.fixture(scope="module")
def checks(data):
    return data["check_values"]


@pytest.fixture(scope="module")
def aero(x64):
    return load_reentry_vehicle(TOML).aero


@eqx.filter_jit
def _coefficients(aero, alpha_deg, beta_deg, rates, airspeed, deflection_deg):
    """(about the reference point, about the CG); angles and deflections in deg."""
    args = (alpha_deg * DEG, beta_deg * DEG, rates, airspeed, deflection_deg * DEG)
    return aero.about_reference(*args), aero(*args)


def _evaluate(aero, alpha_deg, beta_deg=0.0, rates=(0.0, 0.0, 0.0), airspeed=100.0, **d_deg):
    """One compiled evaluation for every call: all arguments become float64 arrays."""
    d = np.array([d_deg.get(e, 0.0) for e in EFFECTORS])
    f = [jnp.asarray(x, dtype=float) for x in (alpha_deg, beta_deg, rates, airspeed, d)]
    return _coefficients(aero, *f)


def _clean(aero, alpha_deg, beta_deg=0.0, cg=False):
    """Coefficients at beta, controls 0, rates 0 (deg in)."""
    return _evaluate(aero, alpha_deg, beta_deg)[1 if cg else 0]


@pytest.mark.parametrize("row", range(4))
def test_basic_coefficients_match_check_values(aero, checks, row):
    expect = checks["basic_beta0_controls0"][row]
    a = expect["alpha_deg"] * DEG
    ref = _clean(aero, expect["alpha_deg"])
    cg = _clean(aero, expect["alpha_deg"], cg=True)
    got = {
        "CL": ref.lift(a),
        "CD": ref.drag(a),
        "Cm_ref": ref.Cm,
        "Cm_cg": cg.Cm,
        "CX": ref.CX,
        "CZ": ref.CZ,
        "L_over_D": ref.lift(a) / ref.drag(a),
    }
    for key, value in got.items():
        assert_published(float(value), expect[key], key)


def test_derivatives_at_alpha_5_match_check_values(aero, checks):
    expect = checks["derivatives_at_alpha_5"]
    a5 = 5.0

    def coeff(alpha_deg, beta_deg=0.0, cg=False, **d_deg):
        c = _evaluate(aero, alpha_deg, beta_deg, **d_deg)[1 if cg else 0]
        return c, c.lift(alpha_deg * DEG)

    # Exact derivatives by autodiff (the data used a 0.001 deg central difference).
    cl_alpha = jax.grad(lambda a: coeff(a)[1])(a5)  # per deg: coeff takes alpha in deg
    cm_alpha_ref = jax.grad(lambda a: coeff(a)[0].Cm)(a5)
    cm_alpha_cg = jax.grad(lambda a: coeff(a, cg=True)[0].Cm)(a5)
    assert_published(cl_alpha, expect["CL_alpha_per_deg"])
    assert_published(cl_alpha / DEG, expect["CL_alpha_per_rad"])
    assert_published(cm_alpha_ref, expect["Cm_alpha_per_deg_ref"])
    assert_published(cm_alpha_cg, expect["Cm_alpha_per_deg_cg"])

    # beta and control derivatives: a +1 deg step, as the data's method says.
    base, base_cl = coeff(a5)
    base_cg, _ = coeff(a5, cg=True)
    b1, _ = coeff(a5, 1.0)
    b1_cg, _ = coeff(a5, 1.0, cg=True)
    assert_published(b1.CY - base.CY, expect["CY_beta_per_deg"])
    assert_published(b1.Cl - base.Cl, expect["Cl_beta_per_deg"])
    assert_published(b1.Cn - base.Cn, expect["Cn_beta_per_deg_ref"])
    assert_published(b1_cg.Cn - base_cg.Cn, expect["Cn_beta_per_deg_cg"])

    def step(effector):
        return coeff(a5, **{effector: 1.0})

    de, de_cl = step("elevator")
    assert_published(de.Cm - base.Cm, expect["Cm_de_per_deg"])
    assert_published(de.CZ - base.CZ, expect["CZ_de_per_deg"])
    assert_published(de_cl - base_cl, expect["CL_de_per_deg"])
    da, _ = step("aileron")
    assert_published(da.Cl - base.Cl, expect["Cl_da_per_deg"])
    assert_published(da.Cn - base.Cn, expect["Cn_da_per_deg"])
    dr, _ = step("rudder")
    assert_published(dr.Cn - base.Cn, expect["Cn_dr_per_deg"])
    assert_published(dr.Cl - base.Cl, expect["Cl_dr_per_deg"])
    assert_published(dr.CY - base.CY, expect["CY_dr_per_deg"])


def _roots(f, lo=-10.0, hi=30.0, step=0.25):
    grid = np.arange(lo, hi + step / 2, step)
    values = [f(a) for a in grid]
    return [
        brentq(f, grid[i], grid[i + 1], xtol=1e-12)
        for i in range(len(grid) - 1)
        if np.sign(values[i]) != np.sign(values[i + 1])
    ]


def test_trim_alpha_matches_check_values(aero, checks):
    expect = checks["trim_controls0_beta0"]
    roots_ref = _roots(lambda a: float(_clean(aero, a).Cm))
    roots_cg = _roots(lambda a: float(_clean(aero, a, cg=True).Cm))
    assert len(roots_ref) == len(expect["alpha_trim_deg_ref"])
    assert len(roots_cg) == len(expect["alpha_trim_deg_cg"])
    for got, published in zip(
        roots_ref + roots_cg,
        expect["alpha_trim_deg_ref"] + expect["alpha_trim_deg_cg"],
        strict=True,
    ):
        assert_published(got, published, "alpha_trim")
    cl = _clean(aero, roots_ref[0]).lift(roots_ref[0] * DEG)
    assert_published(cl, expect["CL_at_trim_ref"][0])


def test_max_lift_to_drag_matches_check_values(aero, checks):
    expect = checks["max_L_over_D_controls0_beta0"]

    def lift_drag(alpha_deg):
        c = _clean(aero, alpha_deg)
        a = alpha_deg * DEG
        return c.lift(a), c.drag(a)

    def minus_ld(a):
        cl, cd = lift_drag(a)
        return -float(cl / cd)

    best = minimize_scalar(minus_ld, bounds=(0.0, 25.0), method="bounded", options={"xatol": 1e-8})
    assert_published(-best.fun, expect["L_over_D_max"])
    assert_published(best.x, expect["alpha_deg"])
    # The optimum is flat, so its alpha (and CL there) is ill-conditioned: check the polar
    # instead. At the alpha where CL is the published CL, CD must be the published CD.
    alpha_cl = brentq(lambda a: float(lift_drag(a)[0]) - expect["CL"], 12.0, 15.0, xtol=1e-12)
    assert_published(alpha_cl, expect["alpha_deg"], "alpha at CL")
    assert_published(lift_drag(alpha_cl)[1], expect["CD"], "CD")


def _full_state(aero, vector):
    d_deg = {FILE_EFFECTOR[k]: v for k, v in vector["deflections_deg"].items()}
    rates = (vector["p_rad_s"], vector["q_rad_s"], vector["r_rad_s"])
    return _evaluate(aero, vector["alpha_deg"], vector["beta_deg"], rates, vector["V_m_s"], **d_deg)


def test_full_state_test_vector(aero, checks):
    vector = checks["full_state_test_vector"]
    ref, cg = _full_state(aero, vector)
    for name in COEFFICIENTS:
        assert_published(getattr(ref, name), vector["coefficients_about_ref"][name], name)
        assert_published(getattr(cg, name), vector["coefficients_about_cg"][name], name)
    # The unresolved differential-body-flap CX sign: flipping it gives the stated alternative.
    e, c = EFFECTORS.index("differential_body_flap"), COEFFICIENTS.index("CX")
    flipped = eqx.tree_at(
        lambda m: m.control_polynomials, aero, aero.control_polynomials.at[e, :, c].multiply(-1)
    )
    ref_flipped, _ = _full_state(flipped, vector)
    assert_published(ref_flipped.CX, vector["CX_if_differential_body_flap_CX_sign_is_flipped"])


def test_lateral_symmetry_of_the_model(aero):
    """Mirroring sideslip, roll/yaw rates and antisymmetric surfaces mirrors the vehicle."""
    d = {"elevator": 3.0, "aileron": 4.0, "rudder": -6.0, "differential_body_flap": 2.0}
    mirrored = {k: v if k == "elevator" else -v for k, v in d.items()}  # antisymmetric: flip
    c = _evaluate(aero, 12.0, 3.0, (0.2, 0.05, -0.1), 120.0, **d)[1].as_array()
    m = _evaluate(aero, 12.0, -3.0, (-0.2, 0.05, 0.1), 120.0, **mirrored)[1].as_array()
    signs = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])  # CX, CY, CZ, Cl, Cm, Cn
    np.testing.assert_allclose(m, signs * c, rtol=1e-12, atol=1e-15)
    # |beta| and |d| have zero slope at 0: no first-order lateral-to-longitudinal coupling.
    slope = jax.jacfwd(lambda b: _evaluate(aero, 8.0, b, **d)[1].as_array())(0.0)
    np.testing.assert_array_equal(np.asarray(slope)[[0, 2, 4]], 0.0)  # CX, CZ, Cm


def test_dispersion_factors_scale_their_terms(aero):
    nominal, _ = _evaluate(aero, 10.0, elevator=5.0)
    clean, _ = _evaluate(aero, 10.0)
    m, e = COEFFICIENTS.index("Cm"), EFFECTORS.index("elevator")
    scaled = eqx.tree_at(
        lambda x: (x.datum_factor, x.control_factor),
        aero,
        (aero.datum_factor.at[m].set(1.45), aero.control_factor.at[e, m].set(0.8)),
    )
    got, _ = _evaluate(scaled, 10.0, elevator=5.0)
    expect = 1.45 * clean.Cm + 0.8 * (nominal.Cm - clean.Cm)
    np.testing.assert_allclose(got.Cm, expect, rtol=1e-12)
    np.testing.assert_allclose(got.CZ, nominal.CZ, rtol=1e-12)


def test_mixer_maps_demands_to_elevons_rudder_and_speed_brake():
    mixer = ControlMixer.elevon_rudder(speed_brake=10 * DEG)
    demand = jnp.array([2.0, 5.0, -3.0]) * DEG  # delta_ail, delta_e, delta_rud
    surfaces = np.rad2deg(np.asarray(mixer.surfaces(demand)))
    np.testing.assert_allclose(surfaces, [7.0, 3.0, -3.0, -10.0, -10.0, 10.0, 10.0], atol=1e-12)
    effectors = np.rad2deg(np.asarray(mixer.effectors(demand)))
    # de, da, dr, dfp (lower), dfn (upper), ddf
    np.testing.assert_allclose(effectors, [5.0, 2.0, -3.0, 10.0, -10.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(deflections(rudder=0.1), [0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="unknown effector 'flaperon'"):
        deflections(flaperon=0.1)


def test_vehicle_mass_properties_in_si(data):
    v = load_reentry_vehicle(TOML)
    us = data["mass_properties"]["source_us_units"]
    factor = data["mass_properties"]["conversion_factors"]["kgm2_per_slugft2"]
    np.testing.assert_allclose(v.mass, us["weight_lb"] * 0.45359237, rtol=1e-6)
    np.testing.assert_allclose(v.iyy, us["Iyy_slugft2"] * factor, rtol=1e-6)
    assert float(v.ixz) == 0.0  # not found in the source: assumed 0, and documented
    assert "NOT FOUND" in data["mass_properties"]["ixz_note"]
    np.testing.assert_allclose(
        np.asarray(v.inertia) @ np.asarray(v.inverse_inertia), np.eye(3), atol=1e-12
    )


def _converter():
    path = ROOT / "configs" / "vehicles" / "convert_hl20.py"
    spec = importlib.util.spec_from_file_location("convert_hl20", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(
    not SHARED_JSON.is_file(),
    reason="the shared HL-20 data (../shared/data/hl20_tm4302.json next to the repository) "
    "is absent; the committed hl20.toml is used as it is",
)
def test_converter_round_trip_reproduces_the_committed_file(tmp_path):
    out = tmp_path / "hl20.toml"
    assert _converter().main([str(SHARED_JSON), "-o", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == TOML.read_text(encoding="utf-8")
    assert _converter().main([str(SHARED_JSON), "--check"]) == 0


def test_vehicle_file_has_no_machine_paths():
    text = (
        TOML.read_text(encoding="utf-8") + (ROOT / "configs/vehicles/convert_hl20.py").read_text()
    )
    for marker in ("/" + "work/", "/" + "home/", "/" + "tmp/", "C:\\"):
        assert marker not in text


def _bad(data, tmp_path, edit):
    broken = copy.deepcopy(data)
    edit(broken)
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(broken))
    return path


def _set(path, value):
    def edit(d):
        *head, last = path.split(".")
        node = d
        for k in head:
            node = node[k]
        if value is KeyError:
            del node[last]
        else:
            node[last] = value

    return edit


@pytest.mark.parametrize(
    "edit, match",
    [
        (_set("mass_properties.mass_kg", KeyError), r"missing 'mass_properties.mass_kg'"),
        (_set("aero.damping.Cm", KeyError), r"missing 'aero.damping.Cm.q'"),
        (
            _set("mass_properties.mass_kg", -8663.6),
            r"mass_properties.mass_kg = -8663.6: must be > 0",
        ),
        (_set("mass_properties.izz_kg_m2", float("nan")), r"izz_kg_m2 = nan: must be finite"),
        (
            lambda d: d["aero"]["datum"]["CZ"]["published"].__setitem__(3, float("nan")),
            r"aero.datum.CZ.published\[3\] = nan: must be finite",
        ),
        (_set("vehicle.kind", "launch_vehicle"), r"vehicle.kind = 'launch_vehicle'"),
        (_set("aero.controls.rudder.Cn.sign", 2), r"rudder.Cn.sign = 2: must be \+1 or -1"),
        (
            _set("aero.controls.rudder.Cn.multiplier", "square"),
            r"rudder.Cn.multiplier = 'square': must be one of",
        ),
        (_set("aero.controls.rudder.Cn.column", "term_l"), r"Cn is fed by the column 'term_n'"),
        (
            _set(
                "aero.damping.alpha_deg",
                [0.0, 5.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0, 22.0, 21.0, 30.0],
            ),
            r"aero.damping.alpha_deg: must be strictly increasing",
        ),
        (_set("mass_properties.ixz_kg_m2", 3.0e4), r"ixz_kg_m2 = 30000.0: makes the inertia"),
        (_set("mass_properties.ixx_kg_m2", 1.0e5), r"triangle inequality"),
        (_set("geometry.cg_station_m", 12.0), r"cg_station_m = 12.0: must lie on the body"),
        (_set("aero.datum.regressor", ["1", "a", "cos(a)"]), r"'cos\(a\)': unknown regressor"),
        (_set("controls.limits_deg.rudder", [30.0, -30.0]), r"rudder = \[30.0, -30.0\]"),
    ],
    ids=[
        "missing-mass",
        "missing-damping-table",
        "negative-mass",
        "nan-inertia",
        "nan-coefficient",
        "wrong-kind",
        "bad-sign",
        "bad-multiplier",
        "wrong-column",
        "damping-knots-not-increasing",
        "ixz-not-positive-definite",
        "unphysical-inertia",
        "cg-off-the-body",
        "unknown-regressor",
        "inverted-limits",
    ],
)
def test_bad_vehicle_file_is_rejected_with_field_value_and_rule(data, tmp_path, edit, match):
    with pytest.raises(ValueError, match=match):
        load_reentry_vehicle(_bad(data, tmp_path, edit))


def test_missing_vehicle_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="vehicle file not found"):
        load_reentry_vehicle(tmp_path / "absent.toml")


def test_ixz_is_configurable(data, tmp_path):
    v = load_reentry_vehicle(_bad(data, tmp_path, _set("mass_properties.ixz_kg_m2", 1500.0)))
    assert float(v.ixz) == 1500.0
    assert float(v.inertia[0, 2]) == -1500.0
