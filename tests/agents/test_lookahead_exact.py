"""The lookahead's speed rewrites compute exactly what the plain NumPy code computed.

Each rewrite is checked against the code it replaced, written out here, bit for bit (or, for
a check that only decides, on the same decisions), on hand-built edge cases and random inputs.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from socnav_agents.sarl import dense_jit
from socnav_agents.sarl.joint_jit import candidate_joint_states
from socnav_agents.sarl.value_policy import (
    STATE_TOLERANCE,
    ObservationMismatchError,
    ValueNetwork,
    check_observations,
)
from socnav_envs.observations import JOINT_DIM, SELF_DIM, joint_state, robot_rows


def _two_pass(h: np.ndarray, bias: np.ndarray) -> np.ndarray:
    out = h.copy()
    with np.errstate(over="ignore", invalid="ignore"):
        out += bias
    np.maximum(out, 0.0, out=out)
    return out


EDGE_VALUES = np.array(
    [0.0, -0.0, 1.0, -1.0, np.nan, np.inf, -np.inf, 1e-45, -1e-45, 3e38, -3e38], np.float32
)


def test_bias_relu_is_numpys_add_then_maximum_bit_for_bit():
    # Every edge value against every edge bias: signed zeros (-0 + -0 = -0 -> +0), NaN kept,
    # infinities, subnormals, overflow to inf.
    h = np.repeat(EDGE_VALUES[:, None], len(EDGE_VALUES), axis=1)
    bias = EDGE_VALUES.copy()
    got = h.copy()
    dense_jit.bias_relu(got, bias)
    assert got.tobytes() == _two_pass(h, bias).tobytes()
    assert np.signbit(got[1, 1]) == np.False_  # -0.0 + -0.0 -> +0.0, as np.maximum gives
    assert np.isnan(got[4, 0]) and got[5, 6] != got[5, 6]  # NaN stays; inf + -inf is NaN
    rng = np.random.default_rng(3)
    for rows, k in [(560, 200), (80, 150), (1, 1), (13, 7)]:
        h = rng.normal(size=(rows, k)).astype(np.float32)
        bias = rng.normal(size=k).astype(np.float32)
        got = h.copy()
        dense_jit.bias_relu(got, bias)
        assert got.tobytes() == _two_pass(h, bias).tobytes()


def test_add_rows_relu_is_numpys_broadcast_add_then_maximum():
    rng = np.random.default_rng(4)
    h = rng.normal(size=(6, 5, 11)).astype(np.float32)
    h[0, :, :] = EDGE_VALUES
    row = rng.normal(size=(6, 11)).astype(np.float32)
    row[1] = EDGE_VALUES
    want = h.copy()
    want += row[:, None]
    np.maximum(want, 0.0, out=want)
    got = h.copy()
    dense_jit.add_rows_relu(got, row)
    assert got.tobytes() == want.tobytes()


def _reference_forward(net: ValueNetwork, states: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """numpy_forward as it was before its element-wise steps were compiled."""

    def dense(h, layers, relu_last):
        for i, (w, bias) in enumerate(layers):
            h = h @ w
            h += bias
            if i < len(layers) - 1 or relu_last:
                np.maximum(h, 0.0, out=h)
        return h

    layers = net._numpy_layers()
    b, n, _ = states.shape
    e = dense(states.reshape(b * n, JOINT_DIM), layers["mlp1"], relu_last=True)
    *mlp2_hidden, (w2, b2) = layers["mlp2"]
    g = dense(e, mlp2_hidden, relu_last=True)
    d = e.shape[-1]
    maskf = mask.astype(np.float32)
    count = np.maximum(maskf.sum(1, keepdims=True), 1.0)
    e_m = np.matmul(maskf[:, None, :], e.reshape(b, n, d))[:, 0] / count
    attention = layers["attention"]
    a_w, a_b = attention[0]
    hidden = (e @ a_w[:d]).reshape(b, n, -1)
    hidden += (e_m @ a_w[d:] + a_b)[:, None]
    if len(attention) > 1:
        np.maximum(hidden, 0.0, out=hidden)
        hidden = dense(hidden.reshape(b * n, -1), attention[1:-1], relu_last=True)
        hidden = hidden @ attention[-1][0]
    scores = np.where(mask, hidden.reshape(b, n), -np.inf)
    top = np.max(scores, axis=1, keepdims=True)
    top[~np.isfinite(top)] = 0.0
    ex = np.exp(scores - top)
    weights = (ex / np.maximum(ex.sum(1, keepdims=True), 1e-30)).astype(np.float32)
    pooled = np.matmul(weights[:, None, :], g.reshape(b, n, -1))[:, 0]
    c = pooled @ w2 + b2 * mask.any(axis=1, keepdims=True)
    z = np.concatenate([states[:, 0, :SELF_DIM], c], axis=1)
    return dense(z, layers["mlp3"], relu_last=False)[:, 0]


@pytest.mark.parametrize(
    "net_arch",
    [{}, {"mlp2_dims": (50,), "attention_dims": (1,)}, {"attention_dims": (64, 32, 16, 1)}],
)
def test_numpy_forward_is_the_two_pass_forward_bit_for_bit(net_arch):
    torch.manual_seed(1)
    net = ValueNetwork(**net_arch)
    rng = np.random.default_rng(5)
    for b, n in [(80, 7), (160, 10), (3, 1), (81, 4)]:
        states = rng.normal(size=(b, n, JOINT_DIM)).astype(np.float32)
        mask = rng.random((b, n)) < 0.7
        mask[0] = False  # a row with no human at all
        got = net.numpy_forward(states, mask)
        assert got.dtype == np.float32
        assert got.tobytes() == _reference_forward(net, states, mask).tobytes()


def _state(robot):
    return {
        "robot": np.asarray(robot, np.float32),
        "humans": np.zeros((2, 4), np.float32),
        "shown": np.zeros(2, bool),
    }


def _batch(robot):
    return {
        "robot": np.array([[*robot, 0.3, 5.0, 5.0, 1.0, 0.0]], np.float64),
        "humans": np.zeros((1, 2, 5)),
        "mask": np.zeros((1, 2), bool),
    }


def _allclose_decides(obs_robot, env_robot) -> bool:
    obs32 = np.asarray(obs_robot, np.float64).astype(np.float32)
    return bool(np.allclose(obs32, _state(env_robot)["robot"], rtol=0.0, atol=STATE_TOLERANCE))


_TOL32 = np.float32(STATE_TOLERANCE)


@pytest.mark.parametrize(
    ("env_x", "accepted"),
    [
        (0.0, True),
        (9e-5, True),
        (float(_TOL32), True),  # exactly the float32 tolerance away
        (float(np.nextafter(_TOL32, np.float32(1.0))), False),  # one float32 step beyond it
        (np.inf, False),
        (np.nan, False),
    ],
)
def test_the_robot_check_decides_as_allclose(env_x, accepted):
    obs = [0.0, 2.0, 0.5, -0.5]
    env = [env_x, 2.0, 0.5, -0.5]
    assert _allclose_decides(obs, env) == accepted
    if accepted:
        check_observations(_batch(obs), [_state(env)])
    else:
        with pytest.raises(ObservationMismatchError, match="has the robot at"):
            check_observations(_batch(obs), [_state(env)])


def _stacked_joint_state(robot, next_pos, vel, heading, humans, mask, holonomic):
    """What the lookahead computed before: the B x A robot rows stacked, each observation's
    humans and mask repeated over its candidates, then joint_state."""
    b, a = heading.shape
    n = humans.shape[1]
    nxt = {
        "robot": robot_rows(next_pos, vel, heading, robot[:, None]).reshape(b * a, 9),
        "humans": np.broadcast_to(humans[:, None], (b, a, n, 5)).reshape(b * a, n, 5),
        "mask": np.broadcast_to(mask[:, None], (b, a, n)).reshape(b * a, n),
    }
    return joint_state(nxt, holonomic=holonomic)


def test_candidate_joint_states_are_joint_state_of_the_stacked_rows_bit_for_bit():
    rng = np.random.default_rng(6)
    for trial in range(60):
        b, n, a = int(rng.integers(1, 4)), int(rng.integers(1, 11)), 80
        robot = rng.normal(size=(b, 9)) * rng.choice([1.0, 10.0, 100.0])
        robot[:, 4] = np.abs(robot[:, 4])
        table = rng.normal(size=(a, 2))
        # A batch's candidate velocities are the action table broadcast (stride 0), as
        # SarlPolicy.candidate_velocities hands them out, or stacked per robot (unicycle).
        vel = np.broadcast_to(table, (b, a, 2)) if trial % 2 else rng.normal(size=(b, a, 2))
        heading = rng.normal(size=(b, a)) * 3.0
        next_pos = robot[:, None, 0:2] + vel * 0.25
        next_pos[0, 0] = robot[0, 5:7]  # a candidate that lands on the goal: d_g = 0
        humans = rng.normal(size=(b, n, 5)) * rng.choice([1.0, 10.0])
        humans[..., 2:4][rng.random((b, n)) < 0.2] = -0.0
        mask = rng.random((b, n)) < 0.75
        for holonomic in (True, False):
            got = candidate_joint_states(robot, next_pos, vel, heading, humans, mask, holonomic)
            want = _stacked_joint_state(robot, next_pos, vel, heading, humans, mask, holonomic)
            assert got[0].shape == want[0].shape == (b * a, n, JOINT_DIM)
            assert got[0].tobytes() == want[0].tobytes()
            np.testing.assert_array_equal(got[1], want[1])
    # Hand-checked: a robot at the origin heading for (0, 2) (the rotated frame's x axis is
    # the world's y axis), one human at (1, 1) moving (0, 1) and a padded slot.
    robot = np.array([[0.0, 0.0, 0.0, 1.0, 0.3, 0.0, 2.0, 1.0, 0.0]])
    humans = np.array([[[1.0, 1.0, 0.0, 1.0, 0.2], [5.0, 5.0, 1.0, 1.0, 0.4]]])
    vel = np.array([[[0.0, 1.0]]])
    got, mask = candidate_joint_states(
        robot, np.zeros((1, 1, 2)), vel, np.zeros((1, 1)), humans, np.array([[True, False]]), True
    )
    np.testing.assert_allclose(
        got[0, 0], [2, 1, 0, 0.3, 1, 0, 1, -1, 1, 0, 0.2, np.sqrt(2), 0.5], atol=1e-7
    )
    np.testing.assert_array_equal(got[0, 1, 6:], 0.0)
    np.testing.assert_array_equal(got[0, 1, :6], got[0, 0, :6])
    np.testing.assert_array_equal(mask, [[True, False]])


@pytest.mark.parametrize(
    ("noise", "offset", "accepted"),
    [
        (0.0, 0.0, True),
        (0.0, float(_TOL32), True),  # exactly the float32 tolerance
        (0.0, float(np.nextafter(_TOL32, np.float32(1.0))), False),
        (0.01, 0.05, True),  # within 8 sigma of the sensor noise
        (0.01, 0.2, False),
    ],
)
def test_the_human_check_accepts_exactly_within_the_tolerance(noise, offset, accepted):
    batch = _batch([0.0, 0.0, 0.0, 0.0])
    batch["humans"][0, 0] = [offset, 1.0, 0.0, 0.0, 0.3]  # px off by ``offset``
    batch["mask"][0, 0] = True
    state = _state([0.0, 0.0, 0.0, 0.0])
    state["humans"][0] = [0.0, 1.0, 0.0, 0.0]
    state["shown"][0] = True
    state["noise"] = (noise, noise)
    tol = STATE_TOLERANCE + 8.0 * noise
    assert (np.abs(np.float32(offset)) <= tol) == accepted  # the rule, in float32
    if accepted:
        check_observations(batch, [state])
    else:
        with pytest.raises(ObservationMismatchError, match="has human slot 0"):
            check_observations(batch, [state])


def test_social_scorer_gru_is_the_gate_by_gate_gru_bit_for_bit():
    """S's NumPy GRU computes the reset and update gates in one sigmoid; the GRU as it was
    (one sigmoid per gate) gives the same bits, from zero and from given hidden states."""
    from socnav_agents.social.network import SocialModule, SocialModuleConfig
    from socnav_agents.socsarl.scoring import NumpySocialScorer, _sigmoid

    torch.manual_seed(2)
    scorer = NumpySocialScorer(SocialModule(SocialModuleConfig(num_layers=2)).eval())
    scorer._refresh()

    def gate_by_gate(seq, h0):
        b, length, _ = seq.shape
        finals = []
        for layer, (w_ih, w_hh, b_ih, b_hh) in enumerate(scorer._gru_weights):
            hidden = w_hh.shape[0]
            gates_in = (seq.reshape(b * length, -1) @ w_ih + b_ih).reshape(b, length, -1)
            h = (
                np.zeros((b, hidden), dtype=np.float32)
                if h0 is None
                else np.broadcast_to(h0[layer], (b, hidden))
            )
            outputs = np.empty((b, length, hidden), dtype=np.float32)
            for t in range(length):
                gi = gates_in[:, t]
                gh = h @ w_hh + b_hh
                r = _sigmoid(gi[:, :hidden] + gh[:, :hidden])
                z = _sigmoid(gi[:, hidden : 2 * hidden] + gh[:, hidden : 2 * hidden])
                n = np.tanh(gi[:, 2 * hidden :] + r * gh[:, 2 * hidden :])
                h = (1.0 - z) * n + z * h
                outputs[:, t] = h
            finals.append(h)
            seq = outputs
        return seq, finals

    rng = np.random.default_rng(7)
    for b in (1, 7, 80):
        seq = (rng.normal(size=(b, 16, 4)) * 3.0).astype(np.float32)
        h0 = [rng.normal(size=(1, 16)).astype(np.float32) for _ in range(2)]
        for start in (None, h0):
            got_seq, got = scorer._run_gru(seq, start)
            want_seq, want = gate_by_gate(seq, start)
            assert got_seq.tobytes() == want_seq.tobytes()
            assert all(g.tobytes() == w.tobytes() for g, w in zip(got, want))
