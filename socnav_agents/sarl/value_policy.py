"""SARL's value network and its one-step-lookahead policy (the paper's bottom layer).

The lookahead reuses the env's own code, so the two cannot drift apart: candidate velocities
from :class:`~socnav_envs.core.kinematics.RobotKinematics`, the minimum edge distance over the
step from :func:`~socnav_envs.core.metrics.min_distance_over_step`, the reward from
:func:`~socnav_envs.rewards.step_rewards` (the env's reward type) and the joint state of
:func:`~socnav_envs.observations.joint_state` (for all candidates at once by
:func:`~socnav_agents.sarl.joint_jit.candidate_joint_states`, the same bits). All B x A
candidates of a batch of B observations go through the value network in one forward pass of
shape (B·A, N, 13).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from torch import nn

from socnav_agents.common.blas import one_blas_thread, rescan_blas_libraries
from socnav_agents.common.optim import OPTIMIZERS as OPTIMIZERS  # re-exported (sarl.py)
from socnav_agents.common.optim import check_optimizer, make_optimizer
from socnav_agents.common.preprocessing import parse_observation
from socnav_envs.core.kinematics import RobotKinematics
from socnav_envs.core.metrics import min_distance_over_step
from socnav_envs.core.progress import goal_reached
from socnav_envs.observations import JOINT_DIM, SELF_DIM, joint_state
from socnav_envs.rewards import REWARDS, StepEvents, step_rewards

SGD_MOMENTUM = 0.9
"""Momentum of SARL's ``"sgd"`` (RL and imitation), the reference CrowdNav's; S's is 0."""


def mlp(sizes: list[int], last_relu: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 or last_relu:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class ValueNetwork(nn.Module):
    """SARL with attention: V(joint state) -> (batch, 1).

    ``e_i = MLP1(rh_i)`` (13 → 200 → 100, ReLU after each), ``h_i = MLP2(e_i)`` (100 → 100 →
    50), ``e_m`` = masked mean of ``e_i``, ``α_i = ATT([e_i, e_m])`` (200 → 100 → 100 → 1),
    ``w`` = softmax of α over real humans, ``c = Σ w_i h_i``, ``V = MLP3([self, c])``
    (56 → 150 → 100 → 100 → 1). With no human at all (mask all zero) ``c = 0``.

    Args:
        mlp1_dims: hidden sizes of MLP1, the per-human embedding (reference values).
        mlp2_dims: hidden sizes of MLP2, the interaction feature h_i.
        attention_dims: hidden sizes of the attention score network ATT.
        mlp3_dims: hidden sizes of MLP3, the value head.
    """

    def __init__(
        self,
        mlp1_dims: tuple[int, ...] = (200, 100),
        mlp2_dims: tuple[int, ...] = (100, 50),
        attention_dims: tuple[int, ...] = (100, 100, 1),
        mlp3_dims: tuple[int, ...] = (150, 100, 100, 1),
    ) -> None:
        super().__init__()
        self.mlp1 = mlp([JOINT_DIM, *mlp1_dims], last_relu=True)
        self.mlp2 = mlp([mlp1_dims[-1], *mlp2_dims], last_relu=False)
        self.attention = mlp([2 * mlp1_dims[-1], *attention_dims], last_relu=False)
        self.mlp3 = mlp([SELF_DIM + mlp2_dims[-1], *mlp3_dims], last_relu=False)
        self.last_weights: th.Tensor | None = None

    def forward(self, states: th.Tensor, mask: th.Tensor | None = None) -> th.Tensor:
        """``states`` float (B, N, 13), ``mask`` bool (B, N) (default: all real) -> (B, 1)."""
        if states.dim() != 3 or states.shape[-1] != JOINT_DIM:
            raise ValueError(
                "value_net takes joint states of shape (batch, humans, 13); "
                f"got {tuple(states.shape)}"
            )
        b, n, _ = states.shape
        if mask is None:
            mask = th.ones(b, n, dtype=th.bool, device=states.device)
        maskf = mask.to(states.dtype).unsqueeze(-1)  # (B, N, 1)
        e = self.mlp1(states)  # (B, N, 100)
        h = self.mlp2(e)  # (B, N, 50)
        count = maskf.sum(1).clamp(min=1.0)  # (B, 1)
        e_m = (e * maskf).sum(1) / count  # (B, 100)
        # ATT's first layer on [e_i, e_m] = W_e e_i + W_m e_m: the e_m half once per state.
        first = self.attention[0]
        d = e.shape[-1]
        hidden = th.nn.functional.linear(e, first.weight[:, :d], first.bias)
        hidden = hidden + th.nn.functional.linear(e_m, first.weight[:, d:]).unsqueeze(1)
        scores = self.attention[2:](th.relu(hidden)).squeeze(-1)  # (B, N)
        scores = scores.masked_fill(~mask, float("-inf"))
        any_human = mask.any(dim=1, keepdim=True)
        scores = th.where(any_human, scores, th.zeros_like(scores))
        weights = th.softmax(scores, dim=1) * maskf.squeeze(-1)
        self.last_weights = weights.detach()
        c = th.bmm(weights.unsqueeze(1), h).squeeze(1)  # (B, 50)
        return self.mlp3(th.cat([states[:, 0, :SELF_DIM], c], dim=-1))

    def _numpy_layers(self) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
        """(W^T, b) float32 pairs per block, re-exported whenever a parameter changed in place."""
        params = self.__dict__.get("_np_params")
        if params is None:
            params = self.__dict__["_np_params"] = list(self.parameters())
        key = tuple(p._version for p in params) + tuple(p.data_ptr() for p in params)
        if self.__dict__.get("_np_key") != key:
            self._np_layers = {
                name: [
                    (m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy())
                    for m in seq
                    if isinstance(m, nn.Linear)
                ]
                for name, seq in (
                    ("mlp1", self.mlp1),
                    ("mlp2", self.mlp2),
                    ("attention", self.attention),
                    ("mlp3", self.mlp3),
                )
            }
            self.__dict__["_np_key"] = key
        return self._np_layers

    def numpy_forward(self, states: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """The same function as :meth:`forward` in NumPy, for inference (B, N, 13) -> (B,).

        The lookahead calls this: for its small matrices NumPy's BLAS call costs less than
        torch's dispatch. Two exact rewrites save work: MLP2's last layer is linear and the
        attention weights sum to one, so it runs once on ``Σ w_i h_i`` instead of once per
        human; ATT's last bias shifts every score equally, which the softmax ignores. A test
        checks it against :meth:`forward`.
        """
        layers = self._numpy_layers()
        b, n, _ = states.shape
        e = _dense(states.reshape(b * n, JOINT_DIM), layers["mlp1"], relu_last=True)
        *mlp2_hidden, (w2, b2) = layers["mlp2"]
        g = _dense(e, mlp2_hidden, relu_last=True)
        d = e.shape[-1]
        maskf = mask.astype(np.float32)
        count = np.maximum(maskf.sum(1, keepdims=True), 1.0)
        e_m = np.matmul(maskf[:, None, :], e.reshape(b, n, d))[:, 0] / count
        attention = layers["attention"]
        a_w, a_b = attention[0]
        hidden = (e @ a_w[:d]).reshape(b, n, -1)
        if len(attention) > 1:
            _jit().add_rows_relu(hidden, e_m @ a_w[d:] + a_b)
            hidden = _dense(hidden.reshape(b * n, -1), attention[1:-1], relu_last=True)
            hidden = hidden @ attention[-1][0]
        else:
            hidden += (e_m @ a_w[d:] + a_b)[:, None]
        scores = np.where(mask, hidden.reshape(b, n), -np.inf)
        top = np.max(scores, axis=1, keepdims=True)
        top[~np.isfinite(top)] = 0.0
        ex = np.exp(scores - top)
        weights = (ex / np.maximum(ex.sum(1, keepdims=True), 1e-30)).astype(np.float32, copy=False)
        pooled = np.matmul(weights[:, None, :], g.reshape(b, n, -1))[:, 0]
        c = pooled @ w2 + b2 * mask.any(axis=1, keepdims=True)
        z = np.concatenate([states[:, 0, :SELF_DIM], c], axis=1)
        return _dense(z, layers["mlp3"], relu_last=False)[:, 0]


def _dense(h: np.ndarray, layers: list[tuple[np.ndarray, np.ndarray]], relu_last: bool):
    """Linear layers with ReLU between them (and after the last one if ``relu_last``); the
    bias and ReLU of a hidden layer in one compiled pass (:mod:`socnav_agents.sarl.dense_jit`:
    the same float32 operations as ``h += b; np.maximum(h, 0, out=h)``, bit for bit)."""
    last = len(layers) - 1
    for i, (w, bias) in enumerate(layers):
        h = h @ w
        if i < last or relu_last:
            _jit().bias_relu(h, bias)
        else:
            h += bias
    return h


_DENSE_JIT: list[Any] = []


def _jit() -> Any:
    """The lookahead's compiled steps (:mod:`~socnav_agents.sarl.dense_jit`'s kernels and
    :func:`~socnav_agents.sarl.joint_jit.candidate_joint_states`), imported with numba on
    first use (``import socnav_agents`` does not import numba); their first calls load SciPy's
    BLAS too, so :func:`one_blas_thread` looks again."""
    if not _DENSE_JIT:
        from socnav_agents.sarl import dense_jit, joint_jit

        dense_jit.warm_up()
        joint_jit.warm_up()
        rescan_blas_libraries()
        _DENSE_JIT.append(
            SimpleNamespace(
                bias_relu=dense_jit.bias_relu,
                add_rows_relu=dense_jit.add_rows_relu,
                candidate_joint_states=joint_jit.candidate_joint_states,
            )
        )
    return _DENSE_JIT[0]


def drop_padded_slots(humans: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Human rows (B, N, ...) and mask (B, N) without the slots that are padding in every row
    (the observation holds up to N humans; an episode has fewer). The lookahead's rewards and
    V are functions of the real humans only, so nothing changes but the cost, which then
    follows the real humans. With no real human at all, one slot is kept."""
    keep = mask.any(axis=0)
    if keep.all():
        return humans, mask
    if not keep.any():
        keep[0] = True
    return humans[:, keep], mask[:, keep]


class ObservationMismatchError(ValueError):
    """A privileged (``query_env``) lookahead was given an observation that does not come from
    the current state of the env it queries (it would move another crowd)."""


#: How far (m, m/s) an observation's robot or human row may be from the env's world row, in
#: float32: both are the same float64 state rounded to float32, so any real difference is a
#: different state (another episode or step), not rounding.
STATE_TOLERANCE = 1e-4
_TOLERANCE_F32 = np.float32(STATE_TOLERANCE)
#: With sensor noise of σ, a shown human's row may be this many σ off the world's as well
#: (P(|N(0, σ²)| > 8σ) ≈ 1e-15: no real observation is refused).
NOISE_SIGMAS = 8.0


def query_states(env: Any, count: int) -> list[dict[str, Any]]:
    """``count`` states (:meth:`SocNavEnv.query_state`), one per observation, from ``env``: a
    single env (``count`` 1, wrappers allowed), the native vector env
    (:class:`~socnav_envs.envs.vector.SocNavVectorEnv`, ``gymnasium.make_vec(...,
    vectorization_mode="vector_entry_point")``), a gymnasium ``SyncVectorEnv`` /
    ``AsyncVectorEnv`` or an SB3 ``VecEnv`` of socnav envs (``count`` = its ``num_envs``).

    An env with ``human_step_velocities`` but no ``query_state`` (a recorded state, a stub)
    gives the velocities alone, and its observations go unchecked.

    Raises:
        ValueError: another number of observations than the env has worlds.
    """
    base = getattr(env, "unwrapped", env)
    if hasattr(base, "query_states"):  # the native vector env
        rows, n = base.query_states(), base.num_envs
    elif hasattr(env, "env_method") and hasattr(env, "num_envs"):  # an SB3 VecEnv
        rows, n = env.env_method("query_state"), env.num_envs
    elif hasattr(env, "call") and hasattr(env, "num_envs"):  # a gymnasium vector env
        rows, n = list(env.call("query_state")), env.num_envs
    else:
        if count != 1:
            raise ValueError(f"a single env can only look ahead one observation, got {count}")
        if hasattr(base, "query_state"):
            return [base.query_state()]
        return [{"velocities": base.human_step_velocities()}]
    if count != n:
        raise ValueError(
            f"query_env=True looks ahead one observation per env: got {count} observations "
            f"for a vector env of {n}"
        )
    return list(rows)


def check_observations(batch: dict[str, np.ndarray], states: list[dict[str, Any]]) -> None:
    """Check that observation i of ``batch`` (parsed) shows ``states[i]``, the current state of
    the env a privileged lookahead queries: the robot's position and velocity, which slots hold
    a human, and those humans' positions and velocities, in float32 within
    :data:`STATE_TOLERANCE` (plus :data:`NOISE_SIGMAS` σ of the env's sensor noise). A few
    comparisons per observation.

    Raises:
        ObservationMismatchError: an observation of another state (another env, episode or
            step), naming the first difference and how to pass the right env.
    """
    for i, state in enumerate(states):
        if "robot" not in state:
            continue
        where = f"observation {i}" if len(states) > 1 else "the observation"
        robot = np.asarray(batch["robot"][i, 0:4], dtype=np.float32)
        env_robot = state["robot"]
        problem = None
        # |a - b| <= float32(tol) everywhere implies np.allclose(a, b, 0, tol) (finite b, and
        # float32(tol) <= tol): the common case costs one subtraction; any other goes to
        # allclose, which decides.
        near = (np.abs(robot - env_robot) <= _TOLERANCE_F32).all()
        if not (near or np.allclose(robot, env_robot, rtol=0.0, atol=STATE_TOLERANCE)):
            problem = (
                f"{where} has the robot at ({robot[0]:.3f}, {robot[1]:.3f}) m moving "
                f"({robot[2]:.3f}, {robot[3]:.3f}) m/s, the env at ({state['robot'][0]:.3f}, "
                f"{state['robot'][1]:.3f}) m moving ({state['robot'][2]:.3f}, "
                f"{state['robot'][3]:.3f}) m/s"
            )
        else:
            mask = np.asarray(batch["mask"][i]).astype(bool, copy=False)
            shown = np.asarray(state["shown"], dtype=bool)
            if mask.shape != shown.shape or not (mask == shown).all():
                problem = (
                    f"{where} holds humans in the slots {np.flatnonzero(mask).tolist()} of "
                    f"{mask.size}, the env's observation in {np.flatnonzero(shown).tolist()} "
                    f"of {shown.size}"
                )
            else:
                sigma_p, sigma_v = state.get("noise", (0.0, 0.0))
                rows = np.asarray(batch["humans"][i][mask, 0:4], dtype=np.float32)
                off = np.abs(rows - state["humans"][mask])
                tol_p = STATE_TOLERANCE + NOISE_SIGMAS * sigma_p
                tol_v = STATE_TOLERANCE + NOISE_SIGMAS * sigma_v
                # Every |difference| within the smaller tolerance, in off's dtype (as NumPy
                # compares an array with a Python float), passes both comparisons below.
                if off.size == 0 or off.max() <= off.dtype.type(min(tol_p, tol_v)):
                    continue
                bad = (off[:, 0:2] > tol_p).any(axis=1) | (off[:, 2:4] > tol_v).any(axis=1)
                if bad.any():
                    k = int(np.flatnonzero(mask)[np.argmax(bad)])
                    row, env_row = batch["humans"][i][k], state["humans"][k]
                    problem = (
                        f"{where} has human slot {k} at ({row[0]:.3f}, {row[1]:.3f}) m moving "
                        f"({row[2]:.3f}, {row[3]:.3f}) m/s, the env at ({env_row[0]:.3f}, "
                        f"{env_row[1]:.3f}) m moving ({env_row[2]:.3f}, {env_row[3]:.3f}) m/s"
                    )
        if problem is not None:
            raise ObservationMismatchError(
                "this SARL is privileged (query_env=True: its lookahead moves the humans of the "
                "env it queries) and the observation does not come from that env's current "
                f"state: {problem}. Pass the env that produced the observation: "
                "predict(obs, env=that_env), model.set_env(that_env) or "
                "load_pretrained('sarl', env=that_env); evaluate_policy_metrics(model, env) "
                "passes it. SB3's evaluate_policy and EvalCallback call predict without env: "
                "give them a model bound to the evaluation env, or an observation-only one "
                "(load_pretrained('sarl-obs'))"
            )


@dataclass
class Lookahead:
    """Everything the one-step lookahead computed for B observations x A candidate actions.

    Attributes:
        actions: (A,) candidate action indices.
        velocities: (B, A, 2) candidate robot velocities (world frame, m/s).
        next_positions: (B, A, 2) robot position after the step.
        rewards: (B, A) R(s, a) (the env's reward function, of the policy's reward type).
        terminal: (B, A) collision or goal reached (no bootstrap).
        values: (B, A) V(s'_a).
        discounts: (B,) γ^(Δt·v_pref).
        q_values: (B, A) R + discount · V · (1 − terminal).
    """

    actions: np.ndarray
    velocities: np.ndarray
    next_positions: np.ndarray
    rewards: np.ndarray
    terminal: np.ndarray
    values: np.ndarray
    discounts: np.ndarray
    q_values: np.ndarray


class SarlPolicy(BasePolicy):
    """Value network plus one-step lookahead over every discrete action.

    Args:
        observation_space: the env's observation space.
        action_space: the env's action space (``Discrete``).
        lr_schedule: SB3 learning-rate schedule (builds ``self.optimizer``).
        gamma: discount per second at v_pref (the step discount is γ^(Δt·v_pref)).
        time_step_s: Δt of the lookahead (the env's).
        kinematics: ``"holonomic"`` (80 actions) or ``"unicycle"`` (81).
        v_pref_mps: robot preferred speed (the action table's scale).
        unicycle_max_rotation_rad: unicycle rotation bound.
        reward: the env's reward type (``"paper"`` or ``"crowdnav"``).
        discomfort_dist_m: the env's d_c.
        query_env: move the humans at the velocities their policies in the env choose for the
            coming step (``SocNavEnv.human_step_velocities``, CrowdNav's ``query_env``) instead
            of at their current ones (constant velocity); the caller passes ``env``.
        optimizer: ``"rmsprop"`` (paper), ``"sgd"`` (reference, momentum 0.9) or ``"adam"``.
        net_arch: keyword arguments of :class:`ValueNetwork`.
        motion_model: the crowd motion model's configuration (a
            :class:`~socnav_agents.sarl.motion_model.MotionModelConfig` or its dict): the
            observation-only lookahead moves the humans at the velocities it predicts from the
            observations instead of at their observed ones. ``None``: constant
            velocity. Not with ``query_env``.
        motion_online: update the motion model online from the episode's observations (else
            frozen at its offline initialisation).
        inference: the lookahead's forward pass: ``"numpy"`` (default; for these small
            matrices it has less dispatch overhead than torch, see
            ``docs/benchmarks/sarl_predict.md``; it runs with one BLAS thread,
            :func:`~socnav_agents.common.blas.one_blas_thread`) or ``"torch"`` (honours
            ``torch.set_num_threads``). Both compute the same function
            (to float32 rounding); training's gradient steps always run in torch.
    """

    @property
    def information(self) -> str:
        """``"privileged"`` with ``query_env`` (the env's own human policies), else
        ``"observations"`` (the benchmark's mark)."""
        return "privileged" if self.query_env else "observations"

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Any = None,
        gamma: float = 0.9,
        time_step_s: float = 0.25,
        kinematics: str = "holonomic",
        v_pref_mps: float = 1.0,
        unicycle_max_rotation_rad: float = math.pi / 4,
        reward: str = "paper",
        discomfort_dist_m: float = 0.2,
        query_env: bool = False,
        optimizer: str = "rmsprop",
        net_arch: dict[str, Any] | None = None,
        inference: str = "numpy",
        motion_model: Any = None,
        motion_online: bool = True,
    ) -> None:
        super().__init__(observation_space, action_space)
        if inference not in ("torch", "numpy"):
            raise ValueError(f"inference={inference!r} is not valid; allowed: 'torch', 'numpy'")
        self.inference = inference
        if reward not in REWARDS:
            raise ValueError(f"reward={reward!r} is not valid; allowed: {sorted(REWARDS)}")
        check_optimizer(optimizer)
        self.gamma = float(gamma)
        self.time_step_s = float(time_step_s)
        self.kinematics_name = kinematics
        self.v_pref_mps = float(v_pref_mps)
        self.unicycle_max_rotation_rad = float(unicycle_max_rotation_rad)
        self.reward = reward
        self.discomfort_dist_m = float(discomfort_dist_m)
        self.query_env = bool(query_env)
        if not isinstance(motion_online, bool):
            raise ValueError(f"motion_online={motion_online!r} must be True or False")
        self.motion_online = motion_online
        self.motion_model = None
        self.motion_model_config = None
        if motion_model is not None:
            if self.query_env:
                raise ValueError(
                    "motion_model is the observation-only lookahead's crowd model; with "
                    "query_env=True the lookahead reads the env's own human policies (pass one "
                    "or the other)"
                )
            from socnav_agents.sarl.motion_model import CrowdMotionModel, MotionModelConfig

            config = (
                motion_model
                if isinstance(motion_model, MotionModelConfig)
                else MotionModelConfig.from_dict(motion_model)
            )
            if not math.isclose(config.time_step_s, self.time_step_s):
                raise ValueError(
                    f"motion_model.time_step_s={config.time_step_s!r} differs from the "
                    f"lookahead's time_step_s={self.time_step_s!r}"
                )
            self.motion_model_config = config.to_dict()
            self.motion_model = CrowdMotionModel(config, online=motion_online)
        self.optimizer_name = optimizer
        self.net_arch = dict(net_arch or {})
        self.kinematics = RobotKinematics(
            kinematics, "discrete", v_pref_mps, time_step_s, unicycle_max_rotation_rad
        )
        self.num_actions = self.kinematics.num_discrete_actions
        if isinstance(action_space, spaces.Discrete) and action_space.n != self.num_actions:
            raise ValueError(
                f"action space Discrete({action_space.n}) does not match the {kinematics} robot's "
                f"{self.num_actions} discrete actions"
            )
        self.holonomic = kinematics == "holonomic"
        self._table = self.kinematics.all_discrete_velocities(0.0)
        for array in self._table:
            array.flags.writeable = False  # handed out as views by candidate_velocities
        self.value_net = ValueNetwork(**self.net_arch)
        self.target_net = ValueNetwork(**self.net_arch)
        self.target_net.load_state_dict(self.value_net.state_dict())
        self.target_net.requires_grad_(False)
        self.lr_schedule = lr_schedule
        self.optimizer = self.make_optimizer(optimizer, lr_schedule(1.0) if lr_schedule else 1e-3)

    def make_optimizer(self, name: str, lr: float) -> th.optim.Optimizer:
        """A fresh optimizer ``name`` (a key of :data:`OPTIMIZERS`) over the value network, as
        SARL builds it for RL and for imitation (``"sgd"`` with momentum :data:`SGD_MOMENTUM`)."""
        return make_optimizer(name, self.value_net.parameters(), lr=lr, sgd_momentum=SGD_MOMENTUM)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            gamma=self.gamma,
            time_step_s=self.time_step_s,
            kinematics=self.kinematics_name,
            v_pref_mps=self.v_pref_mps,
            unicycle_max_rotation_rad=self.unicycle_max_rotation_rad,
            reward=self.reward,
            discomfort_dist_m=self.discomfort_dist_m,
            query_env=self.query_env,
            optimizer=self.optimizer_name,
            net_arch=self.net_arch,
            inference=self.inference,
            lr_schedule=self.lr_schedule,
            motion_model=self.motion_model_config,
            motion_online=self.motion_online,
        )
        return data

    def reset(self) -> None:
        """Start a new episode: the motion model's history and online scores are dropped
        (nothing else in the lookahead carries over steps)."""
        if self.motion_model is not None:
            self.motion_model.reset()

    # ------------------------------------------------------------------ values of states
    def state_values(self, obs: Any, target: bool = False) -> np.ndarray:
        """V of each observation (any layout, batched or not) -> float64 (B,)."""
        batch, _ = parse_observation(obs)
        states, mask = joint_state(batch, holonomic=self.holonomic)
        net = self.target_net if target else self.value_net
        with th.no_grad():
            return net(th.from_numpy(states), th.from_numpy(mask)).squeeze(-1).double().numpy()

    # ------------------------------------------------------------------ the lookahead
    def candidate_velocities(self, robot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Velocities (B, A, 2) and headings (B, A) of every action from robots (B, 9)."""
        b = robot.shape[0]
        if self.holonomic:
            vel, head = self._table
            if b == 1:  # the common single observation: views, no broadcast_to machinery
                return vel[None], head[None]
            return np.broadcast_to(vel, (b, *vel.shape)), np.broadcast_to(head, (b, len(head)))
        pairs = [self.kinematics.all_discrete_velocities(float(h)) for h in robot[:, 8]]
        return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])

    def lookahead(self, obs: Any, env: Any = None) -> Lookahead:
        """Evaluate every candidate action of every observation (one value-net forward pass).

        Args:
            obs: an observation or a batch of them (either layout).
            env: with ``query_env=True``: the env (or ``VecEnv``, one env per observation)
                that produced ``obs``; its humans' velocities for the coming step move them.
        """
        return self._lookahead(parse_observation(obs)[0], env)

    def lookahead_batch(self, batch: dict[str, np.ndarray], env: Any = None) -> Lookahead:
        """:meth:`lookahead` of a batch that
        :func:`~socnav_agents.common.preprocessing.parse_observation` already checked (the
        ``batch`` it returns), for a caller that parsed the observation itself (SOCSARL's
        ``predict``): the same result, without checking the observation twice."""
        return self._lookahead(batch, env)

    def _lookahead(self, batch: dict[str, np.ndarray], env: Any = None) -> Lookahead:
        robot = batch["robot"]
        humans = batch["humans"]
        if self.query_env:  # the humans' coming velocities ride along as two more columns
            humans = np.concatenate([humans, self._human_step_velocities(env, batch)], axis=-1)
        humans, mask = drop_padded_slots(humans, batch["mask"])
        b, n = mask.shape
        a = self.num_actions
        dt = self.time_step_s
        vel, heading = self.candidate_velocities(robot)  # (B, A, 2), (B, A)
        pos = robot[:, None, 0:2]
        next_pos = pos + vel * dt
        hpos, hrad = humans[..., 0:2], humans[..., 4]
        margin = None
        if self.query_env:
            hvel = humans[..., 5:7]
        elif self.motion_model is not None:
            full = self.motion_model.step(batch).astype(humans.dtype)
            hvel = drop_padded_slots(full, batch["mask"])[0]
            margin = self.motion_model.last_margin_m[:, None]  # (B, 1)
        else:
            hvel = humans[..., 2:4]
        # Edge-to-edge minimum distance over the step, robot at v_a, humans at hvel.
        centre = min_distance_over_step(
            pos[:, :, None, :], vel[:, :, None, :], hpos[:, None], hvel[:, None], dt
        )  # (B, A, N)
        edge = centre - robot[:, 4, None, None] - hrad[:, None, :]
        edge = np.where(mask[:, None, :], edge, np.inf)
        d_min = edge.min(axis=2) if n else np.full((b, a), np.inf)
        to_goal = robot[:, None, 5:7] - next_pos
        reached = goal_reached(np.hypot(to_goal[..., 0], to_goal[..., 1]), robot[:, 4, None])
        collision = d_min < 0
        if margin is not None and margin.any():
            # With a motion model, a candidate that passes within its margin counts as a
            # collision, unless every candidate of that observation does (then the margin
            # would leave no choice, and the real overlaps decide).
            near = d_min < margin
            collision = np.where(near.all(axis=1, keepdims=True), collision, near)
        # Straight-line ratio of the segment is unknown to a Markov policy: 1 (the best).
        events = StepEvents(
            collision=collision,
            reached_goal=reached,
            min_distance_m=d_min,
            segment_ratio=1.0,
            discomfort_dist_m=self.discomfort_dist_m,
            time_step_s=dt,
        )
        rewards = step_rewards(self.reward, events)
        nxt_humans = humans[..., :5].copy()
        nxt_humans[..., 0:2] = hpos + hvel * dt
        nxt_humans[..., 2:4] = hvel
        # joint_state of the B·A next states (robot rows robot_rows(next_pos, vel, heading,
        # robot), each observation's humans repeated over its candidates), bit for bit.
        joint = _jit().candidate_joint_states(
            robot, next_pos, vel, heading, nxt_humans, mask, self.holonomic
        )
        terminal = collision | reached
        return self._finish(batch, joint, rewards, terminal, vel, next_pos)

    def _human_step_velocities(self, env: Any, batch: dict[str, np.ndarray]) -> np.ndarray:
        """(B, N, 2) velocities of the observations' human slots for the coming step, from
        the env, after checking that each observation comes from its env's current state
        (:func:`check_observations`)."""
        humans = batch["humans"]
        if env is None:
            raise ValueError(
                "this SARL is privileged (query_env=True: its lookahead moves the humans with the "
                "env's own human policies) and needs the env that produced the observation: "
                "predict(obs, env=env), or bind it with load_pretrained('sarl', env=env) / "
                "model.set_env(env); for a policy that needs no env, use the observation-only "
                "load_pretrained('sarl-obs') (or load_pretrained('sarl', query_env=False))"
            )
        states = query_states(env, humans.shape[0])
        check_observations(batch, states)
        out = np.stack([s["velocities"] for s in states]).astype(humans.dtype)
        if out.shape != (*humans.shape[:2], 2):
            raise ValueError(
                f"the env's human velocities {out.shape} do not match the observations' human "
                f"slots {humans.shape[:2]}"
            )
        return out

    def _finish(self, batch, joint, rewards, terminal, vel, next_pos) -> Lookahead:
        b = batch["robot"].shape[0]
        a = self.num_actions
        states, mask = joint
        if self.inference == "numpy":
            with one_blas_thread():
                values = self.value_net.numpy_forward(states, mask)
        else:
            with th.no_grad():
                values = self.value_net(th.from_numpy(states), th.from_numpy(mask)).squeeze(-1)
            values = values.numpy()
        values = values.astype(np.float64).reshape(b, a)
        discounts = self.gamma ** (self.time_step_s * batch["robot"][:, 7])
        q = rewards + discounts[:, None] * values * (1.0 - terminal)
        return Lookahead(
            actions=np.arange(a),
            velocities=np.asarray(vel),
            next_positions=np.asarray(next_pos),
            rewards=rewards,
            terminal=np.asarray(terminal, dtype=bool),
            values=values,
            discounts=discounts,
            q_values=q,
        )

    def action_values(self, obs: Any, env: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Candidate actions (A,) and their Q = R + γ^(Δt·v_pref)·V(s'_a): (A,) or (B, A).

        A wrapper adds its own term to ``q_values`` and takes the argmax (``select_actions``).
        """
        batch, single = parse_observation(obs)
        la = self._lookahead(batch, env)
        return la.actions, (la.q_values[0] if single else la.q_values)

    @staticmethod
    def select_actions(actions: np.ndarray, q_values: np.ndarray) -> np.ndarray:
        """Argmax over the last axis (first maximum on ties) -> action(s)."""
        return actions[np.argmax(q_values, axis=-1)]

    def predict(self, observation, state=None, episode_start=None, deterministic=True, env=None):
        """Greedy action(s) of the lookahead: ``(action, state)`` as SB3's ``predict``."""
        actions, q = self.action_values(observation, env)
        return self.select_actions(actions, q), state

    def _predict(self, observation: th.Tensor, deterministic: bool = True) -> th.Tensor:
        obs = (
            {k: v.cpu().numpy() for k, v in observation.items()}
            if isinstance(observation, dict)
            else observation.cpu().numpy()
        )
        return th.as_tensor(self.predict(obs)[0])

    def forward(self, obs: Any, deterministic: bool = True):
        return self._predict(obs, deterministic)
