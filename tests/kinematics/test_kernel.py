"""The compiled damped-least-squares loop of the arm chains' IK (``rpo_framework.kinematics``)."""

import numpy as np

from rpo_framework.kinematics import arm_chain, batched_dls


def _pose_errors(chain, q, T):
    Tq = chain.fk(q)[0]
    dp = np.linalg.norm(Tq[:, :3, 3] - T[..., :3, 3], axis=-1)
    R = np.einsum("...ji,...jk->...ik", Tq[:, :3, :3], T[..., :3, :3])
    ang = np.arccos(np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1, 1))
    return dp, ang


def test_converged_rows_reach_the_target_within_the_limits():
    chain = arm_chain("right")
    rng = np.random.default_rng(0)
    q_true = chain.lib_q[rng.choice(len(chain.lib_q), 5, replace=False)]
    for q0 in q_true:
        T = chain.fk(q0[None])[0][0]
        seeds = np.vstack([q0 + rng.normal(0, 0.05, 7), chain.nearest_seeds(T, 8)])
        q, done = batched_dls(chain.O, chain.base, chain.tip, chain.lower, chain.upper, T, seeds, 46, 6,
                       0.005, 1e-4, 1e-3, 0.8)
        assert done[0], "a seed 0.05 rad away converges"
        dp, ang = _pose_errors(chain, q[done], T)
        assert np.all(dp < 1e-4) and np.all(ang < 1e-3)
        assert np.all(q >= chain.lower - 1e-12) and np.all(q <= chain.upper + 1e-12)


def test_an_unreachable_target_converges_nowhere():
    chain = arm_chain("right")
    T = np.eye(4)
    T[:3, 3] = [3.0, 0.0, 0.5]  # metres beyond the arm's reach
    q, done = batched_dls(chain.O, chain.base, chain.tip, chain.lower, chain.upper, T, chain.lib_q[:6], 25, 25,
                   0.005, 1e-4, 1e-3, 0.8)
    assert not done.any()


def test_one_chain_and_target_per_row_matches_separate_solves():
    chains = [arm_chain("left"), arm_chain("right")]
    rng = np.random.default_rng(1)
    qs = np.stack([c.lib_q[rng.integers(len(c.lib_q))] for c in chains])
    T = np.stack([c.fk(q[None])[0][0] for c, q in zip(chains, qs)])
    seeds = qs + rng.normal(0, 0.05, qs.shape)
    stack = lambda name: np.stack([getattr(c, name) for c in chains])  # noqa: E731
    q, done = batched_dls(stack("O"), stack("base"), stack("tip"), stack("lower"), stack("upper"), T, seeds, 25, 25,
                   0.005, 1e-4, 1e-3, 0.8)
    assert done.all()
    for i, c in enumerate(chains):
        qi, di = batched_dls(c.O, c.base, c.tip, c.lower, c.upper, T[i], seeds[i:i + 1], 25, 25, 0.005, 1e-4, 1e-3, 0.8)
        assert di[0]
        np.testing.assert_allclose(q[i], qi[0], atol=1e-12)
