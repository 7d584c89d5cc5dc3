"""jaxfc as a user installs it: a wheel built from this checkout, installed into a fresh
venv (system site-packages for the dependencies, ``--no-deps`` for jaxfc) and run from a
folder outside the checkout, flies ``jaxfc run``, ``jaxfc mc`` and ``jaxfc tune`` on their
embedded defaults (short overrides), finding its vehicle files in the installed package."""

import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# What the wheel is built from; copied so that the build leaves no build/ or *.egg-info
# in the checkout and no earlier build's files can slip into the wheel.
SOURCES = ("pyproject.toml", "setup.py", "README.md", "jaxfc", "configs")


def _run(cmd, cwd, env, timeout=600):
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, (
        f"{' '.join(map(str, cmd))} exited {done.returncode}\n{done.stdout[-3000:]}\n"
        f"{done.stderr[-3000:]}"
    )
    return done.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """``(venv python, venv bin, a work folder outside the checkout, environment)``."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in SOURCES:
        p = ROOT / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=ignore)
        else:
            shutil.copy2(p, src / name)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["JAX_PLATFORMS"] = "cpu"
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    _run(
        [sys.executable, "-m", "pip", "wheel", ".", "--no-deps", "-w", str(tmp / "dist")], src, env
    )
    (wheel,) = (tmp / "dist").glob("jaxfc-*.whl")
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], tmp, env)
    bindir = venv / ("Scripts" if os.name == "nt" else "bin")
    python = bindir / ("python.exe" if os.name == "nt" else "python")
    _run([python, "-m", "pip", "install", "--no-deps", "-q", str(wheel)], tmp, env)
    work = tmp / "elsewhere"
    work.mkdir()
    return python, bindir, work, env


def _config_files(top: Path) -> dict[Path, bytes]:
    return {
        p.relative_to(top): p.read_bytes() for p in top.glob("*/*") if p.suffix in (".toml", ".md")
    }


def test_the_venv_imports_the_installed_package_not_the_checkout(installed):
    python, _, work, env = installed
    out = _run(
        [
            python,
            "-c",
            "import json, jaxfc, jaxfc.vehicles as c, sys; print(json.dumps("
            "[jaxfc.__file__, str(c.PROJECT_CONFIGS), sys.prefix]))",
        ],
        work,
        env,
    )
    package, configs, prefix = (Path(p).resolve() for p in json.loads(out.strip().splitlines()[-1]))
    assert package.is_relative_to(prefix) and not package.is_relative_to(ROOT), package
    assert configs == package.parent / "data", configs
    # The wheel ships the checkout's configs/ as they are: every config and vehicle file.
    shipped, ours = _config_files(configs), _config_files(ROOT / "configs")
    assert Path("vehicles/slv_generic.toml") in ours and Path("studies/default.toml") in ours
    assert sorted(shipped) == sorted(ours)
    assert shipped == ours


def _vehicle_of(config_toml: Path) -> Path:
    return Path(tomllib.loads(config_toml.read_text())["vehicle"]["file"])


def test_jaxfc_run_flies_the_embedded_default(installed):
    python, bindir, work, env = installed
    _run([bindir / "jaxfc", "run", "run.t_final_s=1", "--out", "runs"], work, env)
    (folder,) = (work / "runs").iterdir()
    metrics = json.loads((folder / "metrics.json").read_text())["metrics"]
    assert metrics["status"] == "OK" and metrics["iae"] > 0
    assert list((folder / "figures").glob("*.png")), "no figures written"
    vehicle = _vehicle_of(folder / "config.toml")
    assert vehicle.name == "slv_generic.toml" and not vehicle.is_relative_to(ROOT), vehicle


def test_jaxfc_mc_flies_the_default_study(installed):
    python, bindir, work, env = installed
    _run(
        [
            bindir / "jaxfc",
            "mc",
            "study.cases=8",
            "study.chunk_size=8",
            'study.controllers=["gain_scheduled_pid"]',
            "study.envelope_cases=2",
            "run.t_final_s=0.5",
            "--devices",
            "1",
            "--out",
            "studies",
        ],
        work,
        env,
    )
    folder = work / "studies" / "default"
    assert len(list(folder.glob("results/*/chunk-*.parquet"))) == 1
    assert (folder / "report.md").is_file()
    meta = json.loads((folder / "study.json").read_text())
    assert meta["study"]["study"]["cases"] == 8
    vehicle = Path(meta["base"]["vehicle"]["file"])
    assert vehicle.name == "slv_generic.toml" and not vehicle.is_relative_to(ROOT), vehicle


def test_jaxfc_tune_runs_the_default_tuning(installed):
    python, bindir, work, env = installed
    _run(
        [
            bindir / "jaxfc",
            "tune",
            "run.solver=euler",
            "tuning.t_final_s=1.0",
            "train.cases=2",
            "validation.cases=3",
            "optimizer.steps=2",
            "baseline.evaluations=3",
            "--no-progress",
            "--out",
            "tuning",
        ],
        work,
        env,
    )
    (folder,) = (work / "tuning").iterdir()
    assert folder.name == "quick_rigid"  # the default tuning's name
    info = json.loads((folder / "tuning.json").read_text())
    assert info["baseline"]["evaluations"] == 3
    assert info["after"]["validation"]["objective"] > 0  # IAE weighs 1: never 0 in flight
    assert tomllib.loads((folder / "tuned.toml").read_text())["vehicle"]["file"] == "slv_generic"
