"""Bad input gets a clear error naming the field, the value and the rule."""

import pytest

from jaxfc.app import main
from jaxfc.config import ConfigError, load_config, parse_config

BASE = """
[run]
name = "t"
t_final_s = 2.0
[vehicle]
file = "slv_generic"
[command]
kind = "ramp"
rate_deg_s = 0.5
[controller]
kind = "adaptive_pd"
gamma = [1.0, 1.0, 1.0]
"""


def _write(tmp_path, text, name="c.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_base_config_is_valid_and_defaults_are_filled(tmp_path):
    cfg = load_config(_write(tmp_path, BASE))
    assert cfg.actuator.position_limit_deg == 8.0
    assert cfg.actuator.rate_limit_deg_s == 10.0
    assert cfg.actuator.acceleration_limit_deg_s2 == 1000.0
    assert cfg.controller.omega_rad_s == 3.5 and cfg.controller.zeta == 0.7


@pytest.mark.parametrize(
    "edit, match",
    [
        (("[run]", "[run]\ncolour = 3"), r"unknown key 'run.colour'"),
        (("[controller]", "[controller]\nomega = 3.0"), r"unknown key 'controller.omega'"),
        (("t_final_s = 2.0", 't_final_s = "long"'), r"run.t_final_s = 'long'.*number"),
        (
            ("gamma = [1.0, 1.0, 1.0]", "gamma = [1.0, -2.0, 1.0]"),
            r"controller.gamma\[1\] = -2.0: adaptation rates must be > 0",
        ),
        (("gamma = [1.0, 1.0, 1.0]", "gamma = [1.0, 0.0, 1.0]"), r"controller.gamma\[1\] = 0.0"),
        (
            ('kind = "adaptive_pd"', 'kind = "adaptive_pd"\nzeta = -0.2'),
            r"reference model is not Hurwitz",
        ),
        (('kind = "adaptive_pd"', 'kind = "adaptive_pd"\nomega_rad_s = 0.0'), r"not Hurwitz"),
        (
            ("[run]", "[run]\ndt_s = 0.01"),
            r"run.dt_s = 0.01: too large for the actuator bandwidth.*omega dt <= 0.2",
        ),
        (("[run]", "[run]\ndt_s = 0.003"), r"must divide the autopilot sample period"),
        (
            ('file = "slv_generic"', 'file = "no_such_vehicle"'),
            r"vehicle.file = 'no_such_vehicle': no such vehicle file",
        ),
        (
            ("[controller]", "[actuator]\nrate_limit_deg_s = -1.0\n[controller]"),
            r"actuator.rate_limit_deg_s = -1.0.*greater than 0",
        ),
        (('kind = "ramp"', 'kind = "spiral"'), r"command.*'spiral'"),
    ],
)
def test_bad_config_is_rejected_with_field_value_and_rule(tmp_path, edit, match):
    old, new = edit
    assert old in BASE
    with pytest.raises(ConfigError, match=match):
        load_config(_write(tmp_path, BASE.replace(old, new, 1)))


def test_guidance_table_must_increase_and_be_finite(tmp_path):
    cmd = '[command]\nkind = "guidance"\ntime_s = [0.0, 5.0, 4.0]\nattitude_deg = [0.0, 1.0, 1.0]\n'
    text = BASE.replace('[command]\nkind = "ramp"\nrate_deg_s = 0.5\n', cmd)
    with pytest.raises(ConfigError, match=r"command.time_s: must be strictly increasing"):
        load_config(_write(tmp_path, text))
    text = text.replace("[0.0, 5.0, 4.0]", "[0.0, 5.0, nan]")
    with pytest.raises(ConfigError, match=r"command.time_s"):
        load_config(_write(tmp_path, text))


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(tmp_path / "absent.toml")


def test_overrides_apply_and_are_validated(tmp_path):
    p = _write(tmp_path, BASE)
    cfg = load_config(p, ["run.seed=7", "controller.gamma=[2.0, 2.0, 2.0]", "run.name=abc"])
    assert cfg.run.seed == 7 and cfg.controller.gamma == [2.0, 2.0, 2.0] and cfg.run.name == "abc"
    with pytest.raises(ConfigError, match=r"controller.gamma\[0\] = -1.0"):
        load_config(p, ["controller.gamma=[-1.0, 1.0, 1.0]"])
    with pytest.raises(ConfigError, match="expected key=value"):
        load_config(p, ["run.seed"])


def test_parse_config_rejects_unknown_section():
    with pytest.raises(ConfigError, match="unknown key 'turbulence'"):
        parse_config({"turbulence": {}})


def test_cli_bad_config_leaves_no_run_folder(tmp_path, capsys):
    p = _write(tmp_path, BASE.replace("gamma = [1.0, 1.0, 1.0]", "gamma = [1.0, 1.0, -1.0]"))
    out = tmp_path / "runs"
    assert main(["run", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "controller.gamma[2] = -1.0" in err
    assert not out.exists() or not any(out.iterdir())


def test_flexible_plant_and_its_perturbations_are_wired(tmp_path):
    from jaxfc.config import build_closed_loop
    from jaxfc.plants import FlexiblePitchPlant

    p = _write(tmp_path, BASE)
    cfg = load_config(
        p,
        [
            "vehicle.plant=flexible",
            "perturbation.sensor_slope=-2.0",
            "perturbation.slosh_frequency=0.15",
        ],
    )
    loop = build_closed_loop(cfg)
    assert isinstance(loop.plant, FlexiblePitchPlant)
    assert float(loop.plant.vehicle.bending.sensor_slope_factor) == -1.0
    assert float(loop.plant.vehicle.slosh.frequency_factor) == pytest.approx(1.15)
    from jaxfc.plants import RigidPitchPlant

    assert isinstance(build_closed_loop(load_config(p)).plant, RigidPitchPlant)


def test_flexible_dispersions_need_the_flexible_plant(tmp_path):
    from jaxfc.studies import load_study

    study = tmp_path / "s.toml"
    base = _write(tmp_path, BASE, "base.toml")
    study.write_text(
        f'[study]\nbase = "{base.as_posix()}"\ncases = 4\nchunk_size = 4\n'
        '[dispersions.bending_frequency]\ndist = "uniform"\nlow = -0.1\nhigh = 0.1\n'
    )
    with pytest.raises(ConfigError, match="needs the flexible plant"):
        load_study(study)
    load_study(study, ["vehicle.plant=flexible"])


# One loader for every kind of config file (jaxfc.config.load_file): the same errors.
def _loaders():
    from jaxfc.config import load_landing_config
    from jaxfc.studies import load_study
    from jaxfc.tuning import load_tuning

    return {
        "run": load_config,
        "landing": load_landing_config,
        "study": load_study,
        "tuning": load_tuning,
    }


@pytest.mark.parametrize("kind", ["run", "landing", "study", "tuning"])
def test_every_loader_names_a_toml_syntax_error_and_a_missing_file(tmp_path, kind):
    load = _loaders()[kind]
    bad = _write(tmp_path, '[run]\nname = "t\n', name=f"{kind}.toml")
    with pytest.raises(ConfigError, match=rf"{kind}\.toml: not valid TOML: .*line 2"):
        load(bad)
    with pytest.raises(ConfigError, match=r"file not found: .*absent\.toml"):
        load(tmp_path / "absent.toml")


def test_a_config_the_rules_accept_is_one_the_simulator_flies(tmp_path):
    """The frame rule is the simulator's (jaxfc.sim.frame_counts), one tolerance for both:
    a horizon a millionth of a frame off whole frames is refused by both."""
    from jaxfc.sim import frame_counts

    off = 2.0 + 1e-8
    with pytest.raises(ValueError):
        frame_counts(off, 0.001, 0.01)
    with pytest.raises(ConfigError, match=r"run.t_final_s = 2.00000001.*whole number of"):
        load_config(_write(tmp_path, BASE.replace("t_final_s = 2.0", f"t_final_s = {off}")))
    assert frame_counts(2.0, 0.001, 0.01) == (200, 10)
    load_config(_write(tmp_path, BASE))
