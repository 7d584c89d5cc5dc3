# ruff: noqa: F722  (jaxtyping shape strings such as " 12" are not forward annotations)
"""MIMO model-reference adaptive autopilot of the re-entry vehicle, thesis section 4.3-4.4.

The autopilot tracks the guidance commands of angle of attack ``alpha_c`` and bank angle
``phi_c`` and regulates the sideslip ``beta`` to zero, with integrators on the alpha,
bank and beta channels (section 4.4). After a trim the vehicle's rotational dynamics
split into the short period (4.11) and the lateral-directional model (4.23), and the
autopilot is two generic state-feedback MRACs (:class:`StateFeedbackMRAC`, 3.18-3.26)
on those two models:

* **longitudinal**: ``x_lon = (alpha, q, x_Ia)`` with ``x_Ia' = alpha - alpha_c``, input
  ``delta_e``, command ``alpha_c``; regressor ``Phi = (x_lon, alpha_c, 1)``;
* **lateral-directional**: ``x_lat = (phi, beta, p_s, r_s, x_Ip, x_Ib)`` with
  ``x_Ip' = phi - phi_c``, ``x_Ib' = beta``, inputs ``(delta_ail, delta_rud)``, command
  ``phi_c``; regressor ``Phi = (x_lat, phi_c, 1)``.

``p_s, r_s`` are the stability-axis rates (4.14) at the measured alpha. The constant
regressor entry absorbs the trim deflection and any steady moment offset (it is the
``theta^T Phi(x)`` matched uncertainty of (4.24) at its simplest).

**Design on the trimmed linear models.** With the integral-augmented model
``x' = A x + B u + B_c u_c`` of each channel (``A, B`` from :func:`jaxfc.analysis` by
``jax.jacfwd``, ``B_c`` the ``-1`` that feeds the command into the integrator), a gain
``K`` places the eigenvalues of ``A - B K`` at the poles stated per channel (a
second-order pair and a real integral pole: :func:`channel_poles`), and the command also
acts through the proportional path, ``u = -K (x - E u_c) + u_0``. The reference model is
that nominal closed loop (3.19),

    ``A_m = A - B K``,   ``B_m = B K E + B_c``,

so the ideal gains ``Theta* = (-K^T; (K E)^T; u_0)`` match the nominal vehicle exactly
(``A + B Theta_x*^T = A_m``, ``B Theta_c*^T + B_c = B_m``) and are the initial gains. On
the real, nonlinear and perturbed vehicle the update law (quadratic 3.26, rectangular
projection 4.40, barrier 3.58) adapts them; ``B`` is the known input direction (with the
nominal effectiveness, whose sign is what the law needs).

Why two MRACs and not one 9-state MIMO: at a symmetric trim the two models are exactly
decoupled (4.10-4.23), and a joint regressor would add 18 cross-channel gains that the
design sets to zero and adaptation could only make drift.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, PyTree

from ..adaptation._base import AbstractUpdateLaw
from ..components._reference import AbstractReferenceModel
from ._base import Scalar
from ._mrac import StateFeedbackMRAC

LONGITUDINAL_STATES = ("alpha", "q", "int_alpha")
"""States of the longitudinal channel (rad, rad/s, rad s)."""
LATERAL_STATES = ("phi", "beta", "p_s", "r_s", "int_phi", "int_beta")
"""States of the lateral-directional channel (rad, rad, rad/s, rad/s, rad s, rad s)."""


class ReferencePoles(eqx.Module):
    """The pole numbers a channel's reference model was placed at: the second-order pair
    ``(omega, zeta)`` and the real integral pole (:func:`channel_poles`), rad/s."""

    omega: Scalar = eqx.field(converter=jnp.asarray)
    zeta: Scalar = eqx.field(converter=jnp.asarray)
    integral_pole: Scalar = eqx.field(converter=jnp.asarray)

    def polynomial(self) -> Float[Array, " 3"]:
        """``(c2, c1, c0)`` of ``(s^2 + 2 zeta omega s + omega^2)(s + p) = s^3 + c2 s^2 +
        c1 s + c0``."""
        w, z, p = self.omega, self.zeta, self.integral_pole
        return jnp.stack([2.0 * z * w + p, w**2 + 2.0 * z * w * p, w**2 * p])


class LinearReference(AbstractReferenceModel):
    """A reference model given by its matrices, ``x_m' = A_m x_m + b_m u_c`` (3.19).

    Attributes:
        a_m: ``(n, n)`` Hurwitz.
        b_m: ``(n,)`` command input (scalar command).
        poles: ``None``, or the :class:`ReferencePoles` ``A_m`` was placed at (a tuple of
            them for a channel of several pole sets), recorded for a redesign
            (:func:`replace_poles`); not read in flight.
    """

    a_m: Float[Array, "n n"]
    b_m: Float[Array, " n"]
    poles: ReferencePoles | tuple[ReferencePoles, ...] | None = None

    @property
    def size(self) -> int:
        return self.a_m.shape[0]

    def matrices(self, t: Scalar) -> tuple[Float[Array, "n n"], Float[Array, " n"]]:
        return self.a_m, self.b_m


class StateCommandBiasRegressor(eqx.Module):
    """``Phi(x, u_c) = (x, u_c, 1)``: state feedback, command feed-forward and a bias."""

    def __call__(self, x: Float[Array, " n"], u_c: Float[Array, "*c"]) -> Float[Array, " p"]:
        return jnp.concatenate([x, jnp.reshape(u_c, (-1,)), jnp.ones((1,), x.dtype)])


def channel_poles(omega: float, zeta: float, integral_pole: float) -> np.ndarray:
    """The roots of ``(s^2 + 2 zeta omega s + omega^2)(s + p)``, rad/s (0 < zeta < 1)."""
    wd = omega * np.sqrt(1.0 - zeta**2)
    return np.array([complex(-zeta * omega, wd), complex(-zeta * omega, -wd), -integral_pole])


def channel_design(
    a: ArrayLike,
    b: ArrayLike,
    command_state: int,
    integrated: tuple[int, ...],
    poles: ArrayLike,
) -> dict[str, np.ndarray]:
    """Pole placement of one integral-augmented channel (NumPy, before any tracing).

    Args:
        a, b: the channel's linear model ``(k, k)``, ``(k, m)`` (e.g. (4.11) or (4.23)).
        command_state: index of the state the command sets (alpha or phi).
        integrated: indices of the states that get an integrator, the commanded one first
            (its integrator sees ``x - u_c``, the others ``x``).
        poles: ``k + len(integrated)`` desired closed-loop eigenvalues.

    Returns:
        ``a_aug, b_aug, gain K (m, n), a_m, b_m`` and the ideal gains ``theta (n + 2, m)``
        for ``Phi = (x, u_c, 1)`` (bias row 0: add the trim deflection).
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    k, m = b.shape
    n = k + len(integrated)
    a_aug = np.zeros((n, n))
    a_aug[:k, :k] = a
    for row, col in enumerate(integrated):
        a_aug[k + row, col] = 1.0
    b_aug = np.vstack([b, np.zeros((len(integrated), m))])
    b_c = np.zeros(n)
    b_c[k] = -1.0  # x_I' = x - u_c for the commanded state
    from scipy.signal import place_poles  # imported on use: scipy.signal is slow to import

    gain = place_poles(a_aug, b_aug, np.asarray(poles), method="YT").gain_matrix
    e = np.zeros(n)
    e[command_state] = 1.0
    a_m = a_aug - b_aug @ gain
    b_m = b_aug @ gain @ e + b_c
    theta = np.vstack([-gain.T, (gain @ e)[None, :], np.zeros((1, m))])
    return {"a_aug": a_aug, "b_aug": b_aug, "gain": gain, "a_m": a_m, "b_m": b_m, "theta": theta}


def place_single_input(
    a: Float[Array, "n n"], b: Float[Array, " n"], polynomial: Float[Array, " n"]
) -> Float[Array, " n"]:
    """The gain ``k`` with ``det(s I - (A - b k)) = s^n + c_{n-1} s^{n-1} + .. + c_0``,
    ``polynomial = (c_{n-1}, .., c_0)`` (Ackermann's formula, ``k = e_n^T C^-1 phi(A)`` with
    ``C = [b, A b, .., A^{n-1} b]``). A single-input placement is unique, so this is the
    gain :func:`channel_design`'s NumPy placement finds, as a JAX function of the
    polynomial (differentiable in the poles)."""
    n = a.shape[0]
    columns, power = [b], b
    for _ in range(n - 1):
        power = a @ power
        columns.append(power)
    ctrb = jnp.stack(columns, axis=1)
    phi, a_k = jnp.zeros_like(a), jnp.eye(n, dtype=a.dtype)
    for c in polynomial[::-1]:  # c_0 I + c_1 A + ... + c_{n-1} A^{n-1}
        phi = phi + c * a_k
        a_k = a_k @ a
    phi = phi + a_k  # + A^n
    row = jnp.linalg.solve(ctrb.T, jnp.eye(n, dtype=a.dtype)[-1])
    return row @ phi


def _host_placement(a, b, numbers, dtype):
    """YT placement (NumPy, float64) at the poles of ``numbers`` ``(k, 3)`` rows of
    ``(omega, zeta, integral pole)``: what :func:`channel_design` does at build time."""
    poles = np.concatenate([channel_poles(*row) for row in np.asarray(numbers, dtype=float)])
    a64, b64 = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    from scipy.signal import place_poles

    gain = place_poles(a64, b64, poles, method="YT").gain_matrix
    return gain.astype(dtype)


def replace_poles(channel: StateFeedbackMRAC, command_state: int = 0) -> StateFeedbackMRAC:
    """A channel (:func:`channel_design`) re-placed at the poles its reference model
    records (``channel.reference.poles``, after they were changed): the design model ``A =
    A_m + B K`` recovered from the channel's reference and initial gains, the new gain
    ``K``, then ``A_m``, ``B_m`` and the initial gains ``Theta_0 = (-K^T; K E; u_0)`` of
    the new gain (the bias row kept). The update law is left as it is (a law designed
    around ``Theta_0`` or ``A_m`` is the caller's to redo).

    A single-input channel (one :class:`ReferencePoles`) is placed by
    :func:`place_single_input`, a JAX function of the poles (differentiable). A two-input
    channel (a tuple of them, e.g. bank and sideslip) has no unique gain; it is placed as
    the build places it, by ``scipy.signal.place_poles``' YT method, through a host
    callback: a value for derivative-free tuners, with no derivative."""
    ref = channel.reference
    b = channel.input_matrix
    n, m = b.shape
    theta = channel.initial_gains
    k_old = -theta[:n].T
    a = ref.a_m + b @ k_old
    if isinstance(ref.poles, ReferencePoles):
        k = place_single_input(a, b[:, 0], ref.poles.polynomial())[None, :]
    else:
        numbers = jnp.stack([jnp.stack([p.omega, p.zeta, p.integral_pole]) for p in ref.poles])
        k = jax.pure_callback(
            functools.partial(_host_placement, dtype=np.dtype(a.dtype)),
            jax.ShapeDtypeStruct((m, n), a.dtype),
            a,
            b,
            numbers,
            vmap_method="sequential",
        )
    new_ref = LinearReference(
        a - b @ k, ref.b_m + b @ (k[:, command_state] - k_old[:, command_state]), ref.poles
    )
    gains = theta.at[:n].set(-k.T).at[n].set(k[:, command_state])
    return eqx.tree_at(lambda c: (c.reference, c.initial_gains), channel, (new_ref, gains))


class RLVAdaptiveAutopilot(eqx.Module):
    """Longitudinal + lateral-directional MRAC of the re-entry vehicle (section 4.4).

    State: ``{"longitudinal": {reference, gains}, "lateral": {reference, gains},
    "integral": (x_Ia, x_Ip, x_Ib)}``. Inputs: the (held) measured plant state ``x``
    (12,), its air-data angles, and the commands ``(alpha_c, phi_c)`` (rad). Output: the
    demands ``(delta_ail, delta_e, delta_rud)`` (rad) of eq. (4.8).

    **Dynamic-pressure scaling.** Surface moments scale with the dynamic pressure ``qbar``,
    which grows several-fold from the drop to the glide; the feedback and feed-forward
    part of the demands is scaled by ``qbar_0 / qbar`` (``qbar_0`` at the design trim, the
    ratio clipped to ``[1 / max_scale, max_scale]``),
    ``u = (qbar_0 / qbar) (Theta_x^T x + Theta_c u_c) + Theta_b``, a known positive factor
    that keeps the loop's control effectiveness near the design's, so that the update law
    adapts the part of ``Lambda`` that is unknown rather than the part everyone knows. The
    bias ``Theta_b`` (the trim deflection) balances moment *coefficients* and is not scaled.

    Attributes:
        longitudinal: MRAC on ``LONGITUDINAL_STATES``, one input ``delta_e``.
        lateral: MRAC on ``LATERAL_STATES``, inputs ``(delta_ail, delta_rud)``.
        design_dynamic_pressure: ``qbar_0``, Pa.
        max_scale: bound on the scaling factor (``1`` switches the scaling off).
    """

    longitudinal: StateFeedbackMRAC
    lateral: StateFeedbackMRAC
    design_dynamic_pressure: Scalar
    max_scale: Scalar

    @staticmethod
    def channel_states(
        x: Float[Array, " 12"], alpha: Scalar, beta: Scalar, integral: Float[Array, " 3"]
    ) -> tuple[Float[Array, " 3"], Float[Array, " 6"]]:
        """``(x_lon, x_lat)`` from the plant state, its air-data angles and the integrators."""
        p, q, r = x[3], x[4], x[5]
        ca, sa = jnp.cos(alpha), jnp.sin(alpha)
        p_s, r_s = p * ca + r * sa, -p * sa + r * ca  # (4.14)
        x_lon = jnp.stack([alpha, q, integral[0]])
        x_lat = jnp.stack([x[6], beta, p_s, r_s, integral[1], integral[2]])
        return x_lon, x_lat

    def init(self, x_lon: Float[Array, " 3"], x_lat: Float[Array, " 6"]) -> PyTree[Array]:
        """Reference models start on the vehicle's initial state, so ``e(0) = 0``."""
        return {
            "longitudinal": {"reference": x_lon, "gains": self.longitudinal.initial_gains},
            "lateral": {"reference": x_lat, "gains": self.lateral.initial_gains},
            "integral": jnp.zeros(3, x_lon.dtype),
        }

    def demand(
        self, t: Scalar, state, x_lon, x_lat, commands, dynamic_pressure: Scalar
    ) -> Float[Array, " 3"]:
        """``(delta_ail, delta_e, delta_rud)``, rad: ``Theta^T Phi`` of both channels with
        the dynamic-pressure scaling of the non-bias part."""
        ratio = self.design_dynamic_pressure / jnp.maximum(dynamic_pressure, 1.0)
        scale = jnp.clip(ratio, 1.0 / self.max_scale, self.max_scale)

        def channel(mrac, st, x, u_c):
            bias = st["gains"][-1]  # the trim term balances coefficients: not scaled
            return scale * (mrac.command(t, st, x, u_c) - bias) + bias

        (de,) = channel(self.longitudinal, state["longitudinal"], x_lon, commands[0])
        da, dr = channel(self.lateral, state["lateral"], x_lat, commands[1])
        return jnp.stack([da, de, dr])

    def flight_constants(self) -> tuple[Float[Array, "3 3"], Float[Array, "6 6"]]:
        """Both channels' ``P`` of ``A_m^T P + P A_m = -Q`` (the reference models are
        time-invariant): solved once per flight, where the channels would otherwise solve
        them at every vector-field evaluation (the lateral channel's 36x36 Kronecker
        system is a LAPACK call, which keeps XLA from compiling the frame's loop into
        one function)."""
        return (
            self.longitudinal.lyapunov_matrix(jnp.zeros(())),
            self.lateral.lyapunov_matrix(jnp.zeros(())),
        )

    def with_constants(self, constants) -> RLVAdaptiveAutopilot:
        """The autopilot with each channel's ``P`` from :meth:`flight_constants`."""
        if constants is None:
            return self
        p_lon, p_lat = constants
        return dataclasses.replace(
            self,
            longitudinal=dataclasses.replace(self.longitudinal, lyapunov=p_lon),
            lateral=dataclasses.replace(self.lateral, lyapunov=p_lat),
        )

    def derivative(self, t: Scalar, state, x_lon, x_lat, commands) -> PyTree[Array]:
        return {
            "longitudinal": self.longitudinal.derivative(
                t, state["longitudinal"], x_lon, commands[0]
            ),
            "lateral": self.lateral.derivative(t, state["lateral"], x_lat, commands[1]),
            "integral": jnp.stack([x_lon[0] - commands[0], x_lat[0] - commands[1], x_lat[1]]),
        }

    @classmethod
    def design(
        cls,
        short_period: tuple[ArrayLike, ArrayLike],
        lateral_directional: tuple[ArrayLike, ArrayLike],
        trim_elevon: float,
        longitudinal_poles: ArrayLike,
        lateral_poles: ArrayLike,
        make_law: Callable[[str, dict[str, np.ndarray]], AbstractUpdateLaw],
        q_longitudinal: ArrayLike,
        q_lateral: ArrayLike,
        design_dynamic_pressure: float,
        max_scale: float = 1.0,
    ) -> RLVAdaptiveAutopilot:
        """Build both channels from the trimmed models (see the module docstring).

        Args:
            short_period: ``(A, B)`` of (4.11), states ``(alpha, q)``, input ``delta_e``.
            lateral_directional: ``(A, B)`` of (4.23), states ``(phi, beta, p_s, r_s)``,
                inputs ``(delta_ail, delta_rud)``.
            trim_elevon: the trim ``delta_e`` (rad): the initial bias gain.
            longitudinal_poles: 3 eigenvalues; lateral_poles: 6 eigenvalues.
            make_law: ``(channel, design) -> update law``, called with ``"longitudinal"``
                or ``"lateral"`` and that channel's :func:`channel_design` (whose
                ``theta`` holds the initial gains, ``(5, 1)`` and ``(8, 2)``, and ``a_m``
                the reference model), so bounds can be set around the design.
            q_longitudinal, q_lateral: ``Q`` of the Lyapunov equations, ``(3, 3)``, ``(6, 6)``.
            design_dynamic_pressure: ``qbar_0`` of the trim, Pa.
            max_scale: bound of the dynamic-pressure scaling (1: none).
        """
        lon = channel_design(*short_period, 0, (0,), longitudinal_poles)
        lon["theta"][-1, 0] = trim_elevon
        lat = channel_design(*lateral_directional, 0, (0, 1), lateral_poles)
        return cls(
            _channel_mrac(lon, make_law("longitudinal", lon), q_longitudinal),
            _channel_mrac(lat, make_law("lateral", lat), q_lateral),
            jnp.asarray(design_dynamic_pressure, dtype=float),
            jnp.asarray(max_scale, dtype=float),
        )

    def signals(self, state) -> dict[str, Array]:
        """Reference outputs and adapted gains, for time histories."""
        out = {
            "alpha_ref": state["longitudinal"]["reference"][0],
            "phi_ref": state["lateral"]["reference"][0],
            "beta_ref": state["lateral"]["reference"][1],
        }
        for name in ("longitudinal", "lateral"):
            out[f"gains_{name}"] = state[name]["gains"]
        return out


def _channel_mrac(design: dict, law: AbstractUpdateLaw, q_weight) -> StateFeedbackMRAC:
    return StateFeedbackMRAC(
        reference=LinearReference(jnp.asarray(design["a_m"]), jnp.asarray(design["b_m"])),
        law=law,
        regressor=StateCommandBiasRegressor(),
        input_matrix=jnp.asarray(design["b_aug"]),
        q_weight=jnp.asarray(q_weight, dtype=float),
        initial_gains=jnp.asarray(design["theta"]),
    )
