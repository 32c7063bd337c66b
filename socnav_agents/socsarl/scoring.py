"""Network S's forward pass in NumPy, for action-selection time.

Scoring 80 candidate tracklets is a 16-step GRU over a (80, 4) batch followed by a small
fully connected stack: in torch, operator dispatch dominates (about 1 ms on one thread); in
NumPy the same maths costs a fraction of that. :class:`NumpySocialScorer` re-exports the
module's weights (and its fixed input scale) whenever a parameter or a buffer changed (an online
retrain), so
it always computes exactly the module's current eval-mode function; a test checks it against
:meth:`SocialModule.score`.

The module also holds the geometric terms of the combination-rule ablation (see
docs/results.md "SOCSARL-OL: the combination rule on the social metrics"): where the
candidates' predicted robot points lie against the observed humans walked on at constant
velocity (:func:`predicted_robot_points`, :func:`predicted_human_points`), whether a human is
near them (:func:`humans_within`, the gate of ``social_gate_radius_m``), and Kirby's
personal-space cost of each candidate's predicted points (:func:`path_personal_space`, the
term of ``personal_space_weight``). They read only the observation.
"""

from __future__ import annotations

import numpy as np
from torch import nn

from socnav_agents.social.network import SocialModule
from socnav_agents.social.tracklets import (
    OBSERVED_POINTS,
    heading_rotation,
    normalize,
    rotate_tracklets,
)
from socnav_envs.core.social_metrics import (
    MIN_FRONT_SIGMA_M,
    STANDING_SPEED_MPS,
    personal_space_cost,
)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (np.tanh(0.5 * x) + 1.0)  # overflow-free


class NumpySocialScorer:
    """Eval-mode S(T) of a :class:`SocialModule` in NumPy (float32).

    Args:
        module: the module to mirror (read, never modified).
    """

    def __init__(self, module: SocialModule) -> None:
        self.module = module
        self._key: tuple | None = None
        self._tensor_list: list | None = None

    def _tensors(self) -> list:
        """The module's parameters and buffers, listed once: retraining and ``load_state_dict``
        change them in place (their ``_version``), the key below sees that; listing them anew
        at every call cost a third of the scorer's time."""
        if self._tensor_list is None:
            self._tensor_list = list(self.module.parameters()) + list(self.module.buffers())
        return self._tensor_list

    def _refresh(self) -> None:
        tensors = self._tensors()
        key = tuple(t._version for t in tensors) + tuple(t.data_ptr() for t in tensors)
        if key == self._key:
            return
        gru = self.module.gru
        # The module divides its input by ``input_scale`` before the GRU (SocialModule.logits);
        # folded into the first layer's input weights: (x / s) @ W.T == x @ (W.T / s[:, None]).
        scale = self.module.input_scale.detach().numpy().astype(np.float32)
        self._gru_weights = []
        for layer in range(gru.num_layers):
            w_ih = getattr(gru, f"weight_ih_l{layer}").detach().numpy().T.copy()
            if layer == 0:
                w_ih = w_ih / scale[:, None]
            w_hh = getattr(gru, f"weight_hh_l{layer}").detach().numpy().T.copy()
            b_ih = getattr(gru, f"bias_ih_l{layer}").detach().numpy().copy()
            b_hh = getattr(gru, f"bias_hh_l{layer}").detach().numpy().copy()
            self._gru_weights.append((w_ih, w_hh, b_ih, b_hh))
        self._head = []
        for m in self.module.head:
            if isinstance(m, nn.Linear):
                w = m.weight.detach().numpy().T.copy()
                self._head.append(("linear", w, m.bias.detach().numpy().copy()))
            elif isinstance(m, nn.BatchNorm1d):
                scale = m.weight.detach().numpy() / np.sqrt(m.running_var.numpy() + m.eps)
                shift = m.bias.detach().numpy() - m.running_mean.numpy() * scale
                self._head.append(("affine", scale.astype(np.float32), shift.astype(np.float32)))
            elif isinstance(m, nn.ReLU):
                self._head.append(("relu", None, None))
            else:
                raise TypeError(f"NumpySocialScorer does not know head layer {type(m).__name__}")
        self._key = key

    def _run_gru(self, seq: np.ndarray, h0: list[np.ndarray] | None) -> tuple[np.ndarray, list]:
        """Run the GRU stack over ``seq`` (B, L, 4) from hidden states ``h0`` (per layer)."""
        b, length, _ = seq.shape
        finals = []
        for layer, (w_ih, w_hh, b_ih, b_hh) in enumerate(self._gru_weights):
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
                # The reset and update gates in one sigmoid over their 2·hidden columns (the
                # same element-wise float32 operations as one sigmoid each).
                rz = _sigmoid(gi[:, : 2 * hidden] + gh[:, : 2 * hidden])
                r, z = rz[:, :hidden], rz[:, hidden:]
                n = np.tanh(gi[:, 2 * hidden :] + r * gh[:, 2 * hidden :])
                h = (1.0 - z) * n + z * h
                outputs[:, t] = h
            finals.append(h)
            seq = outputs
        return seq, finals

    def _head_forward(self, out: np.ndarray) -> np.ndarray:
        for kind, a, c in self._head:
            if kind == "linear":
                out = out @ a + c
            elif kind == "affine":
                out = out * a + c
            else:
                out = np.maximum(out, 0.0)
        return _sigmoid(out[:, 0]).astype(np.float32)

    def probabilities(self, tracklets: np.ndarray) -> np.ndarray:
        """(B, L, 4) raw tracklets → (B,) float32 probabilities (normalised here)."""
        self._refresh()
        x = normalize(np.asarray(tracklets, dtype=np.float64))
        if self.module.config.rotation == "heading":
            x = rotate_tracklets(x, *heading_rotation(x))
        _, finals = self._run_gru(x.astype(np.float32), None)
        return self._head_forward(finals[-1])

    def candidate_probabilities(self, prefix: np.ndarray, suffixes: np.ndarray) -> np.ndarray:
        """Probabilities of tracklets that share their first points, computed once.

        The candidate tracklets of one robot state share the 11 observed points (and so, after
        normalisation to the first point, the whole GRU state after them): the GRU runs over
        the shared ``prefix`` once and over each candidate's ``suffix`` from there. Equal to
        :meth:`probabilities` of ``concatenate([prefix, suffix])`` up to float rounding.

        Args:
            prefix: (P, 4) shared first points (world frame).
            suffixes: (A, S, 4) the remaining points of each candidate (world frame).
        """
        self._refresh()
        prefix = np.asarray(prefix, dtype=np.float64)
        origin = prefix[0, :2]
        pre = prefix.copy()
        pre[:, :2] -= origin
        suf = np.array(suffixes, dtype=np.float64)
        suf[..., :2] -= origin
        if self.module.config.rotation == "heading":
            # The heading comes from the observed points, which the prefix holds.
            if len(pre) < OBSERVED_POINTS:
                raise ValueError(
                    f"rotation='heading' needs the {OBSERVED_POINTS} observed points in the "
                    f"prefix, got {len(pre)}"
                )
            cos, sin = heading_rotation(pre)
            pre = rotate_tracklets(pre, cos, sin)
            suf = rotate_tracklets(suf, cos, sin)
        _, h0 = self._run_gru(pre[None].astype(np.float32), None)
        _, finals = self._run_gru(suf.astype(np.float32), h0)
        return self._head_forward(finals[-1])

    def _output(self, p: np.ndarray) -> np.ndarray:
        return np.round(p) if self.module.config.output == "binary" else p

    def score(self, tracklets: np.ndarray) -> np.ndarray:
        """S(T) in the module's output mode: probabilities or the rounded 0/1 class."""
        return self._output(self.probabilities(tracklets))

    def score_candidates(self, prefix: np.ndarray, suffixes: np.ndarray) -> np.ndarray:
        """:meth:`candidate_probabilities` in the module's output mode."""
        return self._output(self.candidate_probabilities(prefix, suffixes))


# ---------------------------------------------------------------------- geometric terms
def predicted_robot_points(
    robot_xy: np.ndarray, velocities: np.ndarray, points: int, dt: float
) -> np.ndarray:
    """(A, points, 2) robot positions after 1..points steps at each candidate velocity.

    The same points as the predicted part of the candidate tracklet T(a) (the point reached
    by a, then the same velocity extrapolated), from the observed position ``robot_xy`` (2,).
    """
    steps = np.arange(1, points + 1, dtype=np.float64) * dt
    v = np.asarray(velocities, dtype=np.float64)
    return np.asarray(robot_xy, dtype=np.float64)[None, None, :] + steps[None, :, None] * v[:, None]


def predicted_human_points(humans: np.ndarray, points: int, dt: float) -> np.ndarray:
    """(points, N, 2) positions of the observed humans (N, 5) walked on at their observed
    velocity for 1..points steps (constant velocity: what the observation holds)."""
    h = np.asarray(humans, dtype=np.float64)
    steps = np.arange(1, points + 1, dtype=np.float64) * dt
    return h[None, :, 0:2] + steps[:, None, None] * h[None, :, 2:4]


def humans_within(
    robot_xy: np.ndarray,
    velocities: np.ndarray,
    humans: np.ndarray,
    mask: np.ndarray,
    radius_m: float,
    points: int,
    dt: float,
) -> bool:
    """Whether a real human is within ``radius_m`` (centre distance) of the robot now, or of
    some candidate's predicted point at the same future step (humans at constant velocity).

    Args:
        robot_xy: (2,) robot position (m).
        velocities: (A, 2) candidate robot velocities (m/s).
        humans: (N, 5) observed humans (px, py, vx, vy, radius).
        mask: (N,) real humans.
        radius_m: the gate's radius (m).
        points: predicted steps (the tracklet's predicted points).
        dt: step (s).
    """
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return False
    h = np.asarray(humans, dtype=np.float64)[mask]
    now = np.hypot(*(h[:, 0:2] - np.asarray(robot_xy, dtype=np.float64)).T)
    if np.any(now <= radius_m):
        return True
    if len(velocities) == 0:
        return False
    robot = predicted_robot_points(robot_xy, velocities, points, dt)  # (A, P, 2)
    future = predicted_human_points(h, points, dt)  # (P, N, 2)
    d = np.linalg.norm(robot[:, :, None, :] - future[None], axis=-1)  # (A, P, N)
    return bool(np.any(d <= radius_m))


def path_personal_space(
    robot_xy: np.ndarray,
    velocities: np.ndarray,
    humans: np.ndarray,
    mask: np.ndarray,
    points: int,
    dt: float,
) -> np.ndarray:
    """(A,) the largest personal-space cost of each candidate's predicted robot points.

    ``max_{k, i} c(r_k(a) − h_ik)`` over the predicted steps k = 1..points and the real humans
    i, with c Kirby's asymmetric Gaussian of the benchmark's ``personal_space_cost``
    (:func:`socnav_envs.core.social_metrics.personal_space_cost`: σ_front = max(2 v, 0.5 m)
    along the human's heading, half behind, 2/3 to the sides), the humans walked on at their
    observed velocity and heading along it. A standing human (speed below
    :data:`~socnav_envs.core.social_metrics.STANDING_SPEED_MPS`) shows no heading in the
    observation: its cost is the front Gaussian all round, exp(−d²/(2 · 0.5²)). 0 without
    real humans; in [0, 1].
    """
    mask = np.asarray(mask, dtype=bool)
    a = len(velocities)
    if a == 0 or not mask.any():
        return np.zeros(a)
    h = np.asarray(humans, dtype=np.float64)[mask]
    robot = predicted_robot_points(robot_xy, velocities, points, dt)  # (A, P, 2)
    future = predicted_human_points(h, points, dt)  # (P, N, 2)
    rel = robot[:, :, None, :] - future[None]  # (A, P, N, 2)
    speed = np.hypot(h[:, 2], h[:, 3])
    heading = np.arctan2(h[:, 3], h[:, 2])
    cost = personal_space_cost(rel, np.broadcast_to(heading, rel.shape[:-1]), speed)
    standing = speed < STANDING_SPEED_MPS
    if standing.any():
        d2 = np.sum(rel * rel, axis=-1)
        round_cost = np.exp(-d2 / (2.0 * MIN_FRONT_SIGMA_M**2))
        cost = np.where(standing[None, None, :], round_cost, cost)
    return cost.max(axis=(1, 2))
