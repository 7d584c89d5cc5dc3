"""What can be tuned: named numbers of a built closed loop and their reparameterisation.

A tunable is a named place of the closed loop (:data:`jaxfc.loops.PLACES`, the registry
the dispersions act on too) with the config key it is written back to. A
:class:`ParameterSpace` selects some of them; the optimiser works on unconstrained
numbers ``z`` (one array per name, the leaf's shape), mapped into the allowed interval
``(lower, upper)`` of each tunable by

* ``x = exp(z)`` without bounds (positivity),
* ``x = lower + exp(z)`` with only a lower bound,
* ``x = upper * sigmoid(z)`` with only an upper bound,
* ``x = exp(log lower + (log upper - log lower) * sigmoid(z))`` with both,

so every tunable stays positive and inside its bounds at every step, and the map is
smooth. Every other leaf of the loop is frozen: the objective takes the loop as an
argument and is differentiated in ``z`` only.

A scheduled reference model (``omega_m(t)`` at knots, thesis section 3.5) has one value
per knot; the tunable is then the whole knot vector. Changing a reference-model number
re-matches the MRAC's initial gains to the new model with the vehicle coefficients the
design used (eq. 2.16, A.40), so the tuned controller starts where the design rule
``jaxfc.config`` applies to the tuned config would start it: tuned config and tuned loop
are the same closed loop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..components._reference import IntegralReference
from ..controllers._mrac import MRAC, matching_gains, projection_law, projection_loads
from ..loops._places import LANDING_PLACES, PITCH_PLACES, Place

_DEG = float(np.pi / 180.0)


@dataclass(frozen=True)
class Tunable:
    """A place of the closed loop that can be tuned, and how it is written back to a config.

    Attributes:
        place: the number (:class:`jaxfc.loops.Place`; SI units in the loop).
        config_key: the key in the run config's ``[controller]`` section (or a landing
            config's ``[controllers.<law>]``).
        scale: SI value = ``scale`` x config value (e.g. degrees to radians).
        description: what it is, with its config unit.
        reference: a reference-model number (re-matches the initial gains when set).
        listed: the config value is always a list (one per gain); otherwise a number,
            or a list when the leaf holds several values (a schedule's knots).
        differentiable: the objective has a derivative in it (``False``: only the
            derivative-free tuners may tune it).
    """

    place: Place
    config_key: str
    scale: float = 1.0
    description: str = ""
    reference: bool = False
    listed: bool = False
    differentiable: bool = True

    @property
    def get(self) -> Callable:
        """``loop -> the tunable's array leaf``."""
        return self.place.get


_P = PITCH_PLACES

TUNABLES: dict[str, Tunable] = {
    "omega": Tunable(
        _P["reference_omega"],
        "omega_rad_s",
        description="reference-model bandwidth omega_m (rad/s; per knot if scheduled)",
        reference=True,
    ),
    "zeta": Tunable(
        _P["reference_zeta"],
        "zeta",
        description="reference-model damping zeta_m (per knot if scheduled)",
        reference=True,
    ),
    "integral_pole": Tunable(
        _P["reference_integral_pole"],
        "integral_pole_rad_s",
        description="integral reference pole (rad/s; per knot if scheduled)",
        reference=True,
    ),
    "gamma": Tunable(
        _P["gamma"],
        "gamma",
        description="adaptation rates Gamma, one per adapted gain (SI)",
        listed=True,
    ),
    "theta_max": Tunable(
        _P["theta_max"],
        "theta_max",
        description="projection bound on |Theta| (gain units, SI)",
    ),
    "dead_zone_radius": Tunable(
        _P["dead_zone_radius"],
        "dead_zone_radius_deg",
        scale=_DEG,
        description="dead-zone width e_0 on |e| (deg)",
    ),
    "barrier_f_max": Tunable(
        _P["barrier_f_max"],
        "barrier_f_max",
        description="barrier-Lyapunov constraint-set size f_max",
    ),
}
"""The pitch loop's tunables, each a place of :data:`jaxfc.loops.PITCH_PLACES`."""


LANDING_TUNABLES: dict[str, Tunable] = {
    **{
        f"gamma_{channel}": Tunable(
            LANDING_PLACES[f"gamma_{channel}"],
            f"gamma_{channel}",
            description=f"{channel} adaptation rates Gamma (SI, radians): one shared by every "
            f"gain of the channel, or one per regressor entry ({size}), as the base config "
            "gives them",
            listed=True,
        )
        for channel, size in (("longitudinal", 5), ("lateral", 8))
    },
    **{
        f"{q}_{ch}": Tunable(
            LANDING_PLACES[f"reference_{ch}_{q}"],
            f"reference.{ch}.{key}",
            description=f"{ch} channel's reference-model {what}",
            reference=True,
            differentiable=ch == "alpha",
        )
        for ch in ("alpha", "bank", "beta")
        for q, key, what in (
            ("omega", "omega_rad_s", "bandwidth (rad/s)"),
            ("zeta", "zeta", "damping (< 1)"),
            ("integral_pole", "integral_pole_rad_s", "integral pole (rad/s)"),
        )
    },
}
"""The landing loop's tunables (:class:`~jaxfc.loops.LandingLoop`, places of
:data:`jaxfc.loops.LANDING_PLACES`): the adaptation rates of its two channels, written
back to ``controllers.<law>`` of the landing config, and the reference poles of the
alpha, bank and sideslip channels, written back to ``reference.<channel>`` (a dotted
``config_key`` is a path from the config's top). Changing a pole re-places its channel
(:func:`jaxfc.controllers.replace_poles`) and redesigns the update law around it. The
alpha channel has one input, so its placement is Ackermann's formula in JAX and
differentiable; the lateral channel's two-input placement has no unique gain and is the
build's own NumPy YT placement through a host callback, so the bank and sideslip poles
are for the derivative-free tuners only (``differentiable=False``)."""

TUNABLE_TABLES: dict[str, dict[str, Tunable]] = {"pitch": TUNABLES, "landing": LANDING_TUNABLES}
"""Loop kind (:data:`jaxfc.studies.KINDS`) -> its tunables."""


@dataclass(frozen=True)
class Bounds:
    """Open interval ``(lower, upper)`` of a tunable in SI units (``None``: unbounded)."""

    lower: float | None = None
    upper: float | None = None

    def forward(self, x):
        """Unconstrained ``z`` of a value ``x`` strictly inside the bounds."""
        lo, hi = self.lower, self.upper
        if lo is None and hi is None:
            return jnp.log(x)
        if hi is None:
            return jnp.log(x - lo)
        if lo is None:
            return jax.scipy.special.logit(x / hi)
        return jax.scipy.special.logit((jnp.log(x) - np.log(lo)) / (np.log(hi) - np.log(lo)))

    def inverse(self, z):
        """The value ``x`` of an unconstrained ``z`` (module docstring)."""
        lo, hi = self.lower, self.upper
        if lo is None and hi is None:
            return jnp.exp(z)
        if hi is None:
            return lo + jnp.exp(z)
        if lo is None:
            return hi * jax.nn.sigmoid(z)
        return jnp.exp(np.log(lo) + (np.log(hi) - np.log(lo)) * jax.nn.sigmoid(z))


class ParameterSpace(eqx.Module):
    """The selected tunables of one closed loop and their reparameterisation.

    A *tied* tunable is one number shared by every entry of its leaf (a landing
    channel's rates given as one value): its value has shape ``(1,)`` and
    :meth:`apply` broadcasts it over the leaf.

    Attributes:
        names: keys of the loop kind's tunables (:data:`TUNABLE_TABLES`), static.
        bounds: one :class:`Bounds` per name (SI), static.
        design_time: the MRAC design time (s) at which initial gains are matched.
        kind: static, the loop kind whose tunables ``names`` are (``"pitch"``: :data:`TUNABLES`).
        tied: static, per name whether it is tied (``()``: none).
        redesign: static, ``(old loop, loop with new reference numbers) -> loop``, the
            loop kind's redesign after a reference-model tunable changed (``None``: the
            pitch loop's :func:`rematch_initial_gains`).
    """

    names: tuple[str, ...] = eqx.field(static=True)
    bounds: tuple[Bounds, ...] = eqx.field(static=True)
    design_time: float = eqx.field(static=True, default=0.0)
    kind: str = eqx.field(static=True, default="pitch")
    tied: tuple[bool, ...] = eqx.field(static=True, default=())
    redesign: Callable | None = eqx.field(static=True, default=None)
    floor_load: float | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        if self.kind not in TUNABLE_TABLES:
            raise ValueError(f"loop kind {self.kind!r} unknown; kinds: {sorted(TUNABLE_TABLES)}")
        table = TUNABLE_TABLES[self.kind]
        unknown = [n for n in self.names if n not in table]
        if unknown:
            raise ValueError(
                f"tunable {unknown[0]!r} unknown for the {self.kind} loop; tunables: "
                f"{sorted(table)}"
            )
        if len(self.bounds) != len(self.names):
            raise ValueError("ParameterSpace: one Bounds per tunable name")
        if self.tied and len(self.tied) != len(self.names):
            raise ValueError("ParameterSpace: tied needs one flag per tunable name")
        if self.floor_load is not None:
            if "theta_max" not in self.names or self.kind != "pitch":
                raise ValueError(
                    "ParameterSpace: floor_load floors the pitch loop's theta_max; it is "
                    "not among the tunables"
                )
            if not 0.0 < self.floor_load < 1.0:
                raise ValueError(
                    f"ParameterSpace: floor_load = {self.floor_load}: must lie in (0, 1), "
                    "the matched gains inside the projection's inner set"
                )

    @property
    def table(self) -> dict[str, Tunable]:
        """The loop kind's tunables (:data:`TUNABLE_TABLES`)."""
        return TUNABLE_TABLES[self.kind]

    def _is_tied(self, i: int) -> bool:
        return bool(self.tied) and self.tied[i]

    def get(self, loop, name: str):
        """The SI value of tunable ``name`` in ``loop`` (a tied one: its first entry, ``(1,)``)."""
        leaf = self.table[name].get(loop)
        return leaf[:1] if self._is_tied(self.names.index(name)) else leaf

    @classmethod
    def unbounded(cls, names, design_time: float = 0.0) -> ParameterSpace:
        return cls(tuple(names), tuple(Bounds() for _ in names), design_time)

    def values(self, loop) -> dict:
        """The tunables' current SI values in ``loop``."""
        return {n: self.get(loop, n) for n in self.names}

    def initial(self, loop) -> dict:
        """The unconstrained ``z`` of ``loop``'s current values."""
        return {
            n: b.forward(self.get(loop, n)) for n, b in zip(self.names, self.bounds, strict=True)
        }

    def size(self, loop) -> int:
        """The number of scalar tunables (the length of the flattened ``z``) of ``loop``."""
        return int(sum(jnp.size(v) for v in self.initial(loop).values()))

    def from_values(self, values: dict) -> dict:
        """Unconstrained ``z`` of SI ``values`` (each strictly inside its bounds)."""
        return {
            n: b.forward(jnp.asarray(values[n], dtype=float))
            for n, b in zip(self.names, self.bounds, strict=True)
        }

    def to_values(self, z: dict) -> dict:
        """SI values of unconstrained ``z``."""
        return {n: b.inverse(z[n]) for n, b in zip(self.names, self.bounds, strict=True)}

    def apply(self, loop, z: dict):
        """``loop`` with the tunables set from unconstrained ``z`` (gains re-matched)."""
        values, table = self.to_values(z), self.table
        old = loop
        leaves = [table[n].get(loop) for n in self.names]
        loop = eqx.tree_at(
            lambda lp: [table[n].get(lp) for n in self.names],
            loop,
            [
                jnp.broadcast_to(jnp.asarray(values[n], dtype=leaf.dtype), leaf.shape)
                if self._is_tied(i)
                else jnp.asarray(values[n], dtype=leaf.dtype)
                for i, (n, leaf) in enumerate(zip(self.names, leaves, strict=True))
            ],
        )
        if any(table[n].reference for n in self.names):
            if self.redesign is not None:
                loop = self.redesign(old, loop)
            else:
                loop = rematch_initial_gains(old, loop, self.design_time)
        if self.floor_load is not None:
            upper = self.bounds[self.names.index("theta_max")].upper
            loop = floor_projection_bound(loop, self.floor_load, upper)
        return loop

    def config_values(self, z: dict, loop=None) -> dict:
        """``{config_key: value}`` in config units of ``z`` (see :attr:`Tunable.listed`):
        the numbers the loop ``apply(loop, z)`` flies. With :attr:`floor_load` the
        projection bound depends on the other tunables (:func:`floor_projection_bound`),
        so the base ``loop`` is needed and the bound is read back from the applied loop."""
        values = self.to_values(z)
        if self.floor_load is not None:
            if loop is None:
                raise ValueError(
                    "ParameterSpace.config_values: theta_max is floored at the matched "
                    "gains' need (floor_load); pass the base loop"
                )
            values["theta_max"] = self.get(self.apply(loop, z), "theta_max")
        out = {}
        for name, value in values.items():
            t = self.table[name]
            v = np.asarray(value, dtype=float) / t.scale
            out[t.config_key] = v.tolist() if t.listed or v.size > 1 else float(v.reshape(()))
        return out


def _design_coefficients(controller: MRAC, t: float):
    """``(mu_alpha, mu_c)`` the matched initial gains were designed with, read back from
    the gains and the reference model (inverting eq. 2.16 / A.40)."""
    g = controller.initial_gains[:, 0]
    ref = controller.reference
    if isinstance(ref, IntegralReference):
        a1, a2, _ = ref.coefficients(t)
        mu_c = a2 / g[1]
        return a1 - g[0] * mu_c, mu_c
    w, _ = ref.parameters(t)
    mu_c = w**2 / g[2]
    return g[0] * mu_c - w**2, mu_c


def rematch_initial_gains(old_loop, new_loop, design_time: float):
    """``new_loop`` with the MRAC's initial gains matched to its (tuned) reference model
    on the vehicle coefficients ``old_loop``'s gains were matched on."""
    if not isinstance(old_loop.controller, MRAC):
        raise ValueError("reference-model tunables need an adaptive (MRAC) controller")
    mu_a, mu_c = _design_coefficients(old_loop.controller, design_time)
    gains = matching_gains(mu_a, mu_c, new_loop.controller.reference, design_time)
    return eqx.tree_at(lambda lp: lp.controller.initial_gains, new_loop, gains)


FLOOR_WIDTH = 0.01
"""Width of :func:`floor_projection_bound`'s smooth floor, a fraction of the floor."""


def floor_projection_bound(loop, load: float, upper: float | None = None):
    """``loop`` with its projection bound floored smoothly at the matched gains' need.

    The floor is ``f = |Theta_0| sqrt(1 + eps) / load`` per gain column (the largest
    column's for one shared bound), capped at ``upper``. The bound becomes
    ``f + w softplus((theta_max - f) / w)`` with ``w =`` :data:`FLOOR_WIDTH` ``f``, so
    ``theta_max`` far above the floor is kept (to ``w exp(-(theta_max - f) / w)``) and
    the initial gains' :func:`projection_load` never exceeds ``load`` (up to the cap).
    Tuning a bandwidth raises the matched gains; with the floor the bound follows them,
    where :class:`~jaxfc.tuning.TuningProblem`'s load penalty is a wall the line searches
    of a gradient method stall at. Smooth in every tunable; traceable."""
    law = projection_law(loop.controller)
    if law is None:
        raise ValueError("floor_projection_bound: the controller has no ellipsoidal projection")
    theta = law.theta_max
    # The bound at which each column's load (projection_loads) would be ``load``.
    need = projection_loads(loop.controller) * theta / load
    if need.size == theta.size:
        need = need.reshape(theta.shape)
    else:  # one bound shared by the columns
        need = jnp.full_like(theta, need.max())
    if upper is not None:
        need = jnp.minimum(need, upper)
    width = FLOOR_WIDTH * need
    floored = need + width * jax.nn.softplus((theta - need) / width)
    if upper is not None:
        floored = jnp.minimum(floored, upper)
    return eqx.tree_at(TUNABLES["theta_max"].get, loop, floored.astype(theta.dtype))


def projection_load(loop):
    """``max_j |Theta_0,j| sqrt(1 + eps) / theta_max_j`` of an MRAC whose update law
    projects onto an ellipsoid: the initial (matched) gains' share of the projection's
    inner set, which must stay below 1 (Lemma 3.2; ``jaxfc.config`` refuses a config
    beyond it). Re-matching the gains to a tuned reference model, or tuning the bound,
    can push it over. ``None`` if the loop's controller has no such projection (or the
    loop has no single ``controller``, as the landing loop)."""
    if not isinstance(getattr(loop, "controller", None), MRAC):
        return None
    loads = projection_loads(loop.controller)
    return None if loads is None else jnp.max(loads)


def get_parameters(loop, names) -> dict:
    """The unconstrained (log) values ``z`` of the named tunables of ``loop``."""
    return ParameterSpace.unbounded(names).initial(loop)


def set_parameters(loop, z: dict):
    """``loop`` with the named tunables set from unconstrained (log) values ``z``."""
    return ParameterSpace.unbounded(tuple(z)).apply(loop, z)
