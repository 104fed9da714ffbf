"""Identification of the rigid-chain surrogate (``agents.surrogates.ChainSurrogate``).

Where no cable holds a link and no joint is at its stop, the recorded motion obeys the free chain's
equations (``cdra_gym.physics.chain`` in link units, ``Chain.in_link_units``), which are linear in
the three unknown ratios (inertia, payload, damping): with the measured angles phi_k, the step-mean
speeds omega_k and a_k = (omega_{k+1} - omega_k) / dt (the model's own semi-implicit Euler step),
and F(chain) = M a + h - Q the force the chain needs for a_k (``Chain.inverse_dynamics``),

    F(the bare links)                                            [known]
    + inertia a + payload F(PER_PAYLOAD) + damping D^T D omega = 0

three equations per sample, solved by least squares over the identification records' free samples
(those whose link stays ``margin`` inside its deadband and its stops over both steps).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.surrogates.chain import ChainSurrogate
from agents.sysid.deadband import StateRecord
from cdra_gym.physics import JOINTS, ArmParams
from cdra_gym.physics.chain import Chain

PER_PAYLOAD = Chain(np.ones((3, 3)), np.zeros(3), np.ones(3), 1.0)
"""What one unit of payload adds to the chain in link units (``Chain.in_link_units``: K grows by
payload 1 1^T, the levers by payload 1)."""


def free_samples(records: list[StateRecord], params: ArmParams, margin: float = 0.01) -> tuple[np.ndarray, ...]:
    """(phi, omega, a) (n, 3) each at the samples k where every link is free over steps k and k+1:
    |u - phi| <= backlash/2 - margin and |q| <= joint_limit - margin at k, k+1 and k+2."""
    half, lim, dt = params.backlash / 2 - margin, params.joint_limit - margin, params.control_dt
    out: list[list[np.ndarray]] = [[], [], []]
    for u, _, x in records:
        phi, w = x[:, :3], x[:, 3:]
        inside = np.all(np.abs(u - phi) <= half, axis=1) & np.all(np.abs(phi @ JOINTS.T) <= lim, axis=1)
        ok = inside[:-2] & inside[1:-1] & inside[2:]
        ok[0] = False  # sample 0 is the rest state, its speed is not a step mean
        k = np.flatnonzero(ok)
        out[0].append(phi[k])
        out[1].append(w[k])
        out[2].append((w[k + 1] - w[k]) / dt)
    return tuple(np.vstack(v) for v in out)


def fit_chain(
    params: ArmParams, records: list[StateRecord], margin: float = 0.01
) -> tuple[ChainSurrogate, dict[str, Any]]:
    """The chain model of ``params``' geometry with inertia, payload and damping fitted to the free
    samples of ``records`` (least squares, each clipped to its physical range); also the fit's
    figures: samples used, residual RMS, and the ratios the plant has by construction."""
    phi, w, a = free_samples(records, params, margin)
    if len(phi) < 10:
        raise ValueError(f"only {len(phi)} samples with every link free: the data cannot identify the chain")
    g = params.gravity / params.link_length
    known = Chain.in_link_units(0.0, 0.0).inverse_dynamics(phi, w, a, g)
    cols = np.stack(
        [a, PER_PAYLOAD.inverse_dynamics(phi, w, a, g), w @ (JOINTS.T @ JOINTS).T], axis=-1
    )  # (n, 3 equations, 3 unknowns)
    lhs, rhs = cols.reshape(-1, 3), -known.reshape(-1)
    scale = np.linalg.norm(lhs, axis=0)
    scale[scale == 0] = 1.0
    theta = np.linalg.lstsq(lhs / scale, rhs, rcond=None)[0] / scale
    fitted = {
        "inertia": max(float(theta[0]), 1e-3),
        "payload": max(float(theta[1]), 0.0),
        "damping": max(float(theta[2]), 0.0),
    }
    resid = lhs @ np.array([fitted[k] for k in ChainSurrogate.PARAMETERS]) - rhs
    model = ChainSurrogate.for_params(fitted, params)
    info = {
        "method": "least squares on the free chain's equations",
        "free_samples": int(len(phi)),
        "margin": margin,
        "least_squares": dict(zip(ChainSurrogate.PARAMETERS, map(float, theta), strict=True)),
        "fitted": fitted,
        "by_construction": ChainSurrogate.physical_parameters(params),
        "residual_rms": float(np.sqrt(np.mean(resid**2))),
        "known_rms": float(np.sqrt(np.mean(rhs**2))),
    }
    return model, info


def chain_free_run(model: ChainSurrogate, records: list[StateRecord]) -> np.ndarray:
    """The model's end effector along each whole record from its rest state, stacked (sum T, 2)."""
    shortest = min(len(r[0]) for r in records)
    if all(len(r[0]) == shortest for r in records):  # one batch
        x0 = np.array([r[2][0] for r in records])
        u = np.array([r[0][1:] for r in records])
        return model.simulate(x0, u).reshape(-1, 2)
    return np.vstack([model.simulate(r[2][0], r[0][1:]) for r in records])
