"""The native vector env: N socnav worlds stepped together in one process."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from operator import itemgetter
from typing import Any

import numpy as np
from gymnasium import logger
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from socnav_envs.core.config import EnvConfig, config_values
from socnav_envs.core.episode import simulate_episodes
from socnav_envs.envs.registered import (
    BlindCornerEnv,
    CircleCrossingEnv,
    DoorwayEnv,
    FrontalApproachEnv,
    GroupCrossingEnv,
    IntersectionEnv,
    LongMultiGoalEnv,
    NarrowCorridorEnv,
    OvertakingEnv,
    ParallelTrafficEnv,
    ReplayCrowdEnv,
    SquareCrossingEnv,
)
from socnav_envs.envs.socnav_env import SocNavEnv
from socnav_envs.observations import (
    ObservationView,
    robot_observation,
    stack_observations,
    stack_robot_observations,
)

#: The per-step ``info`` keys that are plain values (``rewards`` is a dict of them), with the
#: dtype ``VectorEnv._add_info`` gives each.
_STEP_KEYS = (
    ("min_distance_m", np.float64),
    ("collision", np.bool_),
    ("reached_goal", np.bool_),
    ("goal_index", np.int64),
    ("time_s", np.float64),
)


class SocNavVectorEnv(VectorEnv):
    """N independent worlds of one socnav env, stepped together in one process.

    ``gymnasium.make_vec("socnav_envs:<Id>", num_envs=N, vectorization_mode="vector_entry_point",
    **kwargs)`` builds it for every registered id (``CircleCrossing-v0``, ``SquareCrossing-v0``,
    ``LongMultiGoal-v0`` and the interaction scenarios of docs/scenarios.md);
    ``SocNavVectorEnv(N, **kwargs)`` takes the scenario from the config.

    ## Description
    World i is one :class:`~socnav_envs.envs.socnav_env.SocNavEnv` (``envs[i]``, with its own
    :class:`~socnav_envs.core.episode.Episode` and ``np_random``). ``reset`` resets each world
    through that env; ``step`` steps all of them together through the episode core
    (:func:`~socnav_envs.core.episode.simulate_episodes`: the crowd models, the worlds' pair
    checks, free flight and walk-back batched over the worlds in compiled kernels and NumPy,
    pymunk for the worlds with a possible contact), then commits each world's transition
    through that world's public :meth:`SocNavEnv.commit_step` (the very commit its own
    ``step`` makes: reward, flags, info, ``needs_reset`` once it ends; with ``observe=False``
    it returns the observation's inputs, and the observations of all worlds are built in one
    array computation, :func:`~socnav_envs.observations.stack_robot_observations`) and
    batches the results. It touches no private state of the worlds. Every world's trajectory
    is bit-identical to a single env's with the same seed and actions, across autoresets
    (tested on every id, both human models, contact steps and route goals).

    ## Action Space
    ``single_action_space`` is the env's (``Discrete(80)`` by default, see :class:`SocNavEnv`);
    ``action_space`` its batch: an int array of shape (N,) or a (N, 2) array for ``Box``.
    A batch of another shape, or an action outside the single space, raises ``ValueError``.

    ## Observation Space
    ``single_observation_space`` is the env's (``Dict`` of ``robot`` (9,), ``humans`` (S, 5),
    ``mask`` (S,), or a flat ``Box(9 + 6S)`` with ``observation="flat"``);
    ``observation_space`` batches it along a leading axis of N.

    ## Rewards, Starting State, Episode End
    Those of :class:`SocNavEnv`, per world: ``rewards`` (N,) float64, ``terminations`` and
    ``truncations`` (N,) bool.

    ## Seeding
    ``reset(seed=s)`` resets world i with seed ``s + i`` (exactly ``envs[i].reset(seed=s + i)``);
    ``seed=[s0, s1, ...]`` gives each world its own (``None`` entries: unseeded). A world that
    autoresets continues its own generator, as a single env's ``reset()`` without a seed.
    ``options`` are passed to every world's reset; ``options={"reset_mask": mask}`` (bool
    (N,)) resets only the marked worlds.

    ## Autoreset
    ``autoreset_mode`` (``metadata["autoreset_mode"]``): ``AutoresetMode.NEXT_STEP`` (default)
    — the step after a world ends resets it (its action is ignored; reward 0, not terminated,
    not truncated, the reset's info); ``AutoresetMode.SAME_STEP`` — the ending step resets it
    at once and returns the reset observation, the final one in ``info["final_obs"]`` (an
    object array) and the final info in ``info["final_info"]``; ``AutoresetMode.DISABLED`` —
    stepping an ended world raises ``RuntimeError`` until it is reset (``reset_mask``). A
    world whose episode has ended and that waits for its reset has ``envs[i].needs_reset``
    true, as a single env that ended; its state stays readable (``query_states``).

    ## Info
    The single env's keys, batched as ``gymnasium.vector.SyncVectorEnv`` batches them: one
    array per key with a ``_key`` bool mask of the worlds that hold it (nested for ``rewards``
    and ``metrics``); a reset world holds the reset keys (``num_humans``, ``human_policies``);
    with ``sensor=`` every world's ``num_visible``.

    ## Arguments
    ``num_envs`` (N ≥ 1); every :class:`SocNavEnv` argument (``config=...`` or its fields as
    keywords), shared by all worlds; ``render_mode`` (``"rgb_array"``: ``render()`` returns a
    tuple of the N worlds' frames); ``autoreset_mode``.

    ## Version History
    * v0: initial release.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": SocNavEnv.metadata["render_fps"],
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }
    #: The single env every world is (a registered scenario's subclass fixes the scenario).
    env_class: type[SocNavEnv] = SocNavEnv

    def __init__(
        self,
        num_envs: int,
        config: EnvConfig | Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        **kwargs: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
            raise ValueError(f"num_envs={num_envs!r} is not valid: expected an int >= 1")
        if num_envs < 1:
            raise ValueError(f"num_envs={num_envs} is not valid: expected an int >= 1")
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode={autoreset_mode!r} is not valid; allowed: "
                f"{[m.value for m in AutoresetMode]}"
            ) from None
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r} is not valid for a vector env; allowed: "
                f"{self.metadata['render_modes']} or None"
            )
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = render_mode
        first = self.env_class(config_values(config, kwargs), render_mode=render_mode)
        cfg = first.config
        self.envs: list[SocNavEnv] = [first] + [
            self.env_class(config=cfg, render_mode=render_mode) for _ in range(num_envs - 1)
        ]
        self.config = cfg
        self.num_envs = int(num_envs)
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._kinematics = first.kinematics
        self._discrete = cfg.action_type == "discrete"
        self._needs_reset = True
        # This step's record, for world_infos: world -> the info its commit_step returned,
        # world -> (final observation, final info) of a SAME_STEP reset.
        self._infos: dict[int, dict[str, Any]] = {}
        self._finals: dict[int, tuple[Any, dict[str, Any]]] = {}

    def _ended(self) -> np.ndarray:
        """(N,) bool, the worlds whose episode has ended and awaits its reset (each world's
        own :attr:`SocNavEnv.needs_reset`)."""
        return np.array([env.needs_reset for env in self.envs])

    # ------------------------------------------------------------------------------ reset
    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[Any, dict[str, Any]]:
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(
                    f"seed={seed!r} is not valid: a list of seeds needs num_envs={n} entries, "
                    f"got {len(seeds)}"
                )
        options = dict(options) if options else {}
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=bool)
            self._obs_cache: list[Any] = [None] * n
        else:
            mask = np.asarray(mask)
            if mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(
                    f"options['reset_mask'] of shape {mask.shape} and dtype {mask.dtype} is not "
                    f"valid: expected a bool array of shape ({n},) with at least one True"
                )
            if self._needs_reset:
                raise RuntimeError("call reset() without a reset_mask first")
        infos: dict[str, Any] = {}
        for i in np.flatnonzero(mask).tolist():
            self._obs_cache[i], info = self.envs[i].reset(seed=seeds[i], options=options or None)
            infos = self._add_info(infos, info, i)
        self._needs_reset = False
        return self._batch_obs(self._obs_cache), infos

    # ------------------------------------------------------------------------------ step
    def _check_actions(self, actions) -> np.ndarray:
        """The batch as an array of the single space's elements, or ``ValueError``."""
        n = self.num_envs
        shape = (n,) if self._discrete else (n, *self.single_action_space.shape)
        arr = np.asarray(actions)
        if arr.shape != shape:
            raise ValueError(
                f"actions of shape {arr.shape} are not valid: expected shape {shape}, one action "
                f"of {self.single_action_space} per world (num_envs={n})"
            )
        # RobotKinematics.validate raises ValueError naming the value and the space.
        return self._kinematics.validate(arr)

    def step(self, actions):
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        arr = self._check_actions(actions)
        n = self.num_envs
        mode = self.autoreset_mode
        ended = self._ended()
        if mode is AutoresetMode.DISABLED and ended.any():
            raise RuntimeError(
                f"worlds {np.flatnonzero(ended).tolist()} have ended and autoreset_mode is "
                "DISABLED: reset them with reset(options={'reset_mask': mask})"
            )
        # (A SAME_STEP world never waits: the step that ends it resets it.)
        stepped = np.flatnonzero(~ended)
        rewards = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        infos: dict[str, Any] = {}
        obs = self._obs_cache
        self._infos, self._finals = {}, {}
        if len(stepped):
            idx = stepped.tolist()
            envs = [self.envs[i] for i in idx]
            headings = np.array([env.world.robot_headings[0] for env in envs])
            vel, new_headings = self._kinematics.action_velocities(arr[stepped], headings)
            transitions = simulate_episodes(
                [env.episode for env in envs], vel[:, None, :], new_headings[:, None]
            )
            # Each world commits its transition exactly as its single env's step does; the
            # observations of all worlds are then built at once (_batch_obs), the rewards and
            # flags written in one assignment each (the same float64 and bool values).
            views, world_rewards, ends, cuts, world_infos = zip(
                *[env.commit_step(tr, observe=False) for env, tr in zip(envs, transitions)]
            )
            rewards[stepped], terminated[stepped], truncated[stepped] = world_rewards, ends, cuts
            for i, view in zip(idx, views):
                obs[i] = view
            self._infos = dict(zip(idx, world_infos))
            self._add_step_infos(infos, stepped, world_infos)
            for i, env, info in zip(idx, envs, world_infos):
                if "metrics" in info:  # the world's episode ended
                    self._end_world(infos, i, env, info)
        for i in np.flatnonzero(ended).tolist():  # NEXT_STEP: the step after the end resets
            obs[i], info = self.envs[i].reset()
            infos = self._add_info(infos, info, i)
        return self._batch_obs(obs), rewards, terminated, truncated, infos

    def _add_step_infos(
        self, infos: dict, stepped: np.ndarray, world_infos: Sequence[dict]
    ) -> None:
        """The per-step keys of the stepped worlds' infos, batched (the ``_add_info`` layout,
        built at once for all worlds)."""
        n = self.num_envs
        mask = np.zeros(n, dtype=bool)
        mask[stepped] = True
        for key, dtype in _STEP_KEYS:
            values = np.zeros(n, dtype=dtype)
            values[stepped] = list(map(itemgetter(key), world_infos))
            infos[key], infos[f"_{key}"] = values, mask.copy()
        terms: dict[str, Any] = {}
        world_terms = list(map(itemgetter("rewards"), world_infos))
        for term in world_terms[0]:
            values = np.zeros(n)
            values[stepped] = list(map(itemgetter(term), world_terms))
            terms[term], terms[f"_{term}"] = values, mask.copy()
        infos["rewards"], infos["_rewards"] = terms, mask.copy()
        for key in ("context_phase", "num_visible"):  # (context_shift=, sensor=)
            if key in world_infos[0]:
                values = np.zeros(n, dtype=np.int64)
                values[stepped] = list(map(itemgetter(key), world_infos))
                infos[key], infos[f"_{key}"] = values, mask.copy()

    def _end_world(self, infos: dict, i: int, env: SocNavEnv, final: dict[str, Any]) -> None:
        """World ``i`` ended this step (``final``: its info, metrics included): its metrics,
        and the SAME_STEP reset."""
        if self.autoreset_mode is not AutoresetMode.SAME_STEP:
            self._add_info(
                infos, {"metrics": final["metrics"], "is_success": final["is_success"]}, i
            )
            return
        final_obs = self._world_obs(i)
        self._finals[i] = (final_obs, final)
        self._add_info(infos, {"final_obs": final_obs, "final_info": final}, i)
        # The reset's info replaces the step's keys for this world (SyncVectorEnv's layout).
        for key in list(infos):
            if key.startswith("_") or key in ("final_obs", "final_info"):
                continue
            _clear(infos, key, i)
        self._obs_cache[i], info = env.reset()
        self._add_info(infos, info, i)

    def _world_obs(self, i: int):
        """World ``i``'s cached observation (built from its view if it is one)."""
        obs = self._obs_cache[i]
        if isinstance(obs, ObservationView):
            obs = robot_observation(self.config.observation, self.envs[i].num_slots, *obs)
        return obs

    def _batch_obs(self, obs: list):
        """The worlds' observations stacked: the stepped worlds' from their views
        (``commit_step(..., observe=False)``) in one array computation, the reset worlds' as
        their resets built them; the same arrays as stacking each world's own observation."""
        layout = self.config.observation
        views = [i for i, o in enumerate(obs) if isinstance(o, ObservationView)]
        if not views:
            return stack_observations(obs, layout)
        slots = self.envs[0].num_slots
        batch = stack_robot_observations(layout, slots, [obs[i] for i in views])
        if len(views) == len(obs):
            return batch
        built = [i for i, o in enumerate(obs) if not isinstance(o, ObservationView)]
        rest = stack_observations([obs[i] for i in built], layout)
        if layout != "dict":
            out = np.empty((len(obs), *batch.shape[1:]), dtype=batch.dtype)
            out[views], out[built] = batch, rest
            return out
        out = {}
        for key, rows in batch.items():
            out[key] = np.empty((len(obs), *rows.shape[1:]), dtype=rows.dtype)
            out[key][views], out[key][built] = rows, rest[key]
        return out

    # ------------------------------------------------------------------------------ the rest
    def world_infos(self) -> list[dict[str, Any]]:
        """The last step's info of each world as the single env's ``step`` returned it (one
        dict per world; ``{}`` for a world that was reset instead of stepped). A world that a
        SAME_STEP autoreset restarted gives its final info plus ``final_obs``. Cheaper than
        unbatching the vector ``info`` (the SB3 adapter uses it)."""
        out: list[dict[str, Any]] = []
        for i in range(self.num_envs):
            if i in self._finals:
                final_obs, final = self._finals[i]
                out.append({**final, "final_obs": final_obs})
            elif i in self._infos:
                out.append(dict(self._infos[i]))
            else:
                out.append({})
        return out

    def human_step_velocities(self) -> np.ndarray:
        """(N, num_slots, 2): each world's :meth:`SocNavEnv.human_step_velocities`, the humans'
        velocities for the coming step (a batched ``query_env`` lookahead reads them)."""
        return np.stack([env.human_step_velocities() for env in self.envs])

    def query_states(self) -> list[dict[str, Any]]:
        """Each world's :meth:`SocNavEnv.query_state` (SARL's ``query_env`` lookahead over a
        batch of N observations, one per world, checks and reads them)."""
        return [env.query_state() for env in self.envs]

    def step_infos(self, infos: dict[str, Any]) -> list[dict[str, Any]]:
        """Unbatch a vector ``info`` into one dict per world (the keys each world holds)."""
        return [_unbatch(infos, i) for i in range(self.num_envs)]

    def render(self) -> tuple[Any, ...] | None:
        """The N worlds' frames (``render_mode="rgb_array"``), through each world's renderer."""
        if self.render_mode is None:
            logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(num_envs={self.num_envs}, scenario={self.config.scenario!r})"


def _clear(infos: dict, key: str, i: int) -> None:
    """Unmark world ``i`` in ``infos[key]`` (recursively), dropping keys nobody holds."""
    mask = infos[f"_{key}"]
    mask[i] = False
    value = infos[key]
    if isinstance(value, dict):
        for sub in [k for k in value if not k.startswith("_")]:
            _clear(value, sub, i)
    elif value.dtype != object:
        value[i] = 0
    else:
        value[i] = None
    if not mask.any():
        del infos[key], infos[f"_{key}"]


def _unbatch(infos: Mapping[str, Any], i: int) -> dict[str, Any]:
    out = {}
    for key, value in infos.items():
        if key.startswith("_") or not infos[f"_{key}"][i]:
            continue
        if isinstance(value, Mapping):
            out[key] = _unbatch(value, i)
        else:
            item = value[i]
            out[key] = item.item() if isinstance(item, np.generic) else item
    return out


class CircleCrossingVectorEnv(SocNavVectorEnv):
    """``CircleCrossing-v0``'s vector entry point (spec: :class:`SocNavVectorEnv`)."""

    env_class = CircleCrossingEnv


class SquareCrossingVectorEnv(SocNavVectorEnv):
    """``SquareCrossing-v0``'s vector entry point (spec: :class:`SocNavVectorEnv`)."""

    env_class = SquareCrossingEnv


class LongMultiGoalVectorEnv(SocNavVectorEnv):
    """``LongMultiGoal-v0``'s vector entry point (spec: :class:`SocNavVectorEnv`)."""

    env_class = LongMultiGoalEnv


class FrontalApproachVectorEnv(SocNavVectorEnv):
    """``FrontalApproach-v0``'s vector entry point (spec: :class:`SocNavVectorEnv`)."""

    env_class = FrontalApproachEnv


class OvertakingVectorEnv(SocNavVectorEnv):
    """``Overtaking-v0``'s vector entry point (spec: :class:`SocNavVectorEnv`)."""

    env_class = OvertakingEnv


class IntersectionVectorEnv(SocNavVectorEnv):
    """``Intersection-v0``'s vector entry point (spec: :class:`SocNavVectorEnv`)."""

    env_class = IntersectionEnv


class NarrowCorridorVectorEnv(SocNavVectorEnv):
    """``NarrowCorridor-v0``'s vector entry point (spec: :class:`SocNavVectorEnv`)."""

    env_class = NarrowCorridorEnv


class DoorwayVectorEnv(SocNavVectorEnv):
    """``Doorway-v0``'s vector entry point (spec: :class:`SocNavVectorEnv`)."""

    env_class = DoorwayEnv


class BlindCornerVectorEnv(SocNavVectorEnv):
    """``BlindCorner-v0``'s vector entry point (spec: :class:`SocNavVectorEnv`)."""

    env_class = BlindCornerEnv


class ParallelTrafficVectorEnv(SocNavVectorEnv):
    """``ParallelTraffic-v0``'s vector entry point (spec: :class:`SocNavVectorEnv`)."""

    env_class = ParallelTrafficEnv


class GroupCrossingVectorEnv(SocNavVectorEnv):
    """``GroupCrossing-v0``'s vector entry point (spec: :class:`SocNavVectorEnv`)."""

    env_class = GroupCrossingEnv


class ReplayCrowdVectorEnv(SocNavVectorEnv):
    """``ReplayCrowd-v0``'s vector entry point (spec: :class:`SocNavVectorEnv`)."""

    env_class = ReplayCrowdEnv
