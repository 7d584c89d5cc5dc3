"""The documentation: the site builds with ``mkdocs build --strict``, offline, and the README
stays a README."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

SETUP_COMMANDS = (
    "pip install -e . && jaxfc mc",
    'pip install -e ".[test]" && python -m pytest -q',
)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    # Any attempt to reach the network fails fast: the build must not need it.
    for var in ("HTTP_PROXY", "HTTPS_PROXY", "http_proxy", "https_proxy"):
        env[var] = "http://127.0.0.1:9"
    for var in ("NO_PROXY", "no_proxy"):
        env.pop(var, None)
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr}"
    return out


def test_site_builds_strict_with_every_page(site):
    for page in (
        "index.html",
        "usage/index.html",
        "builder/index.html",
        "chapter2/index.html",
        "chapter3/index.html",
        "chapter4/index.html",
        "montecarlo/index.html",
        "tuning/index.html",
        "benchmarks/index.html",
        "design/index.html",
        "configuration/index.html",
        "tests/index.html",
    ):
        assert (site / page).is_file(), page


def test_api_reference_is_rendered_from_the_docstrings(site):
    simulation = (site / "api/simulation/index.html").read_text(encoding="utf-8")
    for name in ("jaxfc.sim.simulate", "jaxfc.sim.FixedStepRK"):
        assert f'id="{name}"' in simulation, name
    laws = (site / "api/adaptation/index.html").read_text(encoding="utf-8")
    for name in ("jaxfc.adaptation.QuadraticLaw", "jaxfc.adaptation.ProjectionLaw"):
        assert f'id="{name}"' in laws, name


def test_configuration_reference_lists_the_models_keys(site):
    from jaxfc.config import LandingConfig, RunConfig
    from jaxfc.studies import StudyConfig
    from jaxfc.tuning import TuneConfig

    page = (site / "configuration/index.html").read_text(encoding="utf-8")
    for model in (RunConfig, StudyConfig, TuneConfig, LandingConfig):
        for key in model.model_fields:
            assert f"<code>{key}</code>" in page, f"{model.__name__}.{key}"
    for key in ("dt_s", "gamma_longitudinal", "envelope_cases", "learning_rate"):
        assert f"<code>{key}</code>" in page, key


def test_figures_are_served_from_the_committed_results(site):
    served = site / "figures/default_study/figures/envelopes.png"
    committed = ROOT / "experiments/results/default_study/figures/envelopes.png"
    assert served.read_bytes() == committed.read_bytes()


def test_readme_is_short_and_keeps_the_two_commands():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    for command in SETUP_COMMANDS:
        assert command in text, command
    assert "DESIGN.md" not in text
