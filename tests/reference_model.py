"""Reduced-coordinate Lagrangian reference model of the planar cable-driven arm.

An independent model written from the physics only (ArmParams is the one import from the package); it is
used to test the simulator. Coordinates: the absolute link angles phi = (phi_C, phi_B, phi_A) against +x.

Kinematics. Link D is fixed along +x from the origin, link C pivots at (L, 0), B at the far end of C, A at the
far end of B; the end effector is the far tip of A. The centre of link i has the velocity
sum_j a_ij phidot_j e_j^perp, with a_ij = L (j < i), L/2 (j = i), 0 (j > i) and e_j^perp = (-sin phi_j, cos phi_j);
the tip has a_j = L for all j. Hence, with I = m (L^2 + w^2) / 12 and a point payload mp at the tip,

    M_jk(phi) = mu_jk cos(phi_j - phi_k) + I delta_jk,   mu_jk = m sum_i a_ij a_ik + mp L^2,
    M phiddot + h = Q,   h_j = sum_k mu_jk sin(phi_j - phi_k) phidot_k^2,
    Q = -g w cos(phi) - joint_damping D^T D phidot + tau_cable,   w_j = m sum_i a_ij + mp L,

where D is the difference matrix (q = D phi). Cable i (elasto-backlash, total backlash b, stiffness k, damping
c, cap F = cable_max_tension * pulley_radius) acts on phi_i with the base pulley angle u_i: d = phi_i - u_i, for
each side s = +-1 with penetration e = s d - b/2 > 0 the cable pulls with f = clip(min(k e, F) + c s ddot, 0, F)
and the torque on phi_i is -s f.

Integration (simulate): solve_ivp on z = (phi, phidot, pulley work). DOP853 when the fastest engaged-cable rate
max(sqrt(k lmax(M^-1)), c lmax(M^-1)) is below STIFF_RATE = 1000/s, else LSODA with the analytic Jacobian;
piecewise-linear pulleys are integrated interval by interval (constant pulley speed in each solve_ivp call);
max_step = min(control_dt, a tenth of the half period of an underdamped engaged cable).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import minimize, root

from cdra_gym.physics.params import ArmParams

DIFF = np.array([[1.0, 0.0, 0.0], [-1.0, 1.0, 0.0], [0.0, -1.0, 1.0]])
"""Difference matrix: relative joint angles q = DIFF @ phi."""

EXPLICIT = ("RK23", "RK45", "DOP853")
STIFF_RATE = 1000.0
"""Fastest cable rate (1/s) above which simulate() uses LSODA (stiff, analytic Jacobian) instead of DOP853."""


class Pulleys(Protocol):
    """Base pulley motion: angles(t) -> (3,), rates(t) -> (3,)."""

    def angles(self, t: float) -> np.ndarray: ...

    def rates(self, t: float) -> np.ndarray: ...


@dataclass
class HeldPulleys:
    """Pulleys held at fixed angles."""

    u: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def angles(self, t: float) -> np.ndarray:
        return np.asarray(self.u, dtype=float)

    def rates(self, t: float) -> np.ndarray:
        return np.zeros(3)


class PiecewiseLinearPulleys:
    """Pulley angles sampled at control steps, linear in between; held before the first and after the last time.

    `rates(t)` is the slope of the interval containing t (right-continuous: at a breakpoint, the next interval).
    """

    def __init__(self, times: np.ndarray, angles: np.ndarray) -> None:
        self.times = np.asarray(times, dtype=float)
        self.values = np.asarray(angles, dtype=float).reshape(len(self.times), 3)
        if np.any(np.diff(self.times) <= 0):
            raise ValueError("times must be strictly increasing")
        self.slopes = np.zeros_like(self.values)  # slope of [times[n], times[n+1]); 0 after the last time
        self.slopes[:-1] = np.diff(self.values, axis=0) / np.diff(self.times)[:, None]

    @property
    def breakpoints(self) -> np.ndarray:
        return self.times

    def _index(self, t: float) -> int:
        return int(np.clip(np.searchsorted(self.times, t, side="right") - 1, -1, len(self.times) - 1))

    def angles(self, t: float) -> np.ndarray:
        n = self._index(t)
        if n < 0:
            return self.values[0].copy()
        return self.values[n] + self.slopes[n] * (t - self.times[n])

    def rates(self, t: float) -> np.ndarray:
        n = self._index(t)
        return np.zeros(3) if n < 0 else self.slopes[n].copy()


def cable_torque(d: float, ddot: float, b: float, k: float, c: float, fmax: float) -> float:
    """Torque of one elasto-backlash cable on its link: d = phi - u, ddot = phidot - udot."""
    tau = 0.0
    e = d - 0.5 * b  # side s = +1
    if e > 0.0:
        tau -= min(max(min(k * e, fmax) + c * ddot, 0.0), fmax)
    e = -d - 0.5 * b  # side s = -1
    if e > 0.0:
        tau += min(max(min(k * e, fmax) - c * ddot, 0.0), fmax)
    return tau


def cable_potential(e: np.ndarray, k: float, fmax: float) -> np.ndarray:
    """Potential of a saturating spring at penetration e (0 for e <= 0)."""
    e = np.maximum(np.asarray(e, dtype=float), 0.0)
    return np.where(k * e <= fmax, 0.5 * k * e**2, fmax * e - fmax**2 / (2.0 * k))


class ReferenceArm:
    """The three moving links C, B, A as a Lagrangian chain in absolute angles, driven through the cables."""

    def __init__(self, params: ArmParams | None = None, cable_damping: float | None = None) -> None:
        """cable_damping overrides params.cable_damping (ArmParams requires > 0; 0 gives a conservative cable)."""
        p = ArmParams() if params is None else params
        self.params = p
        L, m, mp = p.link_length, p.link_mass, p.payload_mass
        self.L = L
        self.inertia = m * (L**2 + p.link_width**2) / 12.0
        a = np.array([[0.5, 0.0, 0.0], [1.0, 0.5, 0.0], [1.0, 1.0, 0.5]]) * L  # a[i, j]: lever of phi_j on centre i
        self.lever = a
        self.mu = m * a.T @ a + mp * L**2
        self.w = m * a.sum(axis=0) + mp * L
        self.g = p.gravity
        self.jd = p.joint_damping
        self.k, self.b = p.cable_stiffness, p.backlash
        self.c = p.cable_damping if cable_damping is None else float(cable_damping)
        self.fmax = p.cable_max_tension * p.pulley_radius
        self.mu_list = self.mu.tolist()
        self.w_list = self.w.tolist()

    # ------------------------------------------------------------------ kinematics and dynamics
    def mass_matrix(self, phi: np.ndarray) -> np.ndarray:
        """M(phi), (3, 3)."""
        phi = np.asarray(phi, dtype=float)
        return self.mu * np.cos(phi[:, None] - phi[None, :]) + self.inertia * np.eye(3)

    def points(self, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Link centres (..., 3, 2) and end effector (..., 2) for phi of shape (..., 3)."""
        phi = np.asarray(phi, dtype=float)
        e = np.stack([np.cos(phi), np.sin(phi)], axis=-1)  # (..., 3, 2)
        pivots = np.concatenate([np.zeros_like(e[..., :1, :]), np.cumsum(e, axis=-2)], axis=-2) * self.L
        pivots[..., 0] += self.L
        return pivots[..., :3, :] + 0.5 * self.L * e, pivots[..., 3, :]

    def ee_pos(self, phi: np.ndarray) -> np.ndarray:
        """End-effector position, (2,) or (N, 2) for phi of shape (3,) or (N, 3)."""
        return self.points(phi)[1]

    def cable_torques(self, phi: np.ndarray, phidot: np.ndarray, u: np.ndarray, udot: np.ndarray) -> np.ndarray:
        """Cable torques on phi, (3,)."""
        return np.array(
            [cable_torque(phi[i] - u[i], phidot[i] - udot[i], self.b, self.k, self.c, self.fmax) for i in range(3)]
        )

    def _accel(self, phi, v, u, udot) -> tuple[list[float], list[float]]:
        """phiddot and the cable torques, in plain floats (the hot path)."""
        mu, w, inertia = self.mu_list, self.w_list, self.inertia
        p0, p1, p2 = phi
        v0, v1, v2 = v
        c01, c02, c12 = math.cos(p0 - p1), math.cos(p0 - p2), math.cos(p1 - p2)
        s01, s02, s12 = math.sin(p0 - p1), math.sin(p0 - p2), math.sin(p1 - p2)
        tau = [cable_torque(phi[i] - u[i], v[i] - udot[i], self.b, self.k, self.c, self.fmax) for i in range(3)]
        jd, g = self.jd, self.g
        q0 = -g * w[0] * math.cos(p0) - jd * (2 * v0 - v1) + tau[0] - mu[0][1] * s01 * v1**2 - mu[0][2] * s02 * v2**2
        q1 = (
            -g * w[1] * math.cos(p1)
            - jd * (2 * v1 - v0 - v2)
            + tau[1]
            + mu[0][1] * s01 * v0**2
            - mu[1][2] * s12 * v2**2
        )
        q2 = -g * w[2] * math.cos(p2) - jd * (v2 - v1) + tau[2] + mu[0][2] * s02 * v0**2 + mu[1][2] * s12 * v1**2
        # symmetric 3x3 solve (Cholesky)
        a00, a01, a02 = mu[0][0] + inertia, mu[0][1] * c01, mu[0][2] * c02
        a11, a12, a22 = mu[1][1] + inertia, mu[1][2] * c12, mu[2][2] + inertia
        l00 = math.sqrt(a00)
        l10, l20 = a01 / l00, a02 / l00
        l11 = math.sqrt(a11 - l10 * l10)
        l21 = (a12 - l20 * l10) / l11
        l22 = math.sqrt(a22 - l20 * l20 - l21 * l21)
        y0 = q0 / l00
        y1 = (q1 - l10 * y0) / l11
        y2 = (q2 - l20 * y0 - l21 * y1) / l22
        x2 = y2 / l22
        x1 = (y1 - l21 * x2) / l11
        x0 = (y0 - l10 * x1 - l20 * x2) / l00
        return [x0, x1, x2], tau

    def segment_rhs(self, t0: float, u0: list[float], r: list[float]) -> Callable:
        """Fast f(t, z) for z = (phi, phidot, work) with u = u0 + r (t - t0): the hot loop of simulate().

        The same equations as _accel() (test_reference_model checks they agree), unrolled in plain floats.
        """
        (m00, m01, m02), (_, m11, m12), (_, _, m22) = self.mu_list
        i00, i11, i22 = m00 + self.inertia, m11 + self.inertia, m22 + self.inertia
        gw0, gw1, gw2 = (self.g * x for x in self.w_list)
        jd, hb, k, c, fmax = self.jd, 0.5 * self.b, self.k, self.c, self.fmax
        u00, u01, u02 = u0
        r0, r1, r2 = r
        cos, sin, sqrt, array = math.cos, math.sin, math.sqrt, np.array

        def cab(d: float, x: float) -> float:
            if d > hb:
                f = k * (d - hb)
                f = (f if f < fmax else fmax) + c * x
                return -(0.0 if f < 0.0 else (f if f < fmax else fmax))
            if d < -hb:
                f = k * (-d - hb)
                f = (f if f < fmax else fmax) - c * x
                return 0.0 if f < 0.0 else (f if f < fmax else fmax)
            return 0.0

        def f(t: float, z: np.ndarray) -> np.ndarray:
            p0, p1, p2, v0, v1, v2 = z.tolist()[:6]
            dt = t - t0
            t0_ = cab(p0 - u00 - r0 * dt, v0 - r0)
            t1_ = cab(p1 - u01 - r1 * dt, v1 - r1)
            t2_ = cab(p2 - u02 - r2 * dt, v2 - r2)
            c01, c02, c12 = cos(p0 - p1), cos(p0 - p2), cos(p1 - p2)
            s01, s02, s12 = sin(p0 - p1), sin(p0 - p2), sin(p1 - p2)
            q0 = -gw0 * cos(p0) - jd * (2 * v0 - v1) + t0_ - m01 * s01 * v1 * v1 - m02 * s02 * v2 * v2
            q1 = -gw1 * cos(p1) - jd * (2 * v1 - v0 - v2) + t1_ + m01 * s01 * v0 * v0 - m12 * s12 * v2 * v2
            q2 = -gw2 * cos(p2) - jd * (v2 - v1) + t2_ + m02 * s02 * v0 * v0 + m12 * s12 * v1 * v1
            a01, a02, a12 = m01 * c01, m02 * c02, m12 * c12
            l00 = sqrt(i00)
            l10, l20 = a01 / l00, a02 / l00
            l11 = sqrt(i11 - l10 * l10)
            l21 = (a12 - l20 * l10) / l11
            l22 = sqrt(i22 - l20 * l20 - l21 * l21)
            y0 = q0 / l00
            y1 = (q1 - l10 * y0) / l11
            x2 = (q2 - l20 * y0 - l21 * y1) / (l22 * l22)
            x1 = (y1 - l21 * x2) / l11
            x0 = (y0 - l10 * x1 - l20 * x2) / l00
            return array([v0, v1, v2, x0, x1, x2, t0_ * r0 + t1_ * r1 + t2_ * r2])

        return f

    def rhs(self, t: float, z: np.ndarray, pulley: Pulleys) -> np.ndarray:
        """d/dt of z = (phi, phidot) (6,); a 7th entry (pulley work) is carried if present."""
        u, udot = pulley.angles(t), pulley.rates(t)
        return self._rhs_u(z, u, udot)

    def _rhs_u(self, z, u, udot) -> np.ndarray:
        acc, tau = self._accel(z[0:3], z[3:6], u, udot)
        out = [z[3], z[4], z[5], *acc]
        if len(z) > 6:
            out.append(tau[0] * udot[0] + tau[1] * udot[1] + tau[2] * udot[2])
        return np.array(out)

    def cable_slopes(self, phi, phidot, u, udot) -> tuple[np.ndarray, np.ndarray]:
        """d tau_i / d phi_i and d tau_i / d phidot_i of the cable torques (0 where clipped or slack)."""
        dphi, dv = np.zeros(3), np.zeros(3)
        for i in range(3):
            d, x = phi[i] - u[i], phidot[i] - udot[i]
            for s in (1.0, -1.0):
                e = s * d - 0.5 * self.b
                if e > 0.0 and 0.0 < min(self.k * e, self.fmax) + self.c * s * x < self.fmax:
                    dphi[i] -= self.k if self.k * e < self.fmax else 0.0
                    dv[i] -= self.c
        return dphi, dv

    def _jac_u(self, z, u, udot) -> np.ndarray:
        """Jacobian of _rhs_u with respect to z (7 x 7, the work state included)."""
        phi, v = np.asarray(z[0:3]), np.asarray(z[3:6])
        acc, _ = self._accel(phi, v, u, udot)
        acc = np.asarray(acc)
        dphi_ = phi[:, None] - phi[None, :]
        S, C = self.mu * np.sin(dphi_), self.mu * np.cos(dphi_)
        np.fill_diagonal(S, 0.0)
        np.fill_diagonal(C, 0.0)
        # T_j = sum_k M_jk acc_k + S_jk v_k^2; dT/dphi (acc held) and dT/dv
        dT_dphi = S * acc[None, :] - C * (v**2)[None, :]
        dT_dphi[np.diag_indices(3)] = -S @ acc + C @ v**2
        dT_dv = 2.0 * S * v[None, :]
        ct_phi, ct_v = self.cable_slopes(phi, v, u, udot)
        dQ_dphi = np.diag(self.g * self.w * np.sin(phi) + ct_phi)
        dQ_dv = -self.jd * DIFF.T @ DIFF + np.diag(ct_v)
        minv = np.linalg.inv(self.mass_matrix(phi))
        J = np.zeros((len(z), len(z)))
        J[0:3, 3:6] = np.eye(3)
        J[3:6, 0:3] = minv @ (dQ_dphi - dT_dphi)
        J[3:6, 3:6] = minv @ (dQ_dv - dT_dv)
        if len(z) > 6:
            J[6, 0:3] = ct_phi * np.asarray(udot)
            J[6, 3:6] = ct_v * np.asarray(udot)
        return J

    def energy(self, phi: np.ndarray, phidot: np.ndarray, u: np.ndarray) -> float | np.ndarray:
        """Kinetic + gravitational + cable potential energy; phi, phidot, u of shape (3,) or (N, 3)."""
        phi, phidot, u = (np.asarray(x, dtype=float) for x in (phi, phidot, u))
        dphi = phi[..., :, None] - phi[..., None, :]
        M = self.mu * np.cos(dphi) + self.inertia * np.eye(3)
        kinetic = 0.5 * np.einsum("...j,...jk,...k->...", phidot, M, phidot)
        gravity = self.g * np.sum(self.w * np.sin(phi), axis=-1)
        d = phi - u
        cable = np.sum(
            cable_potential(d - 0.5 * self.b, self.k, self.fmax)
            + cable_potential(-d - 0.5 * self.b, self.k, self.fmax),
            axis=-1,
        )
        e = kinetic + gravity + cable
        return float(e) if np.ndim(e) == 0 else e

    # ------------------------------------------------------------------ integration
    def cable_rates(self, phi: np.ndarray | None = None) -> tuple[float, float]:
        """(omega, damping rate) of the engaged cables: sqrt(k lmax), c lmax with lmax = max eig of M^-1."""
        phi = np.zeros(3) if phi is None else phi
        lmax = 1.0 / np.linalg.eigvalsh(self.mass_matrix(phi))[0]
        return math.sqrt(self.k * lmax), self.c * lmax

    def choose_method(self, phi: np.ndarray | None = None) -> str:
        """LSODA if the fastest cable rate r = max(sqrt(k lmax), c lmax) exceeds STIFF_RATE (1/s), else DOP853.

        An explicit Runge-Kutta step is stable for h < ~3 / r; above r = 1000/s that is below ~3 ms, i.e. below
        the 5 ms control interval and the accuracy-limited step at rtol 1e-9, so the step would be set by stability.
        Measured on a 4 s run: k=50, c=1 (r ~ 600/s) DOP853 0.6 s, LSODA 0.5 s; k=1e5, c=1e3 (r ~ 6e5/s) DOP853
        42 s, LSODA 9 s, Radau and BDF slower still (Python Newton loops).
        """
        return "LSODA" if max(self.cable_rates(phi)) > STIFF_RATE else "DOP853"

    def auto_max_step(self, phi: np.ndarray | None = None) -> float:
        """min(control_dt, a tenth of the half period of an engaged, underdamped cable).

        An underdamped contact lasts about half a damped period, so the step cannot jump over one; an overdamped
        contact holds the link until the pulley moves away and cannot be missed. Entering a cable is a jump of the
        force (the damper), which the error control localises (a crossing costs a few rejected steps).
        """
        omega, rate = self.cable_rates(phi)
        zeta = rate / (2.0 * omega)
        step = self.params.control_dt
        if zeta < 1.0:
            step = min(step, 0.1 * math.pi / (omega * math.sqrt(1.0 - zeta**2)))
        return step

    def simulate(
        self,
        t_eval: np.ndarray,
        pulley: Pulleys,
        phi0: np.ndarray,
        phidot0: np.ndarray,
        rtol: float = 1e-9,
        atol: float = 1e-11,
        method: str | None = None,
        max_step: float | None = None,
        check_limits: bool = True,
    ) -> dict[str, np.ndarray]:
        """Integrate from t_eval[0] with phi0, phidot0; returns t, phi, phidot, q, ee, work, u, udot, energy.

        A pulley with `breakpoints` (PiecewiseLinearPulleys) is integrated interval by interval, each with a
        constant pulley speed, so no step straddles a kink of u. method None: see choose_method(). max_step None:
        see auto_max_step(). check_limits: raise ValueError if a joint leaves +-joint_limit.
        """
        t_eval = np.asarray(t_eval, dtype=float)
        if len(t_eval) < 2 or np.any(np.diff(t_eval) <= 0):
            raise ValueError("t_eval must be strictly increasing with at least two times")
        t0, tf = float(t_eval[0]), float(t_eval[-1])
        phi0 = np.asarray(phi0, dtype=float)
        method = method or self.choose_method(phi0)
        max_step = self.auto_max_step(phi0) if max_step is None else max_step
        bps = getattr(pulley, "breakpoints", None)
        edges = [t0, tf] if bps is None else [t0, *[x for x in np.asarray(bps) if t0 < x < tf], tf]

        z = np.concatenate([phi0, np.asarray(phidot0, dtype=float), [0.0]])
        out = np.empty((len(t_eval), 7))
        atol_vec = np.full(7, atol)
        atol_vec[6] = atol * 10
        n_rhs = 0
        start = time.perf_counter()
        for n, (ta, tb) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
            last = n == len(edges) - 2
            mask = (t_eval >= ta) & ((t_eval <= tb) if last else (t_eval < tb))
            if bps is None:
                fun: Callable = lambda t, y: self.rhs(t, y, pulley)  # noqa: E731
                jac: Callable = lambda t, y: self._jac_u(y, pulley.angles(t), pulley.rates(t))  # noqa: E731
            else:
                ua, ra = pulley.angles(ta).tolist(), pulley.rates(ta).tolist()
                fun = self.segment_rhs(ta, ua, ra)
                jac = lambda t, y, ua=ua, ra=ra, ta=ta: self._jac_u(  # noqa: E731
                    y, [ua[i] + ra[i] * (t - ta) for i in range(3)], ra
                )
            extra = {} if method in EXPLICIT else {"jac": jac}
            te = t_eval[mask] if last else np.append(t_eval[mask], tb)  # the last t_eval is tf
            sol = solve_ivp(
                fun,
                (ta, tb),
                z,
                method=method,
                t_eval=te,
                rtol=rtol,
                atol=atol_vec,
                max_step=min(max_step, tb - ta),
                **extra,
            )
            if sol.status != 0:
                raise RuntimeError(f"integration failed at t={ta}: {sol.message}")
            n_rhs += sol.nfev
            out[mask] = sol.y.T[: mask.sum()]
            z = sol.y[:, -1]
        res = self._pack(t_eval, out, pulley)
        res["nfev"], res["wall_time"] = n_rhs, time.perf_counter() - start
        if check_limits and np.any(np.abs(res["q"]) > self.params.joint_limit):
            raise ValueError(f"joint limit exceeded: max |q| = {np.abs(res['q']).max():.4f} rad")
        return res

    def _pack(self, t: np.ndarray, out: np.ndarray, pulley: Pulleys) -> dict[str, np.ndarray]:
        phi, phidot = out[:, 0:3], out[:, 3:6]
        u = np.array([pulley.angles(x) for x in t])
        udot = np.array([pulley.rates(x) for x in t])
        return {
            "t": t,
            "phi": phi,
            "phidot": phidot,
            "q": phi @ DIFF.T,
            "ee": self.ee_pos(phi),
            "work": out[:, 6],
            "u": u,
            "udot": udot,
            "energy": self.energy(phi, phidot, u),
        }

    # ------------------------------------------------------------------ statics and linearisation
    def static_torque(self, phi: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Gravity + cable spring torques at rest."""
        phi = np.asarray(phi, dtype=float)
        return -self.g * self.w * np.cos(phi) + self.cable_torques(phi, np.zeros(3), u, np.zeros(3))

    def equilibrium(self, u: np.ndarray, phi_guess: np.ndarray) -> np.ndarray:
        """Static equilibrium with the pulleys at u: minimum of the potential near phi_guess, refined by root()."""
        u = np.asarray(u, dtype=float)
        pot = lambda phi: self.energy(phi, np.zeros(3), u)  # noqa: E731
        grad = lambda phi: -self.static_torque(phi, u)  # noqa: E731
        x = minimize(pot, np.asarray(phi_guess, dtype=float), jac=grad, method="BFGS", options={"gtol": 1e-12}).x
        sol = root(lambda phi: self.static_torque(phi, u), x, method="hybr", options={"xtol": 1e-14})
        x = sol.x if sol.success else x
        if np.abs(self.static_torque(x, u)).max() > 1e-8:
            raise RuntimeError("equilibrium not found")
        return x

    def linearise(self, phi_eq: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Jacobian A (6, 6) of d/dt (phi, phidot) at rest at phi_eq, pulleys fixed at u (analytic).

        At rest the velocity-squared terms vanish and Q(phi_eq) = 0, so A = [[0, 1], [M^-1 dQ/dphi, M^-1 dQ/dphidot]].
        """
        phi = np.asarray(phi_eq, dtype=float)
        u = np.asarray(u, dtype=float)
        dq_dphi = np.diag(self.g * self.w * np.sin(phi))
        dq_dv = -self.jd * DIFF.T @ DIFF
        d = phi - u
        for i in range(3):
            for s in (1.0, -1.0):
                e = s * d[i] - 0.5 * self.b
                if e > 0.0:
                    spring = self.k * e
                    if spring < self.fmax:
                        dq_dphi[i, i] -= self.k
                    if 0.0 < spring < self.fmax:
                        dq_dv[i, i] -= self.c
        minv = np.linalg.inv(self.mass_matrix(phi))
        A = np.zeros((6, 6))
        A[0:3, 3:6] = np.eye(3)
        A[3:6, 0:3] = minv @ dq_dphi
        A[3:6, 3:6] = minv @ dq_dv
        return A
