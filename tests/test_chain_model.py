"""The rigid chain's equations (cdra_gym.physics.chain) against the mechanics written out here body
by body, at the defaults and far from them, in many poses; and the chain's consumers against it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agents.surrogates.deadband import deadband_step, net_inputs
from cdra_gym.physics import ArmParams, ArmSim, forward_kinematics, gravity_torques, jacobian
from cdra_gym.physics.chain import ArmBodies, Chain, joint_jacobian, tip, tip_jacobian

WORLDS = {
    "defaults": ArmParams(),
    "payload": ArmParams(payload_mass=0.37, link_mass=0.23, link_width=0.07),
    "long": ArmParams(link_length=0.7, payload_mass=0.05, gravity=4.9),
}


def _centres(phi: np.ndarray, bodies: ArmBodies) -> np.ndarray:
    """Each body's centre of gravity (3, 2): the base link along +x, then the links end to end."""
    length, pts, pivot = bodies.length, [], np.array([bodies.length, 0.0])
    for a, r in zip(phi, bodies.reach, strict=True):
        e = np.array([np.cos(a), np.sin(a)])
        pts.append(pivot + r * e)
        pivot = pivot + length * e
    return np.array(pts)


def _mass_matrix(phi: np.ndarray, bodies: ArmBodies) -> np.ndarray:
    """sum over the bodies of m J^T J + I e e^T, J the Jacobian of the body's centre in phi."""
    out = np.diag(bodies.moments)
    for b in range(3):
        jac = np.zeros((2, 3))
        for j in range(b + 1):
            lever = bodies.reach[b] if j == b else bodies.length
            jac[:, j] = lever * np.array([-np.sin(phi[j]), np.cos(phi[j])])
        out = out + bodies.masses[b] * jac.T @ jac
    return out


def _poses(n: int = 12, seed: int = 0) -> np.ndarray:
    return np.cumsum(np.random.default_rng(seed).uniform(-1.0, 1.0, (n, 3)), axis=1)


@pytest.mark.parametrize("world", list(WORLDS))
def test_mass_matrix_is_the_bodies_kinetic_energy(world):
    p = WORLDS[world]
    chain, bodies = Chain.of_arm(p), ArmBodies.of(p)
    for phi in _poses():
        np.testing.assert_allclose(chain.mass_matrix(phi), _mass_matrix(phi, bodies), rtol=1e-12, atol=1e-15)
    # the constant row the plant's kernels take: M_ii, and K_ij of M_ij = K_ij cos(phi_i - phi_j)
    m0 = _mass_matrix(np.zeros(3), bodies)
    np.testing.assert_allclose(chain.metric, [m0[0, 0], m0[1, 1], m0[2, 2], m0[0, 1], m0[0, 2], m0[1, 2]], rtol=1e-12)


@pytest.mark.parametrize("world", list(WORLDS))
def test_centripetal_terms_are_the_christoffel_terms_of_the_mass_matrix(world):
    # h_i = sum_jk (dM_ij/dphi_k - 1/2 dM_jk/dphi_i) w_j w_k, by central differences of the bodies' M
    p = WORLDS[world]
    chain, bodies, eps = Chain.of_arm(p), ArmBodies.of(p), 1e-6
    rng = np.random.default_rng(1)
    for phi in _poses():
        w = rng.normal(0.0, 2.0, 3)
        dm = np.array(
            [(_mass_matrix(phi + eps * e, bodies) - _mass_matrix(phi - eps * e, bodies)) / (2 * eps) for e in np.eye(3)]
        )
        h = np.einsum("kij,j,k->i", dm, w, w) - 0.5 * np.einsum("ijk,j,k->i", dm, w, w)
        np.testing.assert_allclose(chain.centripetal(phi, w), h, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("world", list(WORLDS))
def test_gravity_is_minus_the_gradient_of_the_bodies_height(world):
    p = WORLDS[world]
    chain, bodies, eps = Chain.of_arm(p), ArmBodies.of(p), 1e-6

    def potential(phi: np.ndarray) -> float:
        return p.gravity * float(np.dot(bodies.masses, _centres(phi, bodies)[:, 1]))

    for phi in _poses():
        grad = np.array([(potential(phi + eps * e) - potential(phi - eps * e)) / (2 * eps) for e in np.eye(3)])
        np.testing.assert_allclose(chain.gravity_torques(phi, p.gravity), -grad, rtol=1e-7, atol=1e-9)
        # the kernels' row rounds the same levers its own way
        np.testing.assert_allclose(-np.array(bodies.gravity_row(p.gravity)) * np.cos(phi), -grad, rtol=1e-7, atol=1e-9)
        q = np.diff(phi, prepend=0.0)
        np.testing.assert_array_equal(gravity_torques(q, p), chain.gravity_torques(np.cumsum(q), p.gravity))
    assert p.gravity_torque == pytest.approx(p.gravity * chain.levers[0], rel=1e-15)


@pytest.mark.parametrize("world", list(WORLDS))
def test_the_surrogates_chain_in_link_units_is_the_plants(world):
    p = WORLDS[world]
    m, length = p.link_mass, p.link_length
    unit = Chain.in_link_units(p.link_moment / (m * length**2), p.payload_mass / m)
    plant = Chain.of_arm(p)
    for phi in _poses():
        np.testing.assert_allclose(unit.mass_matrix(phi) * m * length**2, plant.mass_matrix(phi), rtol=1e-12)
    np.testing.assert_allclose(unit.levers * m * length, plant.levers, rtol=1e-12)


@pytest.mark.parametrize("world", list(WORLDS))
def test_the_plants_bodies_and_joint_mass_terms_come_from_the_chain(world):
    p = WORLDS[world]
    bodies = ArmBodies.of(p)
    sim = ArmSim(p)
    built = sorted(sim.space.bodies, key=lambda b: b.position.x)
    assert [b.mass for b in built] == list(bodies.masses)
    assert [b.moment for b in built] == list(bodies.moments)
    assert [b.center_of_gravity.x for b in built] == list(bodies.offsets)
    chain, eps = Chain.of_arm(p), 1e-6
    for qb, qa in [(0.3, -0.7), (-1.0, 1.0), (0.0, 0.2)]:
        mm, d_b, d_a = chain.joint_mass_terms(qb, qa)
        np.testing.assert_allclose(mm, chain.mass_matrix(np.cumsum([0.0, qb, qa])), rtol=1e-14)
        for d, dq in ((d_b, np.array([0.0, eps, 0.0])), (d_a, np.array([0.0, 0.0, eps]))):
            fd = (
                chain.mass_matrix(np.cumsum([0.0, qb, qa]) + np.cumsum(dq))
                - chain.mass_matrix(np.cumsum([0.0, qb, qa]) - np.cumsum(dq))
            ) / (2 * eps)
            np.testing.assert_allclose(d, fd, rtol=1e-6, atol=1e-10)


def test_end_effector_and_its_jacobians():
    p = WORLDS["long"]
    length, eps = p.link_length, 1e-7
    for phi in _poses():
        pts = np.vstack(
            [[0.0, 0.0], [length, 0.0], [length, 0.0] + np.cumsum(length * np.c_[np.cos(phi), np.sin(phi)], axis=0)]
        )
        np.testing.assert_allclose(tip(phi, length), pts[-1], rtol=1e-14)
        fd = np.array([(tip(phi + eps * e, length) - tip(phi - eps * e, length)) / (2 * eps) for e in np.eye(3)]).T
        np.testing.assert_allclose(tip_jacobian(phi, length), fd, rtol=1e-6, atol=1e-9)
        q = np.diff(phi, prepend=0.0)
        fq = np.array(
            [(forward_kinematics(q + eps * e, p) - forward_kinematics(q - eps * e, p)) / (2 * eps) for e in np.eye(3)]
        ).T
        np.testing.assert_allclose(jacobian(q, p), fq, rtol=1e-6, atol=1e-9)
        np.testing.assert_array_equal(jacobian(q, p), joint_jacobian(np.cumsum(q), length))


def test_the_deadband_step_gives_the_same_bits_on_numpy_and_torch():
    rng = np.random.default_rng(3)
    phi, w, u = rng.uniform(-0.8, 0.8, (3, 64, 3))
    w_f = w + rng.normal(0.0, 3.0, (64, 3))
    p = ArmParams(gravity=0.0)
    args = (p.backlash, p.joint_limit, p.control_dt)
    as_np = deadband_step(phi, w_f, u, *args)
    as_torch = deadband_step(*(torch.as_tensor(a) for a in (phi, w_f, u)), *args)
    for a, b in zip(as_np, as_torch, strict=True):
        np.testing.assert_array_equal(a, b.numpy())
    np.testing.assert_array_equal(net_inputs(phi, w, u), net_inputs(*(torch.as_tensor(a) for a in (phi, w, u))).numpy())
    np.testing.assert_array_equal(tip(phi, 0.4), tip(torch.as_tensor(phi), 0.4).numpy())
    # one state at a time, as the surrogate steps: the same bits as the batch
    one = deadband_step(phi[5], w_f[5], u[5], *args)
    for a, b in zip(as_np, one, strict=True):
        np.testing.assert_array_equal(a[5], b)
    # the stops hold, and a link the stops leave alone stays within its deadband
    phi_f, q_p, phi_n, _ = as_np
    assert np.all(np.abs(np.diff(phi_n, prepend=0.0)) <= p.joint_limit + 1e-12)
    free = np.all(np.abs(q_p) < p.joint_limit, axis=1)
    assert free.sum() > 10 and np.all(np.abs(phi_n[free] - u[free]) <= p.backlash / 2 + 1e-12)


def test_the_deadband_surrogates_jacobians_are_its_steps_derivative_by_autograd():
    # the hand-written Jacobians of DeadbandSurrogate against torch's derivative of the same step
    # (net_inputs, the net from its stored weights, deadband_step), free links and engaged ones alike
    from agents.surrogates import load_surrogate

    model = load_surrogate(kind="deadband")
    g = model.net.torch_function()
    args = (model.backlash, model.joint_limit, model.dt)

    def step(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        phi, w = x[:3], x[3:]
        _, _, phi_n, w_n = deadband_step(phi, w + g(net_inputs(phi, w, u)), u, *args)
        return torch.cat([phi_n, w_n])

    rng = np.random.default_rng(4)
    engaged = 0
    for _ in range(20):
        x = np.concatenate([rng.uniform(-0.6, 0.6, 3), rng.normal(0.0, 2.0, 3)])
        u = x[:3] + rng.uniform(-1.0, 1.0, 3) * model.backlash
        x_n, a_mat, b_mat = model.step_and_jacobians(x, u)
        jx, ju = torch.autograd.functional.jacobian(step, (torch.as_tensor(x), torch.as_tensor(u)))
        np.testing.assert_allclose(x_n, step(torch.as_tensor(x), torch.as_tensor(u)).numpy(), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a_mat, jx.numpy(), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(b_mat, ju.numpy(), rtol=1e-9, atol=1e-9)
        engaged += int(np.any(np.abs(x_n[:3] - u) >= model.backlash / 2 - 1e-12))
    assert 3 <= engaged <= 17
