"""SARL (Chen et al., 2019) as a Stable-Baselines3 algorithm: imitation warm start from ORCA
demonstrations, then TD learning of the state value with a target network."""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import safe_mean

from socnav_agents.baselines.reactive import ORCAPolicy
from socnav_agents.common.buffers import TransitionBuffer
from socnav_agents.common.preprocessing import env_config, parse_observation
from socnav_agents.common.sb3_loading import pickle_free_objects, warn_pickle
from socnav_agents.sarl.value_policy import OPTIMIZERS, SarlPolicy
from socnav_envs.observations import HUMAN_DIM, ROBOT_DIM, joint_state

#: Which RL transitions become TD targets (``td_transitions``): ``"all"`` (the reference's and the
#: spec's: random ε actions too, so V learns the value of the ε-greedy behaviour) or ``"greedy"``
#: (only steps that took the lookahead's own action, so V learns the value of the greedy policy
#: it is used for; ε still decides which states are visited).
TD_TRANSITIONS = ("all", "greedy")


def _linear_eps(initial: float, final: float, episodes: int):
    def eps(episode: int) -> float:
        if episodes <= 0 or episode >= episodes:
            return final
        return initial + (final - initial) * episode / episodes

    return eps


def env_policy_kwargs(env: Any) -> dict[str, Any]:
    """The :class:`SarlPolicy` keywords SARL takes from an env (its dynamics and reward), after
    checking that SARL can act in it; ``{}`` for ``None`` or a non-socnav env.

    The one compatibility check of ``SARL(policy, env)`` and of
    :func:`~socnav_agents.sarl.pretrained.load_sarl` with ``env=``.

    Raises:
        ValueError: the env adds a ``progress_reward`` term, which the lookahead cannot score.
    """
    cfg = env_config(env)
    if cfg is None:
        return {}
    if cfg.progress_reward:
        raise ValueError(
            f"SARL's lookahead scores candidates with the env's reward={cfg.reward!r} "
            f"only; the env has progress_reward={cfg.progress_reward!r} (use 0 with SARL)"
        )
    w = cfg.world
    return dict(
        time_step_s=w.time_step_s,
        kinematics=w.kinematics,
        v_pref_mps=w.robot_v_pref_mps,
        unicycle_max_rotation_rad=w.unicycle_max_rotation_rad,
        reward=cfg.reward,
        discomfort_dist_m=cfg.discomfort_dist_m,
    )


class SARL(BaseAlgorithm):
    """Socially Attentive RL: a value network V(s) and a one-step lookahead policy.

    ``learn`` first runs the imitation warm start once (``il_episodes`` ORCA-driven episodes in
    the training envs, value targets = their discounted returns, ``il_epochs`` epochs), then
    ε-greedy TD learning: y = R + γ^(Δt·v_pref)·V'(s'), loss ½(V(s) − y)², V' refreshed every
    ``target_update_episodes`` episodes. Demonstration transitions also seed the replay buffer.
    Every training env of a ``VecEnv`` is looked ahead in one batched forward pass.

    Args:
        policy: ``"SarlPolicy"`` (or the class).
        env: a socnav env, an env id or a ``VecEnv`` of them (``Discrete`` actions).
        learning_rate: RL learning rate (paper 0.001).
        gamma: discount per second at v_pref (paper 0.9); the step discount is γ^(Δt·v_pref).
        buffer_size: replay buffer capacity (100 000).
        batch_size: minibatch size (paper 128; reference 100).
        optimizer: RL optimizer, ``"rmsprop"`` (paper), ``"sgd"`` (reference, momentum 0.9)
            or ``"adam"``.
        train_freq: gradient updates happen every ``train_freq`` vector-env steps.
        gradient_steps: updates per training round.
        learning_starts: transitions in the buffer before RL updates start.
        exploration_initial_eps: ε at the start of the ε-greedy schedule (0.5), linear over
            episodes.
        exploration_final_eps: ε at the end of the schedule (0.1).
        exploration_episodes: episodes over which ε falls (4 000).
        target_update_episodes: episodes between target-network refreshes (50).
        il_episodes: ORCA demonstration episodes (3 000; 0 disables imitation).
        il_epochs: imitation epochs over the demonstrations (50).
        il_learning_rate: imitation learning rate (0.01).
        il_optimizer: imitation optimizer (``"sgd"``, the reference's; the paper is silent).
        il_safety_space_m: extra radius (m) the ORCA demonstrator keeps around the robot (0:
            none, the default of the older recipe; CrowdNav's ``train.config`` uses
            0.15). Must be >= 0.
        il_keep: demonstration episodes kept, ``"done"`` = reached the goal or collided (the
            reference's), ``"all"`` also keeps timeouts.
        max_grad_norm: gradient clipping (``None``: none, the reference's).
        td_transitions: which RL steps are stored as TD transitions, ``"all"`` (the
            reference's and the spec's) or ``"greedy"`` (not the ε-random ones; see
            :data:`TD_TRANSITIONS`). Demonstrations are always stored.
        query_env: look ahead with the env's real human policies (``peek``) instead of
            constant velocity.
        policy_kwargs: extra :class:`SarlPolicy` keywords (e.g. ``net_arch``). Dynamics keys
            (``time_step_s``, ``reward``, ...) default to the env's configuration.
        stats_window_size: as in SB3.
        tensorboard_log: as in SB3.
        verbose: as in SB3.
        seed: as in SB3.
        device: as in SB3.
    """

    policy_aliases: ClassVar[dict[str, type]] = {"SarlPolicy": SarlPolicy}
    policy: SarlPolicy

    def __init__(
        self,
        policy: str | type[SarlPolicy] = "SarlPolicy",
        env: Any = None,
        learning_rate: float = 1e-3,
        gamma: float = 0.9,
        buffer_size: int = 100_000,
        batch_size: int = 128,
        optimizer: str = "rmsprop",
        train_freq: int = 1,
        gradient_steps: int = 1,
        learning_starts: int = 0,
        exploration_initial_eps: float = 0.5,
        exploration_final_eps: float = 0.1,
        exploration_episodes: int = 4000,
        target_update_episodes: int = 50,
        il_episodes: int = 3000,
        il_epochs: int = 50,
        il_learning_rate: float = 0.01,
        il_optimizer: str = "sgd",
        il_keep: str = "done",
        il_safety_space_m: float = 0.0,
        max_grad_norm: float | None = None,
        td_transitions: str = "all",
        query_env: bool = False,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: str = "cpu",
        _init_setup_model: bool = True,
    ) -> None:
        for name, value in (("optimizer", optimizer), ("il_optimizer", il_optimizer)):
            if value not in OPTIMIZERS:
                raise ValueError(f"{name}={value!r} is not valid; allowed: {sorted(OPTIMIZERS)}")
        if td_transitions not in TD_TRANSITIONS:
            raise ValueError(
                f"td_transitions={td_transitions!r} is not valid; allowed: "
                + ", ".join(repr(v) for v in TD_TRANSITIONS)
            )
        if isinstance(il_safety_space_m, bool) or not (
            isinstance(il_safety_space_m, (int, float)) and 0.0 <= il_safety_space_m < math.inf
        ):
            raise ValueError(
                f"il_safety_space_m={il_safety_space_m!r} is not valid; allowed: a finite "
                "number of metres >= 0"
            )
        if il_keep not in ("done", "all"):
            raise ValueError(f"il_keep={il_keep!r} is not valid; allowed: 'done', 'all'")
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=True,
            seed=seed,
            supported_action_spaces=(spaces.Discrete,),
        )
        self.gamma = gamma
        self.buffer_size = buffer_size
        self.batch_size = batch_size
        self.optimizer = optimizer
        self.train_freq = train_freq
        self.gradient_steps = gradient_steps
        self.learning_starts = learning_starts
        self.exploration_initial_eps = exploration_initial_eps
        self.exploration_final_eps = exploration_final_eps
        self.exploration_episodes = exploration_episodes
        self.target_update_episodes = target_update_episodes
        self.il_episodes = il_episodes
        self.il_epochs = il_epochs
        self.il_learning_rate = il_learning_rate
        self.il_optimizer = il_optimizer
        self.il_keep = il_keep
        self.il_safety_space_m = float(il_safety_space_m)
        self.max_grad_norm = max_grad_norm
        self.td_transitions = td_transitions
        self.query_env = query_env
        self.imitation_done = False
        self.replay_buffer: TransitionBuffer | None = None
        self._n_updates = 0
        self.exploration_rate = exploration_initial_eps
        #: TD steps (one per env and vector step) whose action was ε's random draw, counted
        #: over every ``learn`` call: with ``td_transitions="greedy"`` these are not stored.
        self.num_explored_steps = 0
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ set-up
    def _policy_kwargs(self) -> dict[str, Any]:
        kwargs = env_policy_kwargs(self.env)
        kwargs.update(self.policy_kwargs or {})
        kwargs.update(gamma=self.gamma, query_env=self.query_env, optimizer=self.optimizer)
        return kwargs

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self._rng = np.random.default_rng(self.seed)
        self.policy_kwargs = self._policy_kwargs()
        self.policy = self.policy_class(  # type: ignore[assignment]
            self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs
        ).to(self.device)
        self._eps = _linear_eps(
            self.exploration_initial_eps, self.exploration_final_eps, self.exploration_episodes
        )

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "replay_buffer", "_rng", "_eps"]

    @property
    def information(self) -> str:
        """``"privileged"`` with ``query_env`` (the lookahead reads the env's own human
        policies), else ``"observations"`` (the benchmark's mark)."""
        return "privileged" if self.query_env else "observations"

    @property
    def num_slots(self) -> int:
        space = self.observation_space
        if isinstance(space, spaces.Dict):
            return int(space["mask"].n if hasattr(space["mask"], "n") else space["mask"].shape[0])
        return (space.shape[0] - ROBOT_DIM) // (HUMAN_DIM + 1)

    def set_env(self, env: Any, force_reset: bool = True) -> None:
        """Attach a new env. Any crowd size works (the value network is size agnostic), so
        only the action space and the observation layout must match."""
        env = self._wrap_env(env, self.verbose)
        if env.action_space != self.action_space:
            raise ValueError(
                f"action space {env.action_space} differs from the model's {self.action_space}"
            )
        if isinstance(env.observation_space, spaces.Dict) != isinstance(
            self.observation_space, spaces.Dict
        ):
            raise ValueError(
                f"observation layout {env.observation_space} differs from the model's "
                f"{self.observation_space} (Dict vs flat)"
            )
        self.observation_space = env.observation_space
        self.policy.observation_space = env.observation_space
        self.n_envs = env.num_envs
        self.env = env
        self._vec_normalize_env = None
        if force_reset:
            self._last_obs = None
        if self.replay_buffer is not None and self.replay_buffer.num_slots != self.num_slots:
            self.replay_buffer = None

    @classmethod
    def load(
        cls,
        path,
        env=None,
        device="cpu",
        custom_objects=None,
        print_system_info=False,
        force_reset=True,
        allow_pickle=False,
        **kwargs,
    ):
        """SB3's ``load`` without unpickling; ``env`` may have another crowd size than the
        training env.

        The zip's pickled entries (policy class, spaces, schedules, runtime buffers) are rebuilt
        from its JSON record and the weights read with ``torch.load(weights_only=True)``
        (:mod:`socnav_agents.common.sb3_loading`); ``allow_pickle=True`` uses SB3's own loader,
        which runs the code pickled objects carry, with a warning: only for files you trust.

        Raises:
            PickledObjectError: an entry that only unpickling could rebuild (``ValueError``).
        """
        if allow_pickle:
            warn_pickle(path)
        else:
            custom_objects = pickle_free_objects(cls, path, env, custom_objects)
        model = super().load(
            path,
            env=None,
            device=device,
            custom_objects=custom_objects,
            print_system_info=print_system_info,
            force_reset=force_reset,
            **kwargs,
        )
        if env is not None:
            model.set_env(env, force_reset=force_reset)
        return model

    # ------------------------------------------------------------------ acting
    def reset(self) -> None:
        """Start a new episode (the benchmark runner calls it): with a crowd motion model
        (``policy_kwargs["motion_model"]``), its history and online scores are dropped;
        otherwise nothing carries over steps."""
        self.policy.reset()

    def predict(self, observation, state=None, episode_start=None, deterministic=True, env=None):
        """Greedy lookahead action(s), ``(action, state)`` as SB3. ``env``: with
        ``query_env=True``, the env that produced ``observation`` (default: the model's);
        ignored otherwise.

        Raises:
            ObservationMismatchError: with ``query_env=True``, an observation that does not
                come from that env's current state (another env, episode or step).
            ValueError: with ``query_env=True`` and no env at all (the message says how to
                pass one).
        """
        if self.query_env and env is None:
            env = self.env
        return self.policy.predict(observation, state, episode_start, deterministic, env=env)

    def _joint(self, obs) -> tuple[np.ndarray, np.ndarray]:
        batch, _ = parse_observation(obs)
        return joint_state(batch, holonomic=self.policy.holonomic)

    # ------------------------------------------------------------------ training
    def _train_batches(self, n: int, optimizer: th.optim.Optimizer, targets=None) -> float:
        """n gradient steps; TD targets from the buffer, or fixed ``targets`` (imitation)."""
        net, target_net = self.policy.value_net, self.policy.target_net
        losses = []
        for _ in range(n):
            if targets is None:
                s, m, r, s2, m2, term, disc = self.replay_buffer.sample(self.batch_size, self._rng)
                with th.no_grad():
                    v2 = target_net(th.from_numpy(s2), th.from_numpy(m2)).squeeze(-1)
                    y = th.from_numpy(r) + th.from_numpy(disc) * v2 * (1 - th.from_numpy(term))
            else:
                states, masks, values = targets
                idx = self._rng.integers(0, len(values), size=self.batch_size)
                s, m, y = states[idx], masks[idx], th.from_numpy(values[idx])
            v = net(th.from_numpy(s), th.from_numpy(m)).squeeze(-1)
            loss = 0.5 * th.mean((v - y) ** 2)
            optimizer.zero_grad()
            loss.backward()
            if self.max_grad_norm is not None:
                th.nn.utils.clip_grad_norm_(net.parameters(), self.max_grad_norm)
            optimizer.step()
            losses.append(loss.item())
        return float(np.mean(losses)) if losses else float("nan")

    def _ensure_buffer(self) -> None:
        if self.replay_buffer is None:
            self.replay_buffer = TransitionBuffer(self.buffer_size, self.num_slots)

    def _discounts(self, obs_batch: dict[str, np.ndarray]) -> np.ndarray:
        return (self.gamma ** (self.policy.time_step_s * obs_batch["robot"][:, 7])).astype(
            np.float32
        )

    def _rollout_step(self, batch: dict[str, np.ndarray], actions: np.ndarray) -> tuple:
        """Step the training envs with ``actions`` from the parsed observation ``batch``.

        Returns:
            ``(new_obs, rewards, dones, infos, states, masks, next_obs, discounts)``: the
            ``VecEnv`` step, the joint states and masks of ``batch``, each env's next
            observation (its terminal one where the episode ended) and the step discounts.
        """
        new_obs, rewards, dones, infos = self.env.step(actions)
        states, masks = joint_state(batch, holonomic=self.policy.holonomic)
        next_obs = [
            infos[i]["terminal_observation"] if dones[i] else _index(new_obs, i)
            for i in range(self.env.num_envs)
        ]
        return new_obs, rewards, dones, infos, states, masks, next_obs, self._discounts(batch)

    def imitation(self, callback: BaseCallback | None = None) -> dict[str, float]:
        """Imitation warm start: ORCA demonstrations -> discounted returns -> supervised V.

        The robot follows :class:`ORCAPolicy` with ``il_safety_space_m`` (its velocity mapped
        to the nearest discrete action, since the training env is discrete).

        Args:
            callback: an SB3 callback, called as in :meth:`learn` (which passes its own):
                ``on_rollout_start``, ``on_step`` after every vector-env step of the
                demonstrations (``model.imitation_done`` is False then), ``on_rollout_end``.
                ``on_step`` returning False stops the demonstrations: nothing is fitted and
                :meth:`learn` stops. A callback not yet initialised is initialised here.
                Demonstration steps do not count in ``num_timesteps`` (nor in the progress
                bar): ``learn``'s ``total_timesteps`` is the TD-learning budget.

        Returns:
            Imitation statistics (``il/*``); after a stop only ``il/stopped_after_episodes``.
        """
        standalone = callback is None or getattr(callback, "model", None) is None
        if standalone:
            callback = self._init_callback(callback)
            callback.on_training_start(locals(), globals())
        self._ensure_buffer()
        env = self.env
        orca = ORCAPolicy(env, safety_space_m=self.il_safety_space_m)
        n_envs = env.num_envs
        obs = env.reset()
        traj: list[list[tuple]] = [[] for _ in range(n_envs)]
        states, masks, values = [], [], []
        done_eps, kept, successes = 0, 0, 0
        t0 = time.time()
        stopped = False
        callback.on_rollout_start()
        while done_eps < self.il_episodes and not stopped:
            batch, _ = parse_observation(obs)
            actions, _ = orca.predict(obs)
            new_obs, rewards, dones, infos, s, m, nxt, disc = self._rollout_step(batch, actions)
            for i in range(n_envs):
                traj[i].append((s[i], m[i], float(rewards[i]), nxt[i], float(disc[i])))
                if dones[i]:
                    done_eps += 1
                    metrics = infos[i].get("metrics", {})
                    successes += bool(metrics.get("success", False))
                    keep = self.il_keep == "all" or not metrics.get("timeout", False)
                    if keep and done_eps <= self.il_episodes:
                        kept += 1
                        self._store_demo(traj[i], infos[i], states, masks, values)
                    traj[i] = []
            obs = new_obs
            callback.update_locals(locals())
            stopped = not callback.on_step()
        callback.on_rollout_end()
        if stopped:
            self._last_obs = None
            if standalone:
                callback.on_training_end()
            return {"il/stopped_after_episodes": float(done_eps)}
        self._last_obs = None  # the RL phase starts from fresh episodes
        states_a = np.concatenate(states)
        masks_a = np.concatenate(masks)
        values_a = np.concatenate(values).astype(np.float32)
        net = self.policy.value_net
        opt = self.policy.make_optimizer(self.il_optimizer, self.il_learning_rate)
        steps_per_epoch = max(1, math.ceil(len(values_a) / self.batch_size))
        loss = float("nan")
        for epoch in range(self.il_epochs):
            loss = self._train_batches(steps_per_epoch, opt, (states_a, masks_a, values_a))
            if self.verbose >= 1:
                print(f"imitation epoch {epoch + 1}/{self.il_epochs}: loss {loss:.5f}")
        self.policy.target_net.load_state_dict(net.state_dict())
        self.imitation_done = True
        stats = {
            "il/episodes": float(self.il_episodes),
            "il/kept_episodes": float(kept),
            "il/orca_success_rate": successes / max(1, done_eps),
            "il/samples": float(len(values_a)),
            "il/loss": loss,
            "il/time_s": time.time() - t0,
        }
        for k, v in stats.items():
            self.logger.record(k, v)
        self.logger.dump(step=self.num_timesteps)
        if standalone:
            callback.on_training_end()
        return stats

    def _store_demo(self, traj, info, states, masks, values) -> None:
        rewards = np.array([t[2] for t in traj])
        disc = np.array([t[4] for t in traj])
        ret = np.zeros(len(traj))
        g = 0.0
        for k in range(len(traj) - 1, -1, -1):
            g = rewards[k] + disc[k] * g
            ret[k] = g
        states.append(np.stack([t[0] for t in traj]))
        masks.append(np.stack([t[1] for t in traj]))
        values.append(ret)
        nxt_s, nxt_m = self._joint(_stack([t[3] for t in traj]))
        term = np.zeros(len(traj), np.float32)
        term[-1] = float(
            not info.get("TimeLimit.truncated", False) and not info["metrics"]["timeout"]
        )
        self.replay_buffer.add(states[-1], masks[-1], rewards, nxt_s, nxt_m, term, disc)

    def learn(
        self,
        total_timesteps: int,
        callback: Any = None,
        log_interval: int = 100,
        tb_log_name: str = "SARL",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SARL:
        """Imitation warm start (once), then ``total_timesteps`` env steps of TD learning.

        ``log_interval`` counts episodes between logger dumps.
        """
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        th.set_num_threads(1)
        self._ensure_buffer()
        if not self.imitation_done and self.il_episodes > 0:
            # SB3 appends its progress bar to the callbacks; its total is the TD steps only.
            self.imitation(callback.callbacks[0] if progress_bar else callback)
            if not self.imitation_done:  # a callback stopped the demonstrations
                callback.on_training_end()
                return self
        if self._last_obs is None:
            self._last_obs = self.env.reset()
        env = self.env
        n_envs = env.num_envs
        policy = self.policy
        loss = float("nan")
        last_dump = self._episode_num
        vec_steps = 0
        keep_going = True
        while self.num_timesteps < total_timesteps and keep_going:
            callback.on_rollout_start()
            self.exploration_rate = self._eps(self._episode_num)
            obs = self._last_obs
            batch, _ = parse_observation(obs)
            actions, _ = policy.predict(batch, env=env if self.query_env else None)
            explore = self._rng.random(n_envs) < self.exploration_rate
            self.num_explored_steps += int(np.count_nonzero(explore))
            if np.any(explore):
                random_actions = self._rng.integers(0, policy.num_actions, size=n_envs)
                actions = np.where(explore, random_actions, actions)
            new_obs, rewards, dones, infos, s, m, nxt, disc = self._rollout_step(batch, actions)
            self.num_timesteps += n_envs
            vec_steps += 1
            s2, m2 = self._joint(_stack(nxt))
            term = np.array(
                [
                    dones[i] and not infos[i].get("TimeLimit.truncated", False)
                    for i in range(n_envs)
                ],
                np.float32,
            )
            if self.td_transitions == "greedy" and np.any(explore):
                keep = ~explore
                self.replay_buffer.add(
                    s[keep], m[keep], rewards[keep], s2[keep], m2[keep], term[keep], disc[keep]
                )
            else:
                self.replay_buffer.add(s, m, rewards, s2, m2, term, disc)
            self._update_info_buffer(infos, dones)
            self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
            self._last_obs = new_obs
            ended = int(np.sum(dones))
            if ended:
                before = self._episode_num
                self._episode_num += ended
                k = self.target_update_episodes
                if k > 0 and self._episode_num // k > before // k:
                    policy.target_net.load_state_dict(policy.value_net.state_dict())
            callback.update_locals(locals())
            keep_going = callback.on_step()
            callback.on_rollout_end()
            if vec_steps % self.train_freq == 0 and len(self.replay_buffer) >= max(
                self.batch_size, self.learning_starts
            ):
                self._update_learning_rate(policy.optimizer)
                loss = self._train_batches(self.gradient_steps, policy.optimizer)
                self._n_updates += self.gradient_steps
            if log_interval and self._episode_num - last_dump >= log_interval:
                last_dump = self._episode_num
                self._record_logs(loss)
        callback.on_training_end()
        return self

    def _record_logs(self, loss: float) -> None:
        elapsed = max((time.time_ns() - self.start_time) / 1e9, 1e-9)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / elapsed)
        self.logger.record("time/episodes", self._episode_num, exclude="tensorboard")
        self.logger.record("time/fps", fps)
        self.logger.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        if self.ep_info_buffer:
            self.logger.record(
                "rollout/ep_rew_mean", safe_mean([e["r"] for e in self.ep_info_buffer])
            )
            self.logger.record(
                "rollout/ep_len_mean", safe_mean([e["l"] for e in self.ep_info_buffer])
            )
        if self.ep_success_buffer:
            self.logger.record("rollout/success_rate", safe_mean(self.ep_success_buffer))
        self.logger.record("rollout/exploration_rate", self.exploration_rate)
        self.logger.record("train/loss", loss)
        self.logger.record("train/n_updates", self._n_updates)
        self.logger.record(
            "train/learning_rate", self.lr_schedule(self._current_progress_remaining)
        )
        self.logger.dump(step=self.num_timesteps)


def _index(obs, i: int):
    if isinstance(obs, dict):
        return {k: v[i] for k, v in obs.items()}
    return obs[i]


def _stack(obs_list: list):
    if isinstance(obs_list[0], dict):
        return {k: np.stack([o[k] for o in obs_list]) for k in obs_list[0]}
    return np.stack(obs_list)


__all__ = ["SARL", "TD_TRANSITIONS", "env_policy_kwargs"]
