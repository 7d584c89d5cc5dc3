"""The builder API page (docs/builder.md): its code blocks run as one script, and what they
state holds. A loop assembled from parts is the loop its TOML builds, leaf for leaf, and
flies the same metrics to the bit; a batch flies each case as it flies alone; the gradient
through the flight is a central difference of the flown IAE.

The page's own objects are checked (one run of the page, module scope), so each test
reuses the programs the page compiled: its single flight, its batch and its gradient."""

import os
import re
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxfc.config import build_closed_loop, load_config
from jaxfc.tuning import finite_difference

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "builder.md"

# A fenced block: its language, the rest of its opening line, its text.
FENCE = re.compile(r"^```(\w+)([^\n]*)\n(.*?)^```\s*$", re.M | re.S)
TITLE = re.compile(r'title="([^"]+)"')


def page_blocks(text: str):
    """``(python sources, {file name: text})`` of a page: the ``python`` blocks in order,
    and the blocks with a ``title="name"`` (the files the code reads)."""
    code, files = [], {}
    for lang, info, body in FENCE.findall(text):
        title = TITLE.search(info)
        if title:
            files[title.group(1)] = body
        elif lang == "python":
            code.append(body)
    return code, files


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    """The page run as one script in a fresh folder holding its files: its namespace."""
    code, files = page_blocks(PAGE.read_text(encoding="utf-8"))
    assert len(code) == 5 and list(files) == ["pitch_loop.toml"]
    folder = tmp_path_factory.mktemp("builder_page")
    for name, text in files.items():
        (folder / name).write_text(text, encoding="utf-8")
    namespace = {"__name__": "builder_page"}
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        for i, source in enumerate(code):
            exec(compile(source, f"{PAGE.name}, python block {i + 1}", "exec"), namespace)
    finally:
        os.chdir(cwd)
    namespace["folder"] = folder
    return namespace


def config(page, overrides=()):
    return load_config(page["folder"] / "pitch_loop.toml", list(overrides))


def assert_same_loop(built, assembled):
    """Same structure (static fields included) and every leaf the same type, dtype, shape
    and bits. (Not the weak type: a vehicle file's perturbation factors are weakly typed
    and ``perturb``'s are not, so a config, which perturbs all five rigid factors, differs
    there from a loop that perturbs two; the flight, traced anew, is the same.)"""
    leaves_b, tree_b = jax.tree_util.tree_flatten(built)
    leaves_a, tree_a = jax.tree_util.tree_flatten(assembled)
    assert tree_b == tree_a
    assert len(leaves_b) == len(leaves_a) > 0
    for i, (b, a) in enumerate(zip(leaves_b, leaves_a, strict=True)):
        assert type(b) is type(a), i
        b, a = np.asarray(b), np.asarray(a)
        assert (b.dtype, b.shape) == (a.dtype, a.shape), i
        assert b.tobytes() == a.tobytes(), i


def same_bits(x, y) -> bool:
    return np.asarray(x).tobytes() == np.asarray(y).tobytes()


def test_the_page_flies_its_loops(page):
    result = page["result"]
    assert int(result.status) == 0
    assert set(result.metrics) == {m.name for m in page["jaxfc"].PitchClosedLoop.metrics}
    # The ramp command (0.75 deg by 2 s) is tracked to a fraction of a degree.
    assert 0 < float(result.metrics["iae"]) < 1e-2
    assert 0 < float(result.metrics["peak_attitude_error"]) < np.radians(0.5)
    # The projection's inner set holds the matched initial gains (the page says so).
    assert np.linalg.norm(page["mrac"].initial_gains) < 30.0 / np.sqrt(1.1)


def test_the_assembled_loop_is_the_config_built_loop(page):
    built = build_closed_loop(config(page))
    assert_same_loop(built, page["loop"])
    flown = page["fly"](built, page["key"])
    assert list(flown.metrics) == list(page["result"].metrics)
    for name, value in flown.metrics.items():
        assert same_bits(value, page["result"].metrics[name]), name
    assert same_bits(flown.status, page["result"].status)


def test_the_plant_and_autopilot_variants_are_their_configs(page):
    assert_same_loop(
        build_closed_loop(config(page, ["vehicle.plant=flexible"])), page["flexible_loop"]
    )
    # The gain-scheduled PD of the page: designed at whole seconds over 100 s.
    text = (page["folder"] / "pitch_loop.toml").read_text(encoding="utf-8")
    text = text.split("[controller]")[0].replace("t_final_s = 2.0", "t_final_s = 100.0")
    pd_file = page["folder"] / "pitch_loop_pd.toml"
    pd_file.write_text(text + '[controller]\nkind = "gain_scheduled_pd"\n', encoding="utf-8")
    assert_same_loop(build_closed_loop(load_config(pd_file)), page["pd_loop"])


def test_a_changed_part_is_a_different_loop(page):
    """The comparison sees a single changed number (so the tests above can fail)."""
    built = build_closed_loop(config(page, ["controller.dead_zone_delta=0.4"]))
    with pytest.raises(AssertionError):
        assert_same_loop(built, page["loop"])


def test_set_parameters_is_the_config_with_that_number(page):
    tuned = page["set_parameters"](page["loop"], {"omega": jax.numpy.log(4.0)})
    built = build_closed_loop(config(page, ["controller.omega_rad_s=4.0"]))
    leaves_b = jax.tree_util.tree_leaves(built)
    leaves_t = jax.tree_util.tree_leaves(tuned)
    assert jax.tree_util.tree_structure(built) == jax.tree_util.tree_structure(tuned)
    for b, t in zip(leaves_b, leaves_t, strict=True):
        np.testing.assert_allclose(np.asarray(t), np.asarray(b), rtol=1e-6)


def test_the_batch_flies_each_case_as_it_flies_alone(page):
    fly, loop, keys = page["fly"], page["loop"], page["keys"]
    fractions = np.asarray(page["fractions"])
    alone = [fly(page["with_thrust"](loop, d), keys[i]) for i, d in enumerate(fractions)]
    batch = page["batched"]
    assert np.array_equal(np.asarray(batch.status), [int(r.status) for r in alone])
    for name in alone[0].metrics:
        one_by_one = np.array([float(r.metrics[name]) for r in alone])
        np.testing.assert_allclose(
            np.asarray(batch.metrics[name]), one_by_one, rtol=2e-6, atol=1e-9, err_msg=name
        )
    # The cases differ, so a batch that mixed them up would fail above.
    iae = [float(r.metrics["iae"]) for r in alone]
    assert len(set(iae)) == len(iae)
    # A case keeps the loop's other numbers: thrust -0.1 is the page's loop itself.
    assert_same_loop(page["with_thrust"](loop, page["fractions"][1]), loop)


def test_the_gradient_is_the_central_difference_of_the_flown_iae(page):
    """float32, as the page flies it: a step of 1 % in log omega_m (the difference of two
    flights resolves it; the truncation error is far below the tolerance)."""
    fly, loop, key, set_parameters = page["fly"], page["loop"], page["key"], page["set_parameters"]
    g = float(page["grads"]["omega"])

    def iae(z):
        return fly(set_parameters(loop, z), key).metrics["iae"]

    fd = finite_difference(iae, page["z"], "omega", rel_step=1e-2)
    assert abs(g) > 0.05 * float(page["result"].metrics["iae"])
    assert g == pytest.approx(fd, rel=5e-3)
