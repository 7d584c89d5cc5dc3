"""What the tuner needs of each kind of closed loop: one small table, by loop kind.

A tuning file's ``tuning.base`` is a run config (the launch vehicle's pitch loop) or a
landing config (the HL-20's approach and landing); its kind is read from the file's
sections as a study reads it (:func:`jaxfc.studies.kind_of_base`). A
:class:`TuningKind` gives the tuner everything that differs between the two, so
:func:`~jaxfc.tuning.load_tuning`, :func:`~jaxfc.tuning.build_problem` and
:func:`~jaxfc.tuning.run_tuning` are one code path:

* the tunables (:data:`~jaxfc.tuning.TUNABLE_TABLES`) and the objective terms
  (:data:`~jaxfc.tuning.TERM_SETS`), and the rules on them that need no base config;
* the base config: load it with the controller to tune and the horizon, check the
  tunables' starts against it, build its closed loop, its horizon and design time;
* the tuned config: the base with the tuned numbers written where the controller keeps
  them (``[controller]`` of a run config, ``[controllers.<law>]`` of a landing config),
  and its portable form for ``tuned.toml``.

**Landing.** ``tuning.controller`` names the update law (``quadratic``,
``rectangular_projection`` or ``barrier``, :data:`jaxfc.config.CONTROLLERS`); the tunables
are the two channels' adaptation rates, each as the base config gives it (one shared
rate: one tuned number; one per regressor entry: the vector), and the reference poles of
the alpha, bank and sideslip channels (``omega_<ch>``, ``zeta_<ch>``,
``integral_pole_<ch>``, written to ``reference.<ch>``): a changed pole re-places its
channel and redesigns the law around it as the config's law section does. The alpha
channel's single-input placement is Ackermann's formula in JAX (differentiable); the
lateral channel's two-input placement has no unique gain and is the build's own YT
placement through a host callback, so the bank and sideslip poles are for the
derivative-free tuners and refused with a gradient method (``optimizer.steps > 0``). The
time-on-limit metrics have no smooth surrogate for the landing loop and are refused with
a gradient method (``optimizer.steps > 0``); margins and the stability guard read the
pitch loop's frozen-time model and are refused too.
"""

from __future__ import annotations

import abc
from pathlib import Path

import equinox as eqx
import numpy as np

from .. import config as C
from ..config._base import ConfigError, apply_overrides
from ..config._landing import CONTROLLERS, build_landing, load_landing_config, parse_landing_config
from ..config._run import load_config, parse_config
from ..controllers._rlv_mrac import replace_poles
from ..studies._loop_kinds import LANDING, PITCH, LoopKind, kind_of_config
from ..vehicles._files import PROJECT_CONFIGS
from ._objective import TERM_SETS
from ._parameters import TUNABLE_TABLES
from ._report import KEY_TERMS


class TuningKind(abc.ABC):
    """What the tuner needs of one kind of closed loop (module notes). Subclasses:
    :class:`PitchTuning`, :class:`LandingTuning`."""

    loop: LoopKind
    key_terms: tuple[str, ...]  # reported for every tuning, weighted or not

    @property
    def name(self) -> str:
        return self.loop.name

    @property
    def tunables(self) -> dict:
        """Tunable name -> :class:`~jaxfc.tuning.Tunable`."""
        return TUNABLE_TABLES[self.name]

    @property
    def terms(self):
        """The objective's :class:`~jaxfc.tuning.TermSet`."""
        return TERM_SETS[self.name]

    def check_names(self, cfg, source: str) -> None:
        """The tunables and terms are this loop's (no base config needed)."""
        if not cfg.tunables:
            raise ConfigError(
                f"{source}: tunables: select at least one of {', '.join(self.tunables)}"
            )
        for name in cfg.tunables:
            if name not in self.tunables:
                self.unknown_tunable(name, source)
        for term in cfg.objective.weights:
            if term not in self.terms.units:
                raise ConfigError(
                    f"{source}: objective.weights.{term}: unknown term; terms: "
                    + ", ".join(self.terms.units)
                )

    def unknown_tunable(self, name: str, source: str) -> None:
        raise ConfigError(
            f"{source}: tunables.{name}: unknown tunable; tunables: {', '.join(self.tunables)}"
        )

    @abc.abstractmethod
    def load_base(self, cfg, base_path: Path, overrides: list[str], path: Path):
        """The validated base config of the tuning file ``path`` with the controller to
        tune, the tuning's horizon (``tuning.t_final_s``) and ``overrides`` applied."""

    @abc.abstractmethod
    def starts(self, cfg, base, source: str) -> dict[str, tuple[str, np.ndarray]]:
        """Per tunable, ``(its config key, its starting value in config units)`` in the
        base config (a :class:`ConfigError` where the controller has no such number)."""

    def check(self, cfg, base, source: str) -> None:
        """Rules against the base config: each start strictly inside its bounds and
        positive, and CMA-ES given at least two numbers."""
        size = 0
        for name, (key, start) in self.starts(cfg, base, source).items():
            size += start.size
            _starts_inside(source, name, key, start, cfg.tunables[name])
        if cfg.baseline.method == "cmaes" and size < 2:
            raise ConfigError(
                f"{source}: baseline.method = 'cmaes': CMA-ES needs at least 2 tuned numbers; "
                f"the tunables {list(cfg.tunables)} have {size}"
            )

    @abc.abstractmethod
    def build(self, cfg, base):
        """The base closed loop (undispersed) of the controller being tuned."""

    def horizon(self, base) -> tuple[float, float, str]:
        """``(t_final (s), dt (s), solver)``."""
        return self.loop.horizon(base)

    def design_time(self, base) -> float:
        """The MRAC design time (s) at which re-matched initial gains are designed."""
        return 0.0

    def tied(self, cfg, base) -> tuple[bool, ...]:
        """Per tunable, whether the base gives it as one shared number (``()``: none)."""
        return ()

    def redesign(self, cfg, base):
        """:attr:`jaxfc.tuning.ParameterSpace.redesign` (``None``: the pitch loop's
        re-matched initial gains)."""
        return None

    @abc.abstractmethod
    def section(self, cfg) -> str:
        """The config section the tuned numbers are written to."""

    @abc.abstractmethod
    def tuned_config(self, base, space, z, name: str, controller: str | None = None, loop=None):
        """The base config with the tuned numbers, validated (``loop``: the base closed
        loop, when the numbers depend on it, :meth:`ParameterSpace.config_values`)."""

    @abc.abstractmethod
    def portable(self, config) -> dict:
        """The config as a mapping for a TOML file, its vehicle named as the project
        names it (no machine path)."""

    def study_section(self, cfg) -> dict:
        """Extra keys of the validation study's ``[study]`` (``study.toml``)."""
        return {}


def project_vehicle(path: str) -> str:
    """A vehicle file as the project names it: its stem when it is one of the project's
    ``configs/vehicles/``, else as given."""
    f = Path(path)
    if f.parent.resolve() == (PROJECT_CONFIGS / "vehicles").resolve():
        return f.stem
    return path


def _starts_inside(source: str, name: str, key: str, start, b) -> None:
    lo = -np.inf if b.lower is None else b.lower
    hi = np.inf if b.upper is None else b.upper
    if not (np.all(start > lo) and np.all(start < hi) and np.all(start > 0)):
        raise ConfigError(
            f"{source}: tunables.{name}: the starting value {key} = "
            f"{np.round(start, 6).tolist()} must lie strictly inside (lower, upper) = "
            f"({b.lower}, {b.upper}) and be > 0"
        )


class PitchTuning(TuningKind):
    """The launch vehicle's pitch loop: a run config, optionally with a controller of a
    controller set."""

    loop = PITCH
    key_terms = KEY_TERMS

    def load_base(self, cfg, base_path, overrides, path):
        from ..studies._comparisons import load_controllers, with_controller

        t, path = cfg.tuning, Path(path)
        base = load_config(base_path)
        if t.controller_set or t.controller:
            if not (t.controller_set and t.controller):
                raise ConfigError(
                    f"{path.name}: tuning.controller_set and tuning.controller go together"
                )
            table = load_controllers(path.parent / t.controller_set, keyed=True)
            if t.controller not in table:
                raise ConfigError(
                    f"{path.name}: tuning.controller = {t.controller!r}: not in "
                    f"{t.controller_set} (has {list(table)})"
                )
            base = with_controller(base, table[t.controller][1])
        run = {"save_history": False}
        if t.t_final_s is not None:
            run["t_final_s"] = t.t_final_s
        d = base.to_dict()
        d["run"].update(run)
        d = apply_overrides(d, overrides)
        return parse_config(d, source=f"{path.name} (base {base_path.name})")

    def starts(self, cfg, base, source):
        from ..config._build import build_closed_loop

        c = base.controller
        if c.kind.startswith("gain_scheduled") or c.kind == "aac":
            raise ConfigError(
                f"{source}: the controller is {c.kind!r}: tuning reaches the adaptive "
                "autopilots' numbers (reference model, Gamma, bounds); choose an adaptive "
                "controller (adaptive_pd or adaptive_pid)"
            )
        loop = build_closed_loop(base)
        out = {}
        for name in cfg.tunables:
            t = self.tunables[name]
            try:
                value = np.asarray(t.get(loop))
            except (ValueError, AttributeError):
                raise ConfigError(
                    f"{source}: tunables.{name}: the controller ({c.kind}, law {c.law!r}) has "
                    f"no {t.description}; it needs controller.{t.config_key}"
                ) from None
            out[name] = (f"controller.{t.config_key}", value / t.scale)
        return out

    def check(self, cfg, base, source):
        super().check(cfg, base, source)
        for key in ("margins", "stability_guard"):
            m = getattr(cfg.objective, key)
            if m is None:
                continue
            for i, tm in enumerate(m.times_s):
                if tm > base.run.t_final_s:
                    raise ConfigError(
                        f"{source}: objective.{key}.times_s[{i}] = {tm}: after the end of "
                        f"the flight (run.t_final_s = {base.run.t_final_s})"
                    )

    def build(self, cfg, base):
        from ..config._build import build_closed_loop

        return build_closed_loop(base)

    def design_time(self, base):
        return base.controller.design_time_s

    def section(self, cfg):
        return "controller"

    def tuned_config(self, base, space, z, name, controller=None, loop=None):
        if loop is None and space.floor_load is not None:
            loop = self.build(None, base)
        d = base.to_dict()
        d["controller"].update(space.config_values(z, loop))
        d["run"]["name"] = name
        d["run"]["save_history"] = True
        return C.parse_config(d, source=f"tuned {name}")

    def portable(self, config):
        d = config.to_dict()
        d["vehicle"]["file"] = project_vehicle(d["vehicle"]["file"])
        return d


# Numbers a landing tuning cannot reach, and why (checked before the general rule).
_LANDING_REFUSED = {
    q: f"the landing loop's reference poles are per channel: use {q}_alpha, {q}_bank or {q}_beta"
    for q in ("omega", "zeta", "integral_pole")
}

_CHANNELS = {"alpha": "longitudinal", "bank": "lateral", "beta": "lateral"}


def _redesign(section, channels: tuple[str, ...]):
    """The landing loop's redesign after reference poles changed: each of ``channels``
    (``"longitudinal"``, ``"lateral"``) re-placed (:func:`jaxfc.controllers.replace_poles`)
    and its update law redesigned around it by the landing config's law section
    (``section.redesigned``: the barrier's ``M`` from the new ``A_m``, the rectangular box
    about the new initial gains)."""

    def redesign(old_loop, loop):
        for name in channels:
            channel = replace_poles(getattr(loop.autopilot, name))
            design = {"theta": channel.initial_gains, "a_m": channel.reference.a_m}
            channel = eqx.tree_at(
                lambda c: c.law, channel, section.redesigned(name, channel.law, design)
            )
            loop = eqx.tree_at(lambda lp, name=name: getattr(lp.autopilot, name), loop, channel)
        return loop

    return redesign


def _at(data: dict, dotted: str):
    *parents, key = dotted.split(".")
    for p in parents:
        data = data[p]
    return data, key


class LandingTuning(TuningKind):
    """The HL-20's approach and landing: a landing config and the update law named by
    ``tuning.controller`` (module notes)."""

    loop = LANDING
    key_terms = (
        "tracking_iae",
        "control_effort",
        "peak_surface_rate",
        "peak_alpha_error",
        "time_on_rate_limit",
    )

    REFUSED = _LANDING_REFUSED

    def unknown_tunable(self, name, source):
        if name in self.REFUSED:
            raise ConfigError(
                f"{source}: tunables.{name}: not tunable on a landing base: " + self.REFUSED[name]
            )
        if name in TUNABLE_TABLES["pitch"]:
            raise ConfigError(
                f"{source}: tunables.{name}: a tunable of the launch vehicle's pitch loop; a "
                f"landing base (tuning.base) tunes {', '.join(self.tunables)}"
            )
        super().unknown_tunable(name, source)

    def check_names(self, cfg, source):
        super().check_names(cfg, source)
        o = cfg.objective
        if cfg.optimizer.steps > 0:
            for name in cfg.tunables:
                if not self.tunables[name].differentiable:
                    raise ConfigError(
                        f"{source}: tunables.{name}: the bank and sideslip reference models "
                        "are one two-input pole placement, whose gain is not unique (the "
                        "build takes scipy.signal.place_poles' robust YT choice, NumPy), so "
                        "the objective has no derivative in their poles; a gradient method "
                        f"(optimizer.steps = {cfg.optimizer.steps}) cannot tune them. Use "
                        "optimizer.steps = 0 with a derivative-free baseline, or the alpha "
                        "channel's poles (omega_alpha, zeta_alpha, integral_pole_alpha)"
                    )
            for term, w in o.weights.items():
                if term in self.terms.without_gradient and w > 0:
                    raise ConfigError(
                        f"{source}: objective.weights.{term} = {w}: the landing loop's "
                        f"{term} integrates an indicator (any surface on its limit), whose "
                        "gradient is zero almost everywhere, and has no smooth surrogate; a "
                        f"gradient method (optimizer.steps = {cfg.optimizer.steps}) cannot "
                        "use it. Use peak_surface_rate / peak_surface_deflection, or "
                        "optimizer.steps = 0 with a derivative-free baseline"
                    )
        for key in ("margins", "stability_guard"):
            if getattr(o, key) is not None:
                raise ConfigError(
                    f"{source}: objective.{key}: reads the frozen-time loop of the launch "
                    "vehicle's pitch loop (jaxfc.analysis.loop_matrices); a landing base has "
                    "none"
                )

    def load_base(self, cfg, base_path, overrides, path):
        t, name = cfg.tuning, Path(path).name
        if t.controller_set is not None:
            raise ConfigError(
                f"{name}: tuning.controller_set = {t.controller_set!r}: a landing base "
                "carries its update laws in [controllers]; name one in tuning.controller "
                f"(one of {list(CONTROLLERS)})"
            )
        if t.controller is None:
            raise ConfigError(
                f"{name}: tuning.controller: missing; a landing base (tuning.base = "
                f"{t.base!r}) needs the update law to tune, one of {list(CONTROLLERS)}"
            )
        if t.controller not in CONTROLLERS:
            raise ConfigError(
                f"{name}: tuning.controller = {t.controller!r}: not an update law of the "
                f"landing loop; use one of {list(CONTROLLERS)}"
            )
        horizon = [] if t.t_final_s is None else [f"scenario.t_final_s={t.t_final_s!r}"]
        return load_landing_config(base_path, horizon + list(overrides))

    def _law(self, cfg, base):
        return getattr(base.controllers, cfg.tuning.controller)

    def _key(self, cfg, name: str) -> str:
        """The tunable's key from the config's top (a dotted ``config_key`` already is)."""
        key = self.tunables[name].config_key
        return key if "." in key else f"controllers.{cfg.tuning.controller}.{key}"

    def starts(self, cfg, base, source):
        data = base.model_dump(mode="json")
        out = {}
        for name in cfg.tunables:
            key = self._key(cfg, name)
            parent, leaf = _at(data, key)
            out[name] = (key, np.asarray(parent[leaf], dtype=float))
        return out

    def build(self, cfg, base):
        return build_landing(base, cfg.tuning.controller, LANDING.case)

    def tied(self, cfg, base):
        law = self._law(cfg, base)
        return tuple(
            self.tunables[n].listed and len(getattr(law, self.tunables[n].config_key)) == 1
            for n in cfg.tunables
        )

    def redesign(self, cfg, base):
        channels = tuple(
            dict.fromkeys(
                _CHANNELS[n.rsplit("_", 1)[1]] for n in cfg.tunables if self.tunables[n].reference
            )
        )
        if not channels:
            return None
        return _redesign(self._law(cfg, base), channels)

    def section(self, cfg):
        return f"controllers.{cfg.tuning.controller}"

    def tuned_config(self, base, space, z, name, controller=None, loop=None):
        if controller not in CONTROLLERS:
            raise ConfigError(
                f"tuned {name}: controller = {controller!r}: name the update law the tuned "
                f"numbers belong to, one of {list(CONTROLLERS)}"
            )
        d = base.model_dump(mode="json", exclude_none=True)
        for key, value in space.config_values(z, loop).items():
            parent, leaf = _at(d, key if "." in key else f"controllers.{controller}.{key}")
            parent[leaf] = value
        return parse_landing_config(d, source=f"tuned {name}")

    def portable(self, config):
        d = config.model_dump(mode="json", exclude_none=True)
        d["scenario"]["vehicle"] = project_vehicle(d["scenario"]["vehicle"])
        return d

    def study_section(self, cfg):
        return {"controllers": [cfg.tuning.controller]}


PITCH_TUNING = PitchTuning()
LANDING_TUNING = LandingTuning()
TUNING_KINDS: dict[str, TuningKind] = {k.name: k for k in (PITCH_TUNING, LANDING_TUNING)}
"""Loop kind name -> its :class:`TuningKind`."""


def tuning_kind_of(base) -> TuningKind:
    """The :class:`TuningKind` of a validated base config (a run or a landing config)."""
    return TUNING_KINDS[kind_of_config(base).name]
