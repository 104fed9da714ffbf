"""The paper's surrogates (section 2.3): the static net y = f(u) and the NARX model around it."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from agents.surrogates.nets import TanhNet, as_inputs


class StaticSurrogate:
    """y = f(u): pulley angles (3,) rad -> end effector (2,) m, 3 -> H tanh -> 2 with mapminmax.

    Args:
        net: the weights and scalings (``TanhNet`` with n_in 3 and n_out 2).
        metadata: the JSON metadata (arm_params, metrics, ...), kept as ``self.metadata``.
    """

    kind = "static"

    def __init__(self, net: TanhNet, metadata: dict[str, Any] | None = None) -> None:
        if (net.n_in, net.n_out) != (3, 2):
            raise ValueError(f"a static surrogate maps 3 -> 2, got {net.n_in} -> {net.n_out}")
        self.net = net
        self.metadata = dict(metadata or {})

    @property
    def hidden(self) -> int:
        return self.net.hidden

    def predict(self, u: np.ndarray) -> np.ndarray:
        """End-effector position (m): u (3,) -> (2,), or (N, 3) -> (N, 2)."""
        arr, _ = as_inputs(u, 3, "u")
        return self.net(arr)

    def jacobian(self, u: np.ndarray) -> np.ndarray:
        """dy/du (m/rad) at u (3,): shape (2, 3); for u (N, 3), (N, 2, 3). Analytic."""
        arr, single = as_inputs(u, 3, "u")
        return self.net.value_and_jacobian(arr)[1] if single else self.net.jacobians(arr)

    def state_dict(self) -> dict[str, np.ndarray]:
        return self.net.state_dict("")

    def architecture(self) -> dict[str, Any]:
        return {"type": "mlp 3-H-2 tanh, mapminmax in and out", "n_in": 3, "hidden": self.hidden, "n_out": 2}

    @classmethod
    def from_state_dict(cls, sd: Mapping[str, np.ndarray], metadata: dict[str, Any]) -> StaticSurrogate:
        arch = metadata["architecture"]
        return cls(TanhNet.from_state_dict(sd, "", (3, int(arch["hidden"]), 2)), metadata)


# ---------------------------------------------------------------------------------------- dynamic
class DynamicSurrogate:
    """NARX around a static net: y_{k+1} = s(u_{k+1}) + g(r_k..r_{k-na+1}, u_{k+1}, du_{k+1}..).

    ``y_hist`` (na, 2) holds y_{k-na+1}..y_k and ``u_hist`` (nb, 3) holds u_{k-nb+2}..u_{k+1}, newest
    last: ``u_hist[-1]`` is the pulley angle at the instant of the predicted y_{k+1} (the command of
    the step being predicted, after the rate limit) and ``u_hist[-2]`` the one at y_k. nb >= na + 1
    so that every residual r_j = y_j - s(u_j) in the history has its u_j. The residual net g sees
    the residuals, the newest u and the nb - 1 newest input increments.

    Args:
        static: the inner static net s (3 -> 2).
        residual: the residual net g, n_in = 2 na + 3 + 3 (nb - 1), n_out 2.
        na, nb: output and input history lengths.
        metadata: the JSON metadata, kept as ``self.metadata``.
    """

    kind = "dynamic"

    def __init__(self, static: TanhNet, residual: TanhNet, na: int, nb: int, metadata: dict | None = None) -> None:
        if na < 1 or nb < na + 1:
            raise ValueError(f"need na >= 1 and nb >= na + 1, got na={na}, nb={nb}")
        if (static.n_in, static.n_out) != (3, 2):
            raise ValueError("the inner static net must map 3 -> 2")
        n_in = 2 * na + 3 + 3 * (nb - 1)
        if (residual.n_in, residual.n_out) != (n_in, 2):
            raise ValueError(
                f"residual net must map {n_in} -> 2 for na={na}, nb={nb}, got {residual.n_in} -> {residual.n_out}"
            )
        self.static, self.residual, self.na, self.nb = static, residual, int(na), int(nb)
        self.metadata = dict(metadata or {})

    # -------------------------------------------------------------------- features
    def _check(self, y_hist: np.ndarray, u_hist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        y = np.asarray(y_hist, dtype=float)
        u = np.asarray(u_hist, dtype=float)
        if y.shape != (self.na, 2):
            raise ValueError(f"y_hist must have shape ({self.na}, 2) (newest last), got {y.shape}")
        if u.shape != (self.nb, 3):
            raise ValueError(f"u_hist must have shape ({self.nb}, 3) (newest last), got {u.shape}")
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(u))):
            raise ValueError("y_hist and u_hist must be finite")
        return y, u

    def _features(self, y: np.ndarray, u: np.ndarray, s_hist: np.ndarray) -> np.ndarray:
        r = y - s_hist  # residuals at the instants of y_hist
        du = np.diff(u, axis=0)
        return np.concatenate([r.ravel(), u[-1], du.ravel()])

    def step(self, y_hist: np.ndarray, u_hist: np.ndarray) -> np.ndarray:
        """y_{k+1} (m), shape (2,), from y_hist (na, 2) and u_hist (nb, 3), newest last."""
        y, u = self._check(y_hist, u_hist)
        s_all = self.static(u[-self.na - 1 :])  # s(u_{k-na+1}) .. s(u_{k+1})
        return s_all[-1] + self.residual(self._features(y, u, s_all[:-1]))

    def jacobians(self, y_hist: np.ndarray, u_hist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """d y_{k+1} / d y_hist.ravel() (2, 2 na) and d y_{k+1} / d u_hist.ravel() (2, 3 nb)."""
        y, u = self._check(y_hist, u_hist)
        na, nb = self.na, self.nb
        s_vals, s_jacs = zip(*(self.static.value_and_jacobian(x) for x in u[-na - 1 :]), strict=True)
        s_vals = np.array(s_vals)
        _, g_jac = self.residual.value_and_jacobian(self._features(y, u, s_vals[:-1]))
        g_r, g_u = g_jac[:, : 2 * na], g_jac[:, 2 * na : 2 * na + 3]
        g_du = g_jac[:, 2 * na + 3 :]
        jy = g_r.copy()
        ju = np.zeros((2, 3 * nb))
        # du_j = u_j - u_{j-1}: row j of diff(u) adds +1 on u[j+1] and -1 on u[j]
        for j in range(nb - 1):
            blk = g_du[:, 3 * j : 3 * j + 3]
            ju[:, 3 * (j + 1) : 3 * (j + 2)] += blk
            ju[:, 3 * j : 3 * (j + 1)] -= blk
        ju[:, 3 * (nb - 1) :] += g_u + s_jacs[-1]
        # r_i = y_i - s(u_i) for the na residuals, whose u sit at u_hist[nb-na-1 .. nb-2]
        for i in range(na):
            col = nb - na - 1 + i
            ju[:, 3 * col : 3 * col + 3] -= g_r[:, 2 * i : 2 * i + 2] @ s_jacs[i]
        return jy, ju

    def simulate(self, y0_hist: np.ndarray, u_seq: np.ndarray, u0_hist: np.ndarray | None = None) -> np.ndarray:
        """Free run (the model fed its own outputs): y_1..y_N (N, 2) in m.

        Args:
            y0_hist: (na, 2) measured outputs up to y_0, newest last.
            u_seq: (N, 3) pulley angles u_1..u_N, one per step to simulate.
            u0_hist: (nb - 1, 3) pulley angles up to u_0, newest last; default: u_seq[0] repeated
                (the arm at rest before the sequence).
        """
        y = np.array(y0_hist, dtype=float)
        u_seq = np.atleast_2d(as_inputs(u_seq, 3, "u_seq")[0])
        if u0_hist is None:
            u0_hist = np.repeat(u_seq[:1], self.nb - 1, axis=0)
        u_all = np.vstack([np.asarray(u0_hist, dtype=float).reshape(self.nb - 1, 3), u_seq])
        s_all = self.static(u_all)
        r = y - s_all[self.nb - 1 - self.na : self.nb - 1] if y.shape == (self.na, 2) else None
        if r is None:
            raise ValueError(f"y0_hist must have shape ({self.na}, 2), got {y.shape}")
        out = np.empty((len(u_seq), 2))
        g = self.residual
        for k in range(len(u_seq)):
            uh = u_all[k : k + self.nb]
            r_next = g(np.concatenate([r.ravel(), uh[-1], np.diff(uh, axis=0).ravel()]))
            out[k] = s_all[k + self.nb - 1] + r_next
            r = np.vstack([r[1:], r_next])
        return out

    def state_dict(self) -> dict[str, np.ndarray]:
        return {**self.static.state_dict("static."), **self.residual.state_dict("residual.")}

    def architecture(self) -> dict[str, Any]:
        return {
            "type": "narx-residual: y[k+1] = s(u[k+1]) + g(r[k-na+1..k], u[k+1], du[k-nb+3..k+1])",
            "na": self.na,
            "nb": self.nb,
            "static_hidden": self.static.hidden,
            "residual_n_in": self.residual.n_in,
            "residual_hidden": self.residual.hidden,
        }

    @classmethod
    def from_state_dict(cls, sd: Mapping[str, np.ndarray], metadata: dict[str, Any]) -> DynamicSurrogate:
        arch = metadata["architecture"]
        na, nb = int(arch["na"]), int(arch["nb"])
        static = TanhNet.from_state_dict(sd, "static.", (3, int(arch["static_hidden"]), 2))
        n_in = 2 * na + 3 + 3 * (nb - 1)
        residual = TanhNet.from_state_dict(sd, "residual.", (n_in, int(arch["residual_hidden"]), 2))
        return cls(static, residual, na, nb, metadata)
