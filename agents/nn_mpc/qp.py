"""The MPC quadratic program of the paper's section 2.4 (Eq. 2, Table 3), in two interchangeable forms.

Both forms solve exactly the same QP for one control step t. The prediction model is linear in
deviation variables around the current operating point (the surrogate linearised at step t):

    du_i          move of the inputs at step t+i, i = 1..Nc (rad); du_i = 0 for i > Nc
    u_{t+j}      = u_t + sum_{i <= min(j, Nc)} du_i                     (the inputs are held after Nc)
    dy_j         = sum_{i=1..na} A_i dy_{j-i} + sum_{i=0..nb-1} B_i (u_{t+j-i} - u_t),  dy_{<=0} = 0
    y_{t+j}      = y_free_j + dy_j,                                      j = 1..Np

``y_free`` (m) is the prediction with the inputs held at u_t, the measured output and the
disturbance estimate already in it; ``A_i`` (2x2) and ``B_i`` (2x3, B_0 the direct feed-through from
u_{t+j} to y_{t+j}) are the surrogate's Jacobians. The cost is Eq. (2) plus MATLAB MPC's input
target and soft-constraint penalty:

    J = w_y sum_j |y_{t+j} - r_{t+j}|^2 + w_u sum_j |u_{t+j} - u_nom|^2 + w_du sum_i |du_i|^2 + rho eps^2

subject to |du_i| <= du_max, u_min <= u_{t+j} <= u_max (hard) and y_min - eps <= y_{t+j} <= y_max + eps
with eps >= 0 (soft, so the QP is always feasible).

* ``CvxpyMPC``: the readable formulation, built once with ``cp.Parameter`` s (DPP, asserted), sparse
  in the predicted outputs; the reference for correctness.
* ``CondensedMPC``: the same QP condensed by hand (the outputs eliminated: 3 Nc moves + 1 slack) and
  handed to DAQP, a dual active-set solver; the fast path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cdra_gym.physics import ArmParams
from cdra_gym.physics.kinematics import JOINTS

# ----------------------------------------------------------------------------- problem data

_ARM = ArmParams()


@dataclass(frozen=True)
class QPSettings:
    """Horizons, weights and bounds of the MPC QP (units: rad for inputs, m for outputs).

    The defaults are the paper's Table 3 (``TABLE3``), the one place its values are written;
    ``MPCConfig`` takes its defaults from here.
    """

    prediction_horizon: int = 60
    """Np, steps of predicted output (Table 3: 60)."""
    control_horizon: int = 10
    """Nc, free moves; the inputs are held after it (Table 3: 10)."""
    u_min: float = -_ARM.joint_limit
    """Lower input bound, rad (Table 3: -pi/3, ArmParams.joint_limit)."""
    u_max: float = _ARM.joint_limit
    """Upper input bound, rad (Table 3: pi/3, ArmParams.joint_limit)."""
    du_max: float = _ARM.pulley_rate_limit
    """Largest move per step, rad (Table 3: RateMax pi/16, ArmParams.pulley_rate_limit)."""
    y_min: float = -1.6
    """Soft lower output bound, m (Table 3: -1.6)."""
    y_max: float = 1.6
    """Soft upper output bound, m (Table 3: 1.6)."""
    output_weight: float = 1.0
    """w_y, per m^2 (Table 3: 1)."""
    input_weight: float = 1e-4
    """w_u, per rad^2, pulls the inputs towards u_nom (Table 3: 0.0001, target nominal)."""
    rate_weight: float = 5e-5
    """w_du, per rad^2 (Table 3: 5e-05)."""
    slack_weight: float = 1e5
    """rho, per m^2 of soft-constraint violation (MATLAB's default ECR weight 1e5 x max weight)."""
    n_u: int = 3
    """Inputs (pulley angles)."""
    n_y: int = 2
    """Outputs (end-effector x, y)."""
    ddu_max: float | None = None
    """Largest change of the applied move from the last step's, |du_1 - du_0| (rad per step^2, a
    pulley acceleration bound on the move that is applied; the later planned moves are left free,
    since bounding the whole plan was measured to distort the first move); None: none (Table 3
    has none)."""
    joint_bound: float | None = None
    """Hard bound on the joint angles estimated from the pulleys, |D (u - u_rest)| <= joint_bound
    (rad), D the inverse cable coupling (joint i = pulley i - pulley i-1 when all links hang on the
    same side of their backlash); None: no joint constraint (Table 3 has none)."""

    def __post_init__(self) -> None:
        for name in ("prediction_horizon", "control_horizon", "n_u", "n_y"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"QPSettings.{name} must be a positive integer, got {v!r}")
        if self.control_horizon > self.prediction_horizon:
            raise ValueError(
                f"control_horizon ({self.control_horizon}) must not exceed prediction_horizon "
                f"({self.prediction_horizon})"
            )
        for name in ("du_max", "output_weight", "slack_weight"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"QPSettings.{name} must be finite and > 0, got {v!r}")
        for name in ("input_weight", "rate_weight"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"QPSettings.{name} must be finite and >= 0, got {v!r}")
        if not self.u_min < self.u_max:
            raise ValueError(f"QPSettings needs u_min < u_max, got {self.u_min} and {self.u_max}")
        if self.ddu_max is not None and not (math.isfinite(self.ddu_max) and self.ddu_max > 0):
            raise ValueError(f"QPSettings.ddu_max must be None or finite and > 0, got {self.ddu_max!r}")
        if self.joint_bound is not None and not (math.isfinite(self.joint_bound) and self.joint_bound > 0):
            raise ValueError(f"QPSettings.joint_bound must be None or finite and > 0, got {self.joint_bound!r}")
        if not self.y_min < self.y_max:
            raise ValueError(f"QPSettings needs y_min < y_max, got {self.y_min} and {self.y_max}")

    @property
    def n_moves(self) -> int:
        """Decision variables for the moves, 3 Nc (30 with Table 3)."""
        return self.n_u * self.control_horizon


TABLE3 = QPSettings()
"""The paper's Table 3 as a QP (the defaults above: no joint or acceleration bound)."""


@dataclass
class StepData:
    """What changes from step to step: the linearised model, the measurement and the reference.

    Args:
        y_free: (Np, 2) predicted outputs with the inputs held at u_t, disturbance included, m.
        A: (na, 2, 2) output-history Jacobians A_1..A_na (na may be 0).
        B: (nb, 2, 3) input Jacobians B_0..B_{nb-1}, m/rad (nb >= 1).
        reference: (Np, 2) targets r_{t+1..t+Np}, m.
        u_prev: (3,) the inputs now, u_t, rad.
        u_nominal: (3,) or (Np, 3) the input target of the input weight for u_{t+1..t+Np}, rad.
        u_rest: (3,) pulley angles of the rest pose (all joints 0), for the joint bound, rad.
        du_prev: (3,) the move applied at the last step, for the acceleration bound, rad.
        G: (2 Np, 3 Nc) the outputs' response to the moves, Y = y_free + G dU, when the model is
            linearised along the horizon (a different Jacobian at every step); None: built from A
            and B (one linearisation for the whole horizon). Only the condensed (DAQP) QP takes it.
    """

    y_free: np.ndarray
    A: np.ndarray
    B: np.ndarray
    reference: np.ndarray
    u_prev: np.ndarray
    u_nominal: np.ndarray
    u_rest: np.ndarray | None = None
    du_prev: np.ndarray | None = None
    G: np.ndarray | None = None

    def check(self, s: QPSettings) -> None:
        """Raise ValueError naming the first field with a wrong shape or a non-finite value."""
        shapes = {
            "y_free": (s.prediction_horizon, s.n_y),
            "reference": (s.prediction_horizon, s.n_y),
            "u_prev": (s.n_u,),
        }
        for name, shape in shapes.items():
            v = np.asarray(getattr(self, name))
            if v.shape != shape:
                raise ValueError(f"StepData.{name} must have shape {shape}, got {v.shape}")
        un = np.asarray(self.u_nominal)
        if un.shape not in ((s.n_u,), (s.prediction_horizon, s.n_u)):
            raise ValueError(
                f"StepData.u_nominal must have shape ({s.n_u},) or ({s.prediction_horizon}, {s.n_u}), got {un.shape}"
            )
        a, b = np.asarray(self.A), np.asarray(self.B)
        if a.ndim != 3 or a.shape[1:] != (s.n_y, s.n_y):
            raise ValueError(f"StepData.A must have shape (na, {s.n_y}, {s.n_y}), got {a.shape}")
        if b.ndim != 3 or b.shape[0] < 1 or b.shape[1:] != (s.n_y, s.n_u):
            raise ValueError(f"StepData.B must have shape (nb >= 1, {s.n_y}, {s.n_u}), got {b.shape}")
        if s.joint_bound is not None and (self.u_rest is None or np.asarray(self.u_rest).shape != (s.n_u,)):
            raise ValueError(f"StepData.u_rest must have shape ({s.n_u},) when QPSettings.joint_bound is set")
        if s.ddu_max is not None and (self.du_prev is None or np.asarray(self.du_prev).shape != (s.n_u,)):
            raise ValueError(f"StepData.du_prev must have shape ({s.n_u},) when QPSettings.ddu_max is set")
        if self.G is not None and np.asarray(self.G).shape != (s.prediction_horizon * s.n_y, s.n_moves):
            raise ValueError(
                f"StepData.G must have shape ({s.prediction_horizon * s.n_y}, {s.n_moves}), got {np.asarray(self.G).shape}"
            )
        if self.G is not None and not np.all(np.isfinite(self.G)):
            raise ValueError("StepData.G must be finite")
        for name in ("y_free", "A", "B", "reference", "u_prev", "u_nominal"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"StepData.{name} must be finite")


@dataclass
class QPResult:
    """A solved step: the planned moves (Nc, 3) in rad, the slack (m), and whether it succeeded."""

    moves: np.ndarray
    slack: float
    ok: bool
    status: str
    iterations: int = 0


# ----------------------------------------------------------------------------- condensing


def forced_response(s: QPSettings, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """G, (2 Np, 3 Nc): the predicted outputs' response to the moves, Y = y_free + G dU.

    Built column block by column block from the step response of the linear recursion: a unit
    move du_i shifts u_{t+j} for every j >= i (the inputs are held), so column block i is the
    step response delayed by i - 1 steps.
    """
    npred, nc, ny, nu = s.prediction_horizon, s.control_horizon, s.n_y, s.n_u
    na, nb = len(A), len(B)
    if na == 0 and nb == 1:  # static model: every block below the diagonal is B_0
        mask = np.tril(np.ones((npred, nc)))
        return (mask[:, None, :, None] * B[0][None, :, None, :]).reshape(npred * ny, nc * nu)
    # step response S_j (ny x nu) of dy to a unit step of u at j = 1: dy_j = sum A_i dy_{j-i} + sum_{i<j} B_i
    step = np.zeros((npred + 1, ny, nu))  # step[0] = 0 (before the step)
    bsum = np.cumsum(B, axis=0)  # bsum[k] = B_0 + .. + B_k
    for j in range(1, npred + 1):
        acc = bsum[min(j - 1, nb - 1)].copy()
        for i in range(1, min(na, j - 1) + 1):
            acc += A[i - 1] @ step[j - i]
        step[j] = acc
    g = np.zeros((npred * ny, nc * nu))
    for i in range(nc):  # move i+1 acts from j = i+1 on
        rows = npred - i
        g[i * ny :, i * nu : (i + 1) * nu] = step[1 : rows + 1].reshape(rows * ny, nu)
    return g


class CondensedMPC:
    """The MPC QP condensed by hand and solved by DAQP (the fast path).

    Decision vector z = [du_1, .., du_Nc, eps] (3 Nc + 1 entries). Everything that does not change
    between steps (the input-weight and rate-weight Hessians, the cumulative-sum matrix of the input
    bounds) is built once here.
    """

    name = "daqp"

    def __init__(self, settings: QPSettings, primal_tol: float = 1e-9, iter_limit: int = 1000) -> None:
        import daqp  # imported here so that importing agents stays light

        self._daqp = daqp
        self.settings = s = settings
        self.primal_tol = float(primal_tol)
        self.iter_limit = int(iter_limit)
        npred, nc, nu = s.prediction_horizon, s.control_horizon, s.n_u
        # u_{t+j} - u_t = S_j dU; S stacks S_1..S_Np (held after Nc)
        tri = np.tril(np.ones((npred, nc)))
        self._sel = np.kron(tri, np.eye(nu))  # (Np nu, Nc nu)
        self._h_const = 2.0 * (s.input_weight * self._sel.T @ self._sel + s.rate_weight * np.eye(nc * nu))
        self._f_u = 2.0 * s.input_weight * self._sel.T  # times tile(u_t - u_nom)
        self._cum = np.kron(np.tril(np.ones((nc, nc))), np.eye(nu))  # u bounds on u_{t+1..t+Nc}
        self._joint_cum = np.kron(np.tril(np.ones((nc, nc))), JOINT_MATRIX)  # q_{t+j} - q_t
        self._n = n = nc * nu + 1
        m_u, m_y = nc * nu, npred * s.n_y
        n_q = m_u if s.joint_bound is not None else 0
        n_a = nu if s.ddu_max is not None else 0
        self._rows_q = slice(m_u + 2 * m_y, m_u + 2 * m_y + n_q)
        self._rows_a = slice(m_u + 2 * m_y + n_q, m_u + 2 * m_y + n_q + n_a)
        # the parts of H, A and the bounds that do not change between steps
        self._h_template = np.zeros((n, n))
        self._h_template[:-1, :-1] = self._h_const
        self._h_template[-1, -1] = 2.0 * s.slack_weight
        self._a_template = np.zeros((m_u + 2 * m_y + n_q + n_a, n))
        self._a_template[:m_u, :-1] = self._cum
        self._a_template[m_u : m_u + m_y, -1] = 1.0
        self._a_template[m_u + m_y : m_u + 2 * m_y, -1] = -1.0
        if n_q:
            self._a_template[self._rows_q, :-1] = self._joint_cum
        if n_a:  # du_1 (its bounds hold du_0)
            self._a_template[self._rows_a, :nu] = np.eye(nu)
        inf = 1e30
        n_rows = n + len(self._a_template)
        self._upper_template = np.full(n_rows, inf)
        self._lower_template = np.full(n_rows, -inf)
        self._upper_template[:m_u], self._lower_template[:m_u] = s.du_max, -s.du_max
        self._lower_template[m_u] = 0.0  # eps >= 0
        self._sense = np.zeros(n_rows, dtype=np.int32)

    def build(self, d: StepData) -> tuple[np.ndarray, ...]:
        """H, f, A, upper, lower, sense of DAQP's form: min 0.5 z'Hz + f'z, lower <= [z; A z] <= upper."""
        s = self.settings
        npred, nc, ny, nu = s.prediction_horizon, s.control_horizon, s.n_y, s.n_u
        g = (
            forced_response(s, np.asarray(d.A, float), np.asarray(d.B, float))
            if d.G is None
            else np.asarray(d.G, float)
        )
        err = (np.asarray(d.y_free, float) - np.asarray(d.reference, float)).ravel()
        n, m_u, m_y = self._n, nc * nu, npred * ny
        h = self._h_template.copy()
        h[:-1, :-1] += (2.0 * s.output_weight) * (g.T @ g)
        f = np.zeros(n)
        f[:-1] = (2.0 * s.output_weight) * (g.T @ err) + self._f_u @ _u_offset(d, npred).ravel()
        a = self._a_template.copy()
        a[m_u : m_u + m_y, :-1] = g  # y + eps >= y_min
        a[m_u + m_y : m_u + 2 * m_y, :-1] = g  # y - eps <= y_max
        yf = np.asarray(d.y_free, float).ravel()
        upper, lower = self._upper_template.copy(), self._lower_template.copy()
        k = m_u + 1  # after the simple bounds on du and eps
        upper[k : k + m_u] = np.tile(s.u_max - d.u_prev, nc)
        lower[k : k + m_u] = np.tile(s.u_min - d.u_prev, nc)
        k += m_u
        lower[k : k + m_y] = s.y_min - yf
        upper[k + m_y : k + 2 * m_y] = s.y_max - yf
        off = n  # constraint rows of A start after the n simple bounds
        if s.joint_bound is not None:
            q_lo, q_hi = joint_bounds(s, d)
            rows = slice(off + self._rows_q.start, off + self._rows_q.stop)
            upper[rows], lower[rows] = np.tile(q_hi, nc), np.tile(q_lo, nc)
        if s.ddu_max is not None:
            rows = slice(off + self._rows_a.start, off + self._rows_a.stop)
            lo, hi = accel_bounds(s, d)
            upper[rows], lower[rows] = hi, lo
        return h, f, a, upper, lower, self._sense

    def solve(self, d: StepData) -> QPResult:
        """Solve one step; never raises on solver trouble (ok=False and the DAQP exit flag instead)."""
        d.check(self.settings)
        h, f, a, upper, lower, sense = self.build(d)
        x, _, exitflag, info = self._daqp.solve(
            h, f, a, upper, lower, sense, primal_tol=self.primal_tol, iter_limit=self.iter_limit
        )
        ok = exitflag == 1 and x is not None and np.all(np.isfinite(x))
        s = self.settings
        relaxed = False
        if not ok and s.ddu_max is not None:
            # the acceleration bound can contradict the input or joint bounds (a pulley arriving at
            # its bound at speed): drop it for this step rather than fail
            rows = slice(self._n + self._rows_a.start, self._n + self._rows_a.stop)
            upper[rows], lower[rows] = s.du_max, -s.du_max
            x, _, exitflag, info = self._daqp.solve(
                h, f, a, upper, lower, sense, primal_tol=self.primal_tol, iter_limit=self.iter_limit
            )
            ok = exitflag == 1 and x is not None and np.all(np.isfinite(x))
            relaxed = ok
        if not ok:
            return QPResult(np.zeros((s.control_horizon, s.n_u)), 0.0, False, f"daqp exitflag {exitflag}")
        x = np.asarray(x)
        return QPResult(
            moves=x[:-1].reshape(s.control_horizon, s.n_u).copy(),
            slack=float(x[-1]),
            ok=True,
            status="optimal, acceleration bound relaxed" if relaxed else "optimal",
            iterations=int(info.get("iterations", 0)) if isinstance(info, dict) else 0,
        )


# ----------------------------------------------------------------------------- cvxpy, DPP


class CvxpyMPC:
    """The same QP written plainly in cvxpy, built once with Parameters (DPP, asserted).

    Sparse in the outputs: dY (Np x 2) is a variable tied to the moves by the linear recursion, which
    keeps every Parameter multiplying a Variable directly (condensing inside cvxpy would make DPP
    introduce helper variables for G @ dU and was measured slower). Each step only sets Parameter
    values and re-solves with warm start.

    Args:
        settings: horizons, weights and bounds.
        na, nb: lags of the linear model (na = 0, nb = 1 for a static surrogate).
        solver: a cvxpy solver name (CLARABEL: interior point, accurate; OSQP needs tight eps).
        solver_options: passed to ``problem.solve``.
    """

    name = "cvxpy"

    def __init__(
        self,
        settings: QPSettings,
        na: int = 0,
        nb: int = 1,
        solver: str = "CLARABEL",
        solver_options: dict | None = None,
    ) -> None:
        import cvxpy as cp

        if na < 0 or nb < 1:
            raise ValueError(f"CvxpyMPC needs na >= 0 and nb >= 1, got na={na}, nb={nb}")
        self._cp = cp
        self.settings = s = settings
        self.na, self.nb = int(na), int(nb)
        self.solver = solver
        self.solver_options = dict(solver_options or {})
        npred, nc, ny, nu = s.prediction_horizon, s.control_horizon, s.n_y, s.n_u

        self.p_y_free = cp.Parameter((npred, ny), name="y_free")
        self.p_ref = cp.Parameter((npred, ny), name="reference")
        self.p_u_off = cp.Parameter((npred, nu), name="u_prev_minus_target")
        self.p_u_lo = cp.Parameter((1, nu), name="u_min_minus_u_prev")
        self.p_u_hi = cp.Parameter((1, nu), name="u_max_minus_u_prev")
        self.p_q_lo = cp.Parameter((1, nu), name="joint_change_min")
        self.p_q_hi = cp.Parameter((1, nu), name="joint_change_max")
        self.p_a_lo = cp.Parameter(nu, name="first_move_min")
        self.p_a_hi = cp.Parameter(nu, name="first_move_max")
        self.p_A = [cp.Parameter((ny, ny), name=f"A{i + 1}") for i in range(self.na)]
        self.p_B = [cp.Parameter((ny, nu), name=f"B{i}") for i in range(self.nb)]

        self.v_du = cp.Variable((nc, nu), name="du")
        self.v_dy = cp.Variable((npred, ny), name="dy")
        self.v_eps = cp.Variable(nonneg=True, name="eps")

        # u_{t+j} - u_t for j = 1..Np (held after Nc): a constant selection of the cumulative moves
        hold = np.tril(np.ones((npred, nc)))
        du_cum = hold @ self.v_du  # (Np, nu)

        def shifted(expr, k: int):
            """Rows j of expr delayed by k steps (zeros before the start)."""
            if k == 0:
                return expr
            shift = np.eye(npred, k=-k)  # (shift @ X)[j] = X[j - k]
            return shift @ expr

        model = sum(shifted(du_cum, i) @ self.p_B[i].T for i in range(self.nb))
        for i in range(self.na):
            model = model + shifted(self.v_dy, i + 1) @ self.p_A[i].T
        y_pred = self.p_y_free + self.v_dy
        cost = (
            s.output_weight * cp.sum_squares(y_pred - self.p_ref)
            + s.input_weight * cp.sum_squares(du_cum + self.p_u_off)
            + s.rate_weight * cp.sum_squares(self.v_du)
            + s.slack_weight * cp.square(self.v_eps)
        )
        ones_c = np.ones((nc, 1))
        u_cum = np.tril(np.ones((nc, nc))) @ self.v_du
        # |x| <= c written as two inequalities (cp.abs would double the problem)
        constraints = [
            self.v_dy == model,
            self.v_du <= s.du_max,
            self.v_du >= -s.du_max,
            u_cum <= ones_c @ self.p_u_hi,
            u_cum >= ones_c @ self.p_u_lo,
            y_pred <= s.y_max + self.v_eps,
            y_pred >= s.y_min - self.v_eps,
        ]
        if s.joint_bound is not None:
            q_cum = u_cum @ JOINT_MATRIX.T
            constraints += [q_cum <= ones_c @ self.p_q_hi, q_cum >= ones_c @ self.p_q_lo]
        if s.ddu_max is not None:
            constraints += [self.v_du[0] <= self.p_a_hi, self.v_du[0] >= self.p_a_lo]
        self.problem = cp.Problem(cp.Minimize(cost), constraints)
        if not self.problem.is_dpp():
            raise AssertionError("the MPC problem must be DPP (parameters enter affinely)")

    def set_parameters(self, d: StepData) -> None:
        """Copy one step's data into the Parameters."""
        s = self.settings
        d.check(s)
        if d.G is not None:
            raise ValueError("CvxpyMPC takes the model as A and B; a horizon-varying StepData.G needs backend='daqp'")
        if len(d.A) != self.na or len(d.B) != self.nb:
            raise ValueError(f"this CvxpyMPC was built for na={self.na}, nb={self.nb}; got {len(d.A)}, {len(d.B)}")
        self.p_y_free.value = np.asarray(d.y_free, float)
        self.p_ref.value = np.asarray(d.reference, float)
        up = np.asarray(d.u_prev, float)
        self.p_u_off.value = _u_offset(d, s.prediction_horizon)
        self.p_u_lo.value = (s.u_min - up)[None]
        self.p_u_hi.value = (s.u_max - up)[None]
        if s.joint_bound is not None:
            q_lo, q_hi = joint_bounds(s, d)
            self.p_q_lo.value, self.p_q_hi.value = q_lo[None], q_hi[None]
        if s.ddu_max is not None:
            lo, hi = accel_bounds(s, d)
            self.p_a_lo.value, self.p_a_hi.value = lo, hi
        for p, v in zip(self.p_A, d.A, strict=True):
            p.value = np.asarray(v, float)
        for p, v in zip(self.p_B, d.B, strict=True):
            p.value = np.asarray(v, float)

    def solve(self, d: StepData) -> QPResult:
        """Solve one step; solver errors and non-optimal statuses give ok=False, never an exception."""
        cp = self._cp
        self.set_parameters(d)
        s = self.settings
        status = self._solve_once()
        relaxed = False
        if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and s.ddu_max is not None:
            # as CondensedMPC: drop the acceleration bound for this step rather than fail
            self.p_a_lo.value, self.p_a_hi.value = np.full(s.n_u, -s.du_max), np.full(s.n_u, s.du_max)
            status = self._solve_once()
            relaxed = True
        if status.startswith("solver error"):
            return QPResult(np.zeros((s.control_horizon, s.n_u)), 0.0, False, status)
        if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self.v_du.value is None:
            return QPResult(np.zeros((s.control_horizon, s.n_u)), 0.0, False, str(status))
        return QPResult(
            moves=np.array(self.v_du.value),
            slack=float(self.v_eps.value),
            ok=True,
            status=str(status) + (", acceleration bound relaxed" if relaxed else ""),
        )

    def _solve_once(self) -> str:
        cp = self._cp
        try:
            self.problem.solve(solver=self.solver, warm_start=True, **self.solver_options)
        except cp.error.SolverError as exc:
            return f"solver error: {exc}"
        return str(self.problem.status)


JOINT_MATRIX = JOINTS
"""q = JOINT_MATRIX @ (u - u_rest): joint angles from pulley angles when the cables are loaded alike."""


def joint_bounds(s: QPSettings, d: StepData) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on the joint change q_{t+j} - q_t, (3,) each; widened to hold the present q if it
    is already outside (so that the QP stays feasible and may only move back)."""
    q_now = JOINT_MATRIX @ (np.asarray(d.u_prev, float) - np.asarray(d.u_rest, float))
    lo = np.minimum(-s.joint_bound, q_now) - q_now
    hi = np.maximum(s.joint_bound, q_now) - q_now
    return lo, hi


def accel_bounds(s: QPSettings, d: StepData) -> tuple[np.ndarray, np.ndarray]:
    """Bounds (3,) on the first move du_1: within ddu_max of the last applied move du_0."""
    dp = np.clip(np.asarray(d.du_prev, float), -s.du_max, s.du_max)
    return dp - s.ddu_max, dp + s.ddu_max


def _u_offset(d: StepData, npred: int) -> np.ndarray:
    """u_t - u_target for u_{t+1..t+Np}, (Np, 3)."""
    return np.broadcast_to(np.asarray(d.u_prev, float) - np.asarray(d.u_nominal, float), (npred, len(d.u_prev))).copy()


def make_qp(settings: QPSettings, backend: str = "daqp", na: int = 0, nb: int = 1, **kwargs) -> CondensedMPC | CvxpyMPC:
    """The QP solver for ``backend``: "daqp" (hand-condensed, fast) or "cvxpy" (DPP reference)."""
    if backend == "daqp":
        return CondensedMPC(settings, **kwargs)
    if backend == "cvxpy":
        return CvxpyMPC(settings, na=na, nb=nb, **kwargs)
    raise ValueError(f"unknown QP backend {backend!r}; valid: 'daqp', 'cvxpy'")
