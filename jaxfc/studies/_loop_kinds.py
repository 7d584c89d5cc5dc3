"""The kinds of closed loop a Monte Carlo study can fly, and what a study needs of each.

A study (:mod:`jaxfc.studies`) names a base config; the base config's kind is the
study's loop kind, read from the file's sections: a run config (``[run]``, the launch
vehicle's :class:`~jaxfc.loops.PitchClosedLoop`) is ``"pitch"``; a landing config
(``[scenario]`` and ``[controllers]``, the HL-20's :class:`~jaxfc.loops.LandingLoop`) is
``"landing"``. A :class:`LoopKind` gives the engine (:mod:`jaxfc.studies`), the rerun
(:mod:`jaxfc.studies`) and the report (:mod:`jaxfc.studies`) everything that differs between
the two, so they are one code path:

* the base config: load, re-parse from ``study.json``, its hash (resolved config and the
  vehicle file's contents), its precision and its horizon ``(t_final, dt, solver)``;
* the controllers a study compares, and the closed loop of one of them;
* the dispersable quantities (:data:`jaxfc.studies.REGISTRIES`) and the metrics,
  read from the system's own declaration (``type(loop).metrics``, :mod:`jaxfc.sim`);
* what the report shows: its key metrics (the first ranks the worst cases) and the
  envelope signals.

Units: SI inside; the quantities' and the metrics' report units are degree-based.
"""

from __future__ import annotations

import abc
import hashlib
import json
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import config as C
from ..config._landing import CONTROLLERS, LandingConfig
from ..loops._landing import LandingLoop
from ..loops._pitch import PitchClosedLoop
from ..sim._system import AbstractSystem, Metric
from ._dispersion import REGISTRIES, Quantity


@dataclass(frozen=True)
class Envelope:
    """One signal of the report's percentile envelopes: ``signal(history)`` in rad (or
    SI), plotted in degrees when ``angle``."""

    label: str
    signal: Callable[[dict], np.ndarray]
    angle: bool = True


class LoopKind(abc.ABC):
    """What a study needs of one kind of closed loop (module notes). Subclasses:
    :class:`PitchKind`, :class:`LandingKind`."""

    name: str
    system: type[AbstractSystem]
    key_metrics: tuple[str, ...]
    envelopes: tuple[Envelope, ...]

    @property
    def quantities(self) -> dict[str, Quantity]:
        """The dispersable quantities of this loop."""
        return REGISTRIES[self.name]

    @property
    def metrics(self) -> tuple[Metric, ...]:
        """The metrics the loop declares (``type(loop).metrics``)."""
        return self.system.metrics

    @property
    def units(self) -> dict[str, str]:
        """Metric name -> its report unit, from the loop's declaration."""
        return {m.name: m.report_unit for m in self.metrics}

    @abc.abstractmethod
    def load_base(self, path: Path, overrides: list[str]):
        """The validated base config of file ``path`` with ``section.key=value`` overrides."""

    @abc.abstractmethod
    def parse_base(self, data: dict, source: str):
        """The validated base config of a mapping (``study.json``'s ``"base"``)."""

    @abc.abstractmethod
    def base_dict(self, base) -> dict:
        """The resolved base config as a JSON-able mapping (stored in ``study.json``)."""

    @abc.abstractmethod
    def base_hash(self, base) -> str:
        """SHA-256 (hex, 16 chars) of the resolved base config and its vehicle file's contents."""

    @abc.abstractmethod
    def precision(self, base) -> str:
        """``"float32"`` or ``"float64"``: the precision the loop is built and flown in."""

    @abc.abstractmethod
    def horizon(self, base) -> tuple[float, float, str]:
        """``(t_final (s), dt (s), solver)`` of a flight."""

    @abc.abstractmethod
    def controllers(self, study, base, study_path: Path) -> dict[str, dict]:
        """``{label: controller section}`` the study compares, validated."""

    @abc.abstractmethod
    def runner_config(self, base, section: dict):
        """``(config, controller)`` for :class:`~jaxfc.studies.ChunkRunner`."""

    @abc.abstractmethod
    def build(self, base, controller: dict | None) -> AbstractSystem:
        """The closed loop of ``base`` flown by ``controller`` (a section of
        :meth:`controllers`)."""

    def check_base(self, study, base, source: str) -> None:  # noqa: B027 (no rule by default)
        """Rules a study's dispersions must meet against its base config."""

    @abc.abstractmethod
    def describe(self, base: dict) -> str:
        """One sentence on the base config (from ``study.json``) for the report."""


class PitchKind(LoopKind):
    """The launch vehicle's pitch loop: a run config and a controller set."""

    name = "pitch"
    system = PitchClosedLoop
    key_metrics = ("iae", "peak_deflection", "peak_alpha", "time_on_rate_limit")
    envelopes = (
        Envelope("u_c - theta (deg)", lambda h: h["command"] - h["theta"]),
        Envelope("deflection (deg)", lambda h: h["deflection"]),
        Envelope("alpha (deg)", lambda h: h["alpha"]),
    )

    def load_base(self, path, overrides):
        return C.load_config(path, overrides)

    def parse_base(self, data, source):
        return C.parse_config(data, source)

    def base_dict(self, base):
        return base.to_dict()

    def base_hash(self, base):
        return C.config_hash(base)

    def precision(self, base):
        return base.run.precision

    def horizon(self, base):
        return base.run.t_final_s, base.run.dt_s, base.run.solver

    def controllers(self, study, base, study_path):
        from ._comparisons import load_controllers

        s = study.study
        controllers: dict[str, dict] = {}
        if s.controller_set:
            table = load_controllers(study_path.parent / s.controller_set, keyed=True)
            for key in s.controllers or list(table):
                if key not in table:
                    raise C.ConfigError(
                        f"{study_path.name}: study.controllers: {key!r} not in "
                        f"{s.controller_set} (has {list(table)})"
                    )
                label, section = table[key]
                controllers[label] = section
        else:
            controllers[base.controller.kind] = base.controller.model_dump(
                mode="json", exclude_none=True
            )
        return controllers

    def runner_config(self, base, section):
        from ._comparisons import with_controller

        return with_controller(base, section, save_history=False), None

    def build(self, base, controller):
        from ..config._build import build_closed_loop
        from ._comparisons import with_controller

        cfg = base if controller is None else with_controller(base, controller, save_history=False)
        return build_closed_loop(cfg)

    def check_base(self, study, base, source):
        _check_vehicle_factors(study, base, source)
        margins = study.study.margins
        if margins is not None:
            _check_margin_times(margins.times_s, base, source)
        for name in study.dispersions:
            need = self.quantities[name].needs
            if need in ("slosh", "bending") and base.vehicle.plant != "flexible":
                raise C.ConfigError(
                    f"{source}: dispersions.{name}: needs the flexible plant (vehicle.plant = "
                    f"'flexible'); the base run has {base.vehicle.plant!r}"
                )
            if need == "SyntheticWind" and base.wind.kind != "synthetic":
                raise C.ConfigError(
                    f"{source}: dispersions.{name}: the base run has wind.kind = "
                    f"{base.wind.kind!r}; dispersing a wind quantity needs wind.kind = 'synthetic'"
                )
            if need == "ProfileWind" and base.wind.kind != "profile":
                raise C.ConfigError(
                    f"{source}: dispersions.{name}: the base run has wind.kind = "
                    f"{base.wind.kind!r}; dispersing a wind profile needs wind.kind = 'profile'"
                )
            if need == "TransportDelay" and C.delay_frames(base.actuator, 1.0) is None:
                raise C.ConfigError(
                    f"{source}: dispersions.{name}: the base run has no transport delay; "
                    "dispersing it needs actuator.delay_buffer_s (the longest delay, s)"
                )
            if name == "wind_profile_index":
                _check_profile_index(study.dispersions[name], base, source)
            turbulent = base.wind.kind == "dryden" or (
                base.wind.kind in ("profile", "synthetic") and base.wind.turbulence is not None
            )
            if need == "TurbulentWind" and not turbulent:
                raise C.ConfigError(
                    f"{source}: dispersions.{name}: the base run's wind (wind.kind = "
                    f"{base.wind.kind!r}) has no turbulence; dispersing turbulence needs "
                    "wind.kind = 'dryden' or a profile or synthetic wind with [wind.turbulence]"
                )

    def describe(self, base):
        run = base["run"]
        return (
            f"base run `{run['name']}` ({base['vehicle']['plant']} plant, "
            f"{run['t_final_s']:g} s at {run['dt_s']:g} s, {run.get('precision', 'float32')})"
        )


def _check_vehicle_factors(study, base, source: str) -> None:
    """A vehicle factor dispersed only on the kind of vehicle that has it (a physical
    vehicle's thrust, a coefficient vehicle's mu_alpha, ...)."""
    from ..vehicles._coefficient_vehicle import load_pitch_vehicle
    from ..vehicles._launch_vehicle import PERTURBATIONS, vehicle_kind

    names = [n for n in study.dispersions if n in PERTURBATIONS]
    if not names:
        return
    vehicle = C.load_vehicle_cached(str(base.vehicle.file), load_pitch_vehicle)
    for name in names:
        if not PERTURBATIONS[name].applies_to(vehicle):
            raise C.ConfigError(
                f"{source}: dispersions.{name}: a factor of a {PERTURBATIONS[name].vehicle} "
                f"vehicle; the base run's vehicle {vehicle.name!r} is a "
                f"{vehicle_kind(vehicle)} vehicle"
            )


def _check_margin_times(times, base, source: str) -> None:
    """``study.margins.times_s``: inside the flight, at the ends of autopilot frames."""
    t_final, frame = base.run.t_final_s, 1.0 / base.sensors.sample_rate_hz
    for i, t in enumerate(times):
        where = f"{source}: study.margins.times_s[{i}] = {t:g}"
        if not 0.0 < t <= t_final:
            raise C.ConfigError(
                f"{where}: must be inside the flight, 0 < t <= run.t_final_s = {t_final:g} s"
            )
        frames = t / frame
        if abs(frames - round(frames)) > 1e-9 * max(frames, 1.0):
            raise C.ConfigError(
                f"{where}: must be a whole number of autopilot frames of {frame:g} s "
                "(1/sensors.sample_rate_hz)"
            )


def _check_profile_index(dist, base, source: str) -> None:
    """``wind_profile_index`` draws whole indices of the base run's profile file."""
    from ..components._wind_profiles import load_wind_profiles

    try:
        count = len(load_wind_profiles(base.wind.file).profiles)
    except ValueError as err:
        raise C.ConfigError(f"{source}: wind.file of the base run: {err}") from None
    values = getattr(dist, "values", None)
    if dist.dist != "choice" or any(v != int(v) or not 0 <= v < count for v in values):
        raise C.ConfigError(
            f"{source}: dispersions.wind_profile_index ({dist.dist} "
            f"{values if values is not None else ''}): must be a choice of whole profile "
            f"indices 0 .. {count - 1} (the base run's wind file has {count} profiles)"
        )


class LandingKind(LoopKind):
    """The HL-20's approach and landing under MIMO MRAC: a landing config, whose update
    laws (:data:`jaxfc.config.CONTROLLERS`) the study names in ``study.controllers``.

    A controller section is ``{"kind": law, **controllers.<law>}`` of the base config
    (so the study hash covers the laws' settings). The loop is built on the base config's
    ``nominal`` case with its gusts; a study's dispersed factors multiply on top of it.
    The landing loop flies in float32 with Heun's method at ``scenario.dt_s``.
    """

    name = "landing"
    system = LandingLoop
    key_metrics = (
        "tracking_iae",
        "peak_surface_deflection",
        "peak_alpha_error",
        "peak_surface_rate",
    )
    envelopes = (
        Envelope("alpha_c - alpha (deg)", lambda h: h["alpha_command"] - h["alpha"]),
        Envelope("phi_c - phi (deg)", lambda h: h["phi_command"] - h["phi"]),
        Envelope("beta (deg)", lambda h: h["beta"]),
    )
    solver = "heun"
    case = "nominal"

    @property
    def factors(self) -> set[str]:
        """The quantities applied as a factor ``1 + value``: the aerodynamic factors, mass
        and inertia."""
        return {n for n in self.quantities if n[0] == "C"} | {"mass", "inertia"}

    def load_base(self, path, overrides):
        from ..config._landing import load_landing_config

        return load_landing_config(path, overrides)

    def parse_base(self, data, source):
        from ..config._landing import parse_landing_config

        return parse_landing_config(data, source)

    def base_dict(self, base):
        return base.model_dump(mode="json", exclude_none=True)

    def base_hash(self, base):
        d = self.base_dict(base)
        # A study flies update laws only (study.controllers), never the frozen-gain twins.
        d.pop("twins", None)
        vehicle = Path(base.scenario.vehicle)
        d["scenario"] = {**d["scenario"], "vehicle": vehicle.name}
        h = hashlib.sha256(json.dumps(d, sort_keys=True).encode())
        h.update(vehicle.read_bytes() if vehicle.is_file() else b"")
        return h.hexdigest()[:16]

    def precision(self, base):
        return "float32"

    def horizon(self, base):
        return base.scenario.t_final_s, base.scenario.dt_s, self.solver

    def controllers(self, study, base, study_path):
        s = study.study
        if s.controller_set:
            raise C.ConfigError(
                f"{study_path.name}: study.controller_set = {s.controller_set!r}: a landing "
                "study compares the update laws of its base config; name them in "
                f"study.controllers (of {list(CONTROLLERS)})"
            )
        out: dict[str, dict] = {}
        for law in s.controllers or list(CONTROLLERS):
            if law not in CONTROLLERS:
                raise C.ConfigError(
                    f"{study_path.name}: study.controllers: {law!r} is not an update law of "
                    f"the landing loop; use some of {list(CONTROLLERS)}"
                )
            section = getattr(base.controllers, law).model_dump(mode="json", exclude_none=True)
            out[law] = {"kind": law, **section}
        return out

    def runner_config(self, base, section):
        return base, section

    def build(self, base, controller):
        from ..config._landing import build_landing

        if controller is None:
            raise C.ConfigError("a landing study's loop needs its update law (controller)")
        return build_landing(base, controller["kind"], self.case)

    def check_base(self, study, base, source):
        from ._study_config import support

        # The actuator's bandwidth sets the integration step's stability rule.
        d = study.dispersions.get("actuator_frequency")
        if d is not None:
            high = support(d)[1]
            omega_dt = high * base.scenario.dt_s
            if not omega_dt <= C.MAX_ACTUATOR_OMEGA_DT:
                raise C.ConfigError(
                    f"{source}: dispersions.actuator_frequency: reaches {high:g} rad/s, "
                    f"omega dt = {omega_dt:.3g} with scenario.dt_s = {base.scenario.dt_s:g}; "
                    f"the rule is omega dt <= {C.MAX_ACTUATOR_OMEGA_DT} over the whole "
                    "distribution (bound it, e.g. uniform or truncnormal)"
                )
        for name in ("actuator_damping", "actuator_rate_limit", "gust_duration"):
            d = study.dispersions.get(name)
            if d is not None and not support(d)[0] > 0:
                raise C.ConfigError(
                    f"{source}: dispersions.{name}: reaches {support(d)[0]:g}; "
                    f"{self.quantities[name].description} must stay > 0 over the whole "
                    "distribution"
                )
        for name, d in study.dispersions.items():
            if name in self.factors:
                low = support(d)[0]
                if not low > -1:
                    raise C.ConfigError(
                        f"{source}: dispersions.{name}: reaches {low:g}; a factor 1 + value "
                        "must stay > 0, so the value must stay > -1 over the whole distribution"
                    )

    def describe(self, base):
        s = base["scenario"]
        return (
            f"base landing config (vehicle `{Path(s['vehicle']).name}`, case `{self.case}` with "
            f"its gusts, {s['t_final_s']:g} s at {s['dt_s']:g} s, float32)"
        )


PITCH = PitchKind()
LANDING = LandingKind()
KINDS: dict[str, LoopKind] = {k.name: k for k in (PITCH, LANDING)}
"""Loop kind name -> its :class:`LoopKind`."""

LANDING_UNITS = LANDING.units
"""Landing metric name -> its unit in reports and configs (the landing loop's
declaration, :data:`jaxfc.loops.LANDING_METRICS`): the names a landing study's
``[requirements.NAME]`` may take."""


def kind_of_base(path: Path) -> LoopKind:
    """The loop kind of a base config file: ``landing`` when it has a ``[scenario]`` table
    and no ``[run]`` table (a landing config), ``pitch`` otherwise (a run config, whose
    loader reports a missing or malformed file)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError):
        return PITCH
    return LANDING if "scenario" in data and "run" not in data else PITCH


def kind_of_config(cfg) -> LoopKind:
    """The loop kind of a validated base config (by its type)."""
    return LANDING if isinstance(cfg, LandingConfig) else PITCH
