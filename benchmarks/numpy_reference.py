"""The alternatives a user would otherwise write, for the benchmarks: the same
launch-vehicle closed loop (rigid plant with drift, :class:`Model`, or the flexible plant
with LOX slosh and the first bending mode sensed through the mode slopes,
:class:`FlexibleModel`; second-order limited actuator, sampled-and-held noisy sensors,
zero-lag adaptive PID with the quadratic law, synthetic wind) as (a) a hand-batched NumPy
fixed-step Heun integrator and (b) a per-case SciPy ``solve_ivp`` loop, one call per
autopilot frame. Numbers are read from a built jaxfc closed loop, so all fly the same
vehicle; :func:`numpy_batched` reproduces jaxfc's IAE to float32 round-off (checked by the
benchmark).
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from jaxfc.sim import solve_lyapunov
from jaxfc.vehicles import BENDING_COLUMNS, MACH_COLUMNS, SLOSH_COLUMNS, TIME_COLUMNS


class Model:
    """Plain-NumPy copy of one jaxfc :class:`~jaxfc.loops.PitchClosedLoop`."""

    def __init__(self, loop):
        v = loop.plant.vehicle
        g = lambda s: (np.asarray(s.knots, float), np.asarray(s.values, float))  # noqa: E731
        self.tab = {n: g(v.table(n)) for n in TIME_COLUMNS + MACH_COLUMNS}
        self.rho = g(v.atmosphere.log_density)
        self.sound = g(v.atmosphere.speed_of_sound)
        self.area, self.x_gimbal = float(v.reference_area), float(v.gimbal_station)
        a = loop.actuator
        self.wa, self.za, self.lim, self.rlim, self.alim = (
            float(x)
            for x in (
                a.natural_frequency,
                a.damping,
                a.position_limit,
                a.rate_limit,
                a.acceleration_limit,
            )
        )
        c = loop.controller
        self.a_m, self.b_m = (np.asarray(x, float) for x in c.reference.matrices(0.0))
        self.pb = np.asarray(
            solve_lyapunov(c.reference.matrices(0.0)[0], c.q_weight) @ c.input_direction(), float
        )[:, 0]
        self.gamma = np.asarray(c.law.gamma, float)
        self.k0 = np.asarray(c.initial_gains, float)[:, 0]
        self.cmd = (
            np.asarray(loop.command.table.knots, float),
            np.asarray(loop.command.table.values, float),
        )
        w = loop.wind
        self.wind = (
            None
            if not hasattr(w, "gust_start")
            else tuple(
                np.asarray(x, float)
                for x in (
                    w.shear_start,
                    w.shear_end,
                    w.shear_delta,
                    w.gust_start,
                    w.gust_duration,
                    w.gust_amplitude,
                )
            )
        )
        self.sig = (float(loop.sensors.attitude_noise_std), float(loop.sensors.rate_noise_std))
        self.iae_index = 13
        self.period = loop.sample_period

    def _i(self, name, x):
        k, v = self.tab[name]
        return np.interp(x, k, v)

    def coefficients(self, t, thrust_factor):
        vel, h = self._i("velocity", t), self._i("altitude", t)
        mach = vel / np.interp(h, *self.sound)
        q = 0.5 * np.exp(np.interp(h, *self.rho)) * vel**2
        tc = thrust_factor * self._i("gimballed_thrust", t)
        tt = tc + thrust_factor * self._i("fixed_thrust", t)
        m, inertia, xcg = self._i("mass", t), self._i("pitch_inertia", t), self._i("cg_station", t)
        lift = q * self.area * self._i("normal_force_slope", mach)
        drag = q * self.area * self._i("axial_force_coefficient", mach)
        return (
            lift * (xcg - self._i("cp_station", mach)) / inertia,
            tc * (self.x_gimbal - xcg) / inertia,
            (tt - drag) / m,
            lift / m,
            tc / m,
            vel,
        )

    def wind_speed(self, t):
        if self.wind is None:
            return 0.0
        s0, s1, ds, g0, gd, ga = self.wind
        shear = np.sum(ds * np.clip((t - s0) / (s1 - s0), 0, 1))
        return shear + 0.5 * ga * (1 - np.cos(2 * np.pi * np.clip((t - g0) / gd, 0, 1)))

    def autopilot(self, meas, xm, xi, u_c):
        """Regressor ``[theta_m, rate_m, x_I, u_c]`` and tracking error of the adaptive PID."""
        xa = np.stack([meas[:, 0], meas[:, 1], xi], axis=1)
        return np.concatenate([xa, np.full((len(xa), 1), u_c)], axis=1), xa - xm

    def actuator(self, d, v, dc):
        """Deflection, rate and acceleration of the limited second-order actuator."""
        target = np.clip(dc, -self.lim, self.lim)
        acc = np.clip(self.wa**2 * (target - d) - 2 * self.za * self.wa * v, -self.alim, self.alim)
        acc = np.where(((v >= self.rlim) & (acc > 0)) | ((v <= -self.rlim) & (acc < 0)), 0.0, acc)
        rate = np.clip(v, -self.rlim, self.rlim)
        rate = np.where(((d >= self.lim) & (rate > 0)) | ((d <= -self.lim) & (rate < 0)), 0.0, rate)
        return np.clip(d, -self.lim, self.lim), rate, acc

    def field(self, t, y, meas, thrust_factor):
        """Batched derivative. ``y`` (N, 14): theta, q, zdot, d, v, xm(3), K(4), x_I, iae."""
        mu_a, mu_c, tda, la, ca, vel = self.coefficients(t, thrust_factor)
        u_c = np.interp(t, *self.cmd)
        aw = -self.wind_speed(t) / vel
        th, q, zd, d, v = (y[:, i] for i in range(5))
        xm, k, xi = y[:, 5:8], y[:, 8:12], y[:, 12]
        alpha = th + zd / vel + aw
        phi, e = self.autopilot(meas, xm, xi, u_c)
        delta, rate, acc = self.actuator(d, v, np.sum(k * phi, axis=1))
        out = np.empty_like(y)
        out[:, 0] = q
        out[:, 1] = mu_a * alpha + mu_c * delta
        out[:, 2] = -tda * th - la * alpha + ca * delta
        out[:, 3], out[:, 4] = rate, acc
        out[:, 5:8] = xm @ self.a_m.T + self.b_m * u_c
        out[:, 8:12] = -self.gamma * phi * (e @ self.pb)[:, None]
        out[:, 12] = meas[:, 0] - u_c
        out[:, 13] = np.abs(u_c - th)
        return out

    def init(self, n):
        y = np.zeros((n, 14))
        y[:, 8:12] = self.k0
        return y

    def sensed(self, t, y):
        """Attitude and rate at the sensors, ``(N, 2)``."""
        return y[:, 0:2]


class FlexibleModel(Model):
    """Plain-NumPy copy of a jaxfc closed loop on the flexible plant (eq. 3.16-3.17).

    State ``(N, 20)``: theta, theta_dot, tau, tau_dot, q, q_dot, delta, delta_dot, x_m (3),
    K (4), x_I, iae, and the slope-blending sensor filter's three states (zero and unused
    without a filter).
    """

    def __init__(self, loop):
        super().__init__(loop)
        v = loop.plant.vehicle
        g = lambda s: (np.asarray(s.knots, float), np.asarray(s.values, float))  # noqa: E731
        self.slosh = {n.split(".")[1]: g(v.table(n)) for n in SLOSH_COLUMNS}
        self.bend = {n.split(".")[1]: g(v.table(n)) for n in BENDING_COLUMNS}
        self.iae_index = 16
        f = loop.sensor_filter
        self.filter = None if f is None else (g(f.blend), float(f.rate_lag), float(f.crossover))

    def seen(self, t, y, meas):
        """What the autopilot sees (``(N, 2)``) and the filter states' derivative."""
        if self.filter is None:
            return meas, np.zeros((len(y), 3))
        blend, tau, eps = self.filter
        a = np.interp(t, *blend)
        x1, x2, x3 = y[:, 17], y[:, 18], y[:, 19]
        y1, y2 = meas[:, 0], meas[:, 1]
        seen = np.stack([a * y1 + (1 - a) * x3, a * (y1 - x1) / tau + (1 - a) * x2], axis=1)
        return seen, np.stack([(y1 - x1) / tau, (y2 - x2) / tau, y2 + eps * (y1 - x3)], axis=1)

    def flexible(self, t, thrust_factor):
        mu_a, mu_c, a_x, _, _, vel = self.coefficients(t, thrust_factor)
        vel, h = self._i("velocity", t), self._i("altitude", t)
        mach = vel / np.interp(h, *self.sound)
        q = 0.5 * np.exp(np.interp(h, *self.rho)) * vel**2
        s = {n: np.interp(t, *kv) for n, kv in self.slosh.items()}
        b = {n: np.interp(t, *kv) for n, kv in self.bend.items()}
        tc = thrust_factor * self._i("gimballed_thrust", t)
        m, inertia, xcg = self._i("mass", t), self._i("pitch_inertia", t), self._i("cg_station", t)
        arm = xcg - s["hinge_station"]
        bend_moment = (
            tc * ((self.x_gimbal - xcg) * b["slope_at_gimbal"] + b["shape_at_gimbal"]) / inertia
        )
        return dict(
            mu_a=mu_a,
            mu_c=mu_c,
            a_x=a_x,
            vel=vel,
            tc=tc,
            lift_slope=q * self.area * self._i("normal_force_slope", mach),
            m0=m - s["mass"],
            m_p=s["mass"],
            length=s["length"],
            arm=arm,
            w_p=np.sqrt(np.maximum(a_x, 0.0) / s["length"]),
            z_p=s["damping"],
            mu_p=s["mass"] * arm * a_x / inertia,
            bend_moment=bend_moment,
            stiffness=tc * b["slope_at_gimbal"] * b["shape_at_gimbal"] / b["generalised_mass"],
            w_b=b["frequency"],
            z_b=b["damping"],
            gm=b["generalised_mass"],
            phi_g=b["shape_at_gimbal"],
            sig_g=b["slope_at_gimbal"],
            sig_a=b["slope_at_attitude_sensor"],
            sig_r=b["slope_at_rate_sensor"],
        )

    def field(self, t, y, meas, thrust_factor):
        c = self.flexible(t, thrust_factor)
        u_c = np.interp(t, *self.cmd)
        aw = -self.wind_speed(t) / c["vel"]
        th, rate, tau, tau_d, q, q_d, d, v = (y[:, i] for i in range(8))
        xm, k, xi = y[:, 8:11], y[:, 11:15], y[:, 15]
        meas, filter_dot = self.seen(t, y, meas)
        alpha = th + aw
        phi, e = self.autopilot(meas, xm, xi, u_c)
        delta, act_rate, acc = self.actuator(d, v, np.sum(k * phi, axis=1))
        theta_dd = c["mu_a"] * alpha - c["mu_p"] * tau - c["bend_moment"] * q + c["mu_c"] * delta
        lateral = (
            -c["lift_slope"] * alpha
            + c["tc"] * (delta - c["sig_g"] * q)
            + c["m_p"] * c["a_x"] * tau
        ) / c["m0"]
        tau_dd = ((c["arm"] - c["length"]) * theta_dd - lateral - c["a_x"] * tau) / c[
            "length"
        ] - 2.0 * c["z_p"] * c["w_p"] * tau_d
        q_dd = (
            -(c["w_b"] ** 2 - c["stiffness"]) * q
            - 2.0 * c["z_b"] * c["w_b"] * q_d
            - c["tc"] * c["phi_g"] / c["gm"] * delta
        )
        out = np.empty_like(y)
        out[:, 0], out[:, 1], out[:, 2], out[:, 3] = rate, theta_dd, tau_d, tau_dd
        out[:, 4], out[:, 5], out[:, 6], out[:, 7] = q_d, q_dd, act_rate, acc
        out[:, 8:11] = xm @ self.a_m.T + self.b_m * u_c
        out[:, 11:15] = -self.gamma * phi * (e @ self.pb)[:, None]
        out[:, 15] = meas[:, 0] - u_c
        out[:, 16] = np.abs(u_c - th)
        out[:, 17:20] = filter_dot
        return out

    def init(self, n):
        y = np.zeros((n, 20))
        y[:, 11:15] = self.k0
        return y

    def sensed(self, t, y):
        b = {
            n: np.interp(t, *self.bend[n])
            for n in ("slope_at_attitude_sensor", "slope_at_rate_sensor")
        }
        return np.stack(
            [
                y[:, 0] + b["slope_at_attitude_sensor"] * y[:, 4],
                y[:, 1] + b["slope_at_rate_sensor"] * y[:, 5],
            ],
            axis=1,
        )


def numpy_batched(model: Model, thrust_factor, noise, t_final, dt):
    """Hand-batched fixed-step Heun; ``noise`` (N, frames, 2) unit normals. Returns IAE (rad s)."""
    n = len(thrust_factor)
    y = model.init(n)
    steps = int(round(model.period / dt))
    for k in range(int(round(t_final / model.period))):
        t0 = k * model.period
        meas = model.sensed(t0, y) + np.array(model.sig) * noise[:, k]
        for s in range(steps):
            t = t0 + s * dt
            k1 = model.field(t, y, meas, thrust_factor)
            k2 = model.field(t + dt, y + dt * k1, meas, thrust_factor)
            y = y + 0.5 * dt * (k1 + k2)
    return y[:, model.iae_index]


def scipy_per_case(model: Model, thrust_factor: float, noise, t_final, dt):
    """One case with ``solve_ivp`` (RK45, max_step = dt), one call per autopilot frame."""
    y = model.init(1)[0]
    tf = np.array([thrust_factor])
    for k in range(int(round(t_final / model.period))):
        t0 = k * model.period
        meas = model.sensed(t0, y[None]) + np.array(model.sig) * noise[k]
        sol = solve_ivp(
            lambda t, yy, meas=meas: model.field(t, yy[None], meas, tf)[0],
            (t0, t0 + model.period),
            y,
            method="RK45",
            max_step=dt,
            rtol=1e-6,
            atol=1e-9,
        )
        y = sol.y[:, -1]
    return y[model.iae_index]
