"""Group spawning (``EnvConfig.groups``) and ``GroupCrossing-v0``."""

from __future__ import annotations

import dataclasses
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import socnav_envs  # noqa: F401  (registers the envs)
from socnav_envs.core.config import ConfigError, EnvConfig
from socnav_envs.core.episode import Episode
from socnav_envs.rendering import Renderer
from socnav_envs.rendering.style import GROUP_LINK_COLOUR
from socnav_envs.scenarios import make_scenario
from socnav_envs.scenarios.groups import (
    GroupConfig,
    draw_group_sizes,
    formation_offsets,
    sample_grouped_humans,
)

SF_GROUPS = {"human_policy": "social_force", "groups": {"sizes": (2, 3), "fraction": 1.0}}
#: The scenarios' spacing rule: 2 max(r_human, r_robot) + d_c with the defaults.
MIN_GAP_M = 2 * 0.3 + 0.2


def reset_episode(seed: int, **kwargs) -> Episode:
    episode = Episode(EnvConfig(**kwargs))
    episode.reset(np.random.default_rng(seed))
    return episode


def members(ids: np.ndarray) -> dict[int, np.ndarray]:
    return {int(g): np.flatnonzero(ids == g) for g in np.unique(ids) if g >= 0}


# --- the building blocks, by hand --------------------------------------------------------------


def test_formation_offsets_abreast_across_the_walking_direction():
    east = formation_offsets(3, np.array([0.0, 0.0]), np.array([5.0, 0.0]), 0.8)
    np.testing.assert_allclose(east, [[0, -0.8], [0, 0], [0, 0.8]], atol=1e-15)
    north = formation_offsets(2, np.array([1.0, 1.0]), np.array([1.0, 4.0]), 1.0)
    np.testing.assert_allclose(north, [[0.5, 0], [-0.5, 0]], atol=1e-15)
    diagonal = formation_offsets(2, np.zeros(2), np.array([3.0, 3.0]), 0.8)
    assert np.hypot(*(diagonal[1] - diagonal[0])) == pytest.approx(0.8)
    assert diagonal[0] @ np.array([1.0, 1.0]) == pytest.approx(0.0)  # perpendicular
    same_spot = formation_offsets(2, np.ones(2), np.ones(2), 0.8)
    np.testing.assert_allclose(same_spot, [[-0.4, 0], [0.4, 0]])


def test_group_sizes_use_the_fraction():
    rng = np.random.default_rng(0)
    # floor(0.5 * 5 + 1/2) = 3 humans meant for groups of exactly 3: one group.
    assert draw_group_sizes(5, GroupConfig(sizes=(3, 3), fraction=0.5), rng) == [3]
    # 7 humans, all meant for pairs: three pairs, one left over walks alone.
    assert draw_group_sizes(7, GroupConfig(sizes=(2, 2), fraction=1.0), rng) == [2, 2, 2]
    # Too few for one group.
    assert draw_group_sizes(3, GroupConfig(sizes=(2, 3), fraction=0.3), rng) == []
    for _ in range(50):
        sizes = draw_group_sizes(10, GroupConfig(sizes=(2, 4), fraction=0.8), rng)
        assert all(2 <= s <= 4 for s in sizes)
        assert 8 - 1 <= sum(sizes) <= 8  # at most round(0.8 * 10); less than 2 left over


# --- spawning in episodes ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [
        {"scenario": "circle_crossing", "num_humans": 6},
        {"scenario": "square_crossing", "num_humans": 7},
        {"scenario": "group_crossing", "num_humans": 8},
    ],
)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_members_start_close_abreast_and_share_a_goal(kwargs, seed):
    ep = reset_episode(seed, **{**SF_GROUPS, **kwargs})
    starts, goals, ids = ep.human_starts, ep.human_goals, ep.human_group_ids
    assert ids.shape == (kwargs["num_humans"],) and ids.dtype == np.int64
    groups = members(ids)
    assert groups and all(2 <= len(m) <= 3 for m in groups.values())
    assert sum(len(m) for m in groups.values()) >= kwargs["num_humans"] - 1
    for m in groups.values():
        travel = goals[m] - starts[m]
        np.testing.assert_allclose(travel, np.repeat(travel[:1], len(m), axis=0), atol=1e-12)
        gaps = np.linalg.norm(np.diff(starts[m], axis=0), axis=1)
        np.testing.assert_allclose(gaps, 0.8, atol=1e-12)  # neighbours abreast, 0.8 m apart
        np.testing.assert_allclose(np.linalg.norm(np.diff(goals[m], axis=0), axis=1), 0.8)
        across = np.diff(starts[m], axis=0) @ travel[0]
        np.testing.assert_allclose(across, 0.0, atol=1e-9)  # side by side, not in file
    # Everyone else keeps the spacing rule, starts and goals, and clears the robot's start.
    for points, robot in ((starts, ep.routes[0][0]), (goals, ep.routes[0][1][0])):
        for i in range(len(ids)):
            assert np.hypot(*(points[i] - robot)) >= MIN_GAP_M
            for j in range(i + 1, len(ids)):
                if ids[i] < 0 or ids[i] != ids[j]:
                    assert np.hypot(*(points[i] - points[j])) >= MIN_GAP_M
                else:
                    assert np.hypot(*(points[i] - points[j])) >= 0.8 - 1e-12  # no overlap


def test_group_ids_reach_the_human_policies():
    ep = reset_episode(4, scenario="group_crossing", **SF_GROUPS)
    state = ep.crowd_state()
    np.testing.assert_array_equal(state.group_ids, ep.human_group_ids)
    alone = reset_episode(4, scenario="circle_crossing", human_policy="social_force")
    assert alone.crowd_state().group_ids.size == 0  # no group terms at all
    np.testing.assert_array_equal(alone.human_group_ids, np.full(5, -1))


def test_same_seed_same_groups_and_episode():
    def run(seed):
        env = gym.make("socnav_envs:GroupCrossing-v0")
        obs, _ = env.reset(seed=seed)
        ep = env.unwrapped.episode
        trace = [ep.human_group_ids.tobytes(), ep.human_starts.tobytes(), obs["humans"].tobytes()]
        for k in range(40):
            obs, reward, terminated, truncated, _ = env.step(k % 80)
            trace += [obs["humans"].tobytes(), np.float64(reward).tobytes()]
            if terminated or truncated:
                break
        return trace

    assert run(3) == run(3)
    assert run(3) != run(4)


def test_without_the_option_the_draws_are_the_scenarios_own():
    cfg = EnvConfig(human_policy="social_force", num_humans=6)
    ep = Episode(cfg)
    ep.reset(np.random.default_rng(9))
    start, goals = ep.routes[0]
    rng = np.random.default_rng(9)  # a fixed crowd size draws nothing before the placement
    expected = make_scenario(cfg).sample_humans(6, rng, start[None], goals[:1])
    np.testing.assert_array_equal(ep.human_starts, expected[0])
    np.testing.assert_array_equal(ep.human_goals, expected[1])


def test_groups_walk_together_in_group_crossing():
    # The largest distance of a member from its group's centre over 10 s: with the group terms
    # (measured 0.86-1.20 m on these seeds; a triple starts at 0.8 m) the groups stay tighter
    # than the same crowds without them (factors 0: 1.17-1.54 m).
    def spread(seed, social_force):
        env = gym.make("socnav_envs:GroupCrossing-v0", robot_visible=False,
                       social_force=social_force)  # fmt: skip
        env.reset(seed=seed)
        ep = env.unwrapped.episode
        ids = ep.human_group_ids
        worst = 0.0
        for _ in range(40):
            env.step(0)
            pos = ep.world.positions[1:]
            for m in members(ids).values():
                centre = pos[m].mean(axis=0)
                worst = max(worst, float(np.linalg.norm(pos[m] - centre, axis=1).max()))
        return worst

    off = {"group_coherence_factor_per_s2": 0.0, "group_gaze_strength_mps2": 0.0,
           "group_repulsion_factor_per_s2": 0.0}  # fmt: skip
    for seed in range(6):
        together = spread(seed, {})
        assert together < 1.25
        assert together < spread(seed, off) - 0.2


def test_a_robot_cutting_through_a_group_is_counted():
    # Seed 0: the robot walks straight up into the triple that crosses from the left (see
    # docs/img/scenarios/group_crossing.png); the same crowd without groups counts nothing.
    def intrusions(**kwargs):
        env = gym.make("socnav_envs:GroupCrossing-v0", **kwargs)
        env.reset(seed=0)
        for _ in range(100):
            *_, terminated, truncated, info = env.step(4 * 16 + 4)  # full speed, +y
            if terminated or truncated:
                return info["metrics"]["group_intrusions"]
        raise AssertionError("the episode did not end")

    assert intrusions() == 1
    assert intrusions(groups=None) == 0


# --- the env -------------------------------------------------------------------------------------


@pytest.mark.parametrize("kwargs", [{}, {"observation": "flat"}, {"num_humans": (3, 7)}])
def test_group_crossing_passes_check_env(kwargs):
    env = gym.make("socnav_envs:GroupCrossing-v0", **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_group_crossing_defaults_and_overrides():
    env = gym.make("socnav_envs:GroupCrossing-v0")
    cfg = env.unwrapped.config
    assert cfg.scenario == "group_crossing" and cfg.human_policy == "social_force"
    assert cfg.groups == GroupConfig(sizes=(2, 3), fraction=1.0)
    assert (cfg.num_humans, cfg.humans_return, cfg.time_limit_per_goal_s) == (6, False, 20.0)
    pairs = gym.make("socnav_envs:GroupCrossing-v0", groups={"sizes": (2, 2), "fraction": 1.0})
    pairs.reset(seed=0)
    ids = pairs.unwrapped.episode.human_group_ids
    np.testing.assert_array_equal(ids, [0, 0, 1, 1, 2, 2])
    # Humans cross the robot's path: they walk along x, from one side to the other.
    ep = env.unwrapped.episode
    env.reset(seed=5)
    travel = ep.human_goals - ep.human_starts
    np.testing.assert_allclose(np.abs(travel[:, 0]), 12.0)
    np.testing.assert_allclose(travel[:, 1], 0.0)
    assert (np.sign(ep.human_starts[:, 0]) != np.sign(ep.human_goals[:, 0])).all()


def test_group_crossing_vector_env_is_bit_identical_to_single_envs():
    vec = gym.make_vec("socnav_envs:GroupCrossing-v0", num_envs=3,
                       vectorization_mode="vector_entry_point")  # fmt: skip
    singles = [gym.make("socnav_envs:GroupCrossing-v0").unwrapped for _ in range(3)]
    obs, _ = vec.reset(seed=7)
    for i, env in enumerate(singles):
        single_obs, _ = env.reset(seed=7 + i)
        assert obs["humans"][i].tobytes() == single_obs["humans"].tobytes()
    for k in range(30):
        actions = np.array([(k * 7 + i) % 80 for i in range(3)])
        obs, rewards, terminated, truncated, _ = vec.step(actions)
        for i, env in enumerate(singles):
            single_obs, reward, term, trunc, _ = env.step(int(actions[i]))
            if terminated[i] or truncated[i]:
                assert (term, trunc) == (bool(terminated[i]), bool(truncated[i]))
                continue
            assert obs["humans"][i].tobytes() == single_obs["humans"].tobytes()
            assert rewards[i] == reward
        if (terminated | truncated).any():
            break


def test_renderer_joins_group_members_with_a_line():
    env = gym.make("socnav_envs:GroupCrossing-v0", render_mode="rgb_array")
    env.reset(seed=0)
    state = env.unwrapped.render_state()
    renderer = Renderer()
    ids = state.human_group_ids
    a, b = members(ids)[0][:2]  # neighbours, 0.8 m apart: a 0.2 m gap between their discs
    mid = renderer.to_pixels((state.human_positions[a] + state.human_positions[b]) / 2,
                             state.arena_half_size_m)  # fmt: skip
    with_links = renderer.render(state)
    without = renderer.render(dataclasses.replace(state, human_group_ids=None))
    assert tuple(with_links[mid[1], mid[0]]) == GROUP_LINK_COLOUR
    assert tuple(without[mid[1], mid[0]]) != GROUP_LINK_COLOUR
    with pytest.raises(ValueError, match="human_group_ids"):
        renderer.render(dataclasses.replace(state, human_group_ids=ids[:-1]))


# --- bad input ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("groups", "match"),
    [
        ({"sizes": (1, 3)}, "sizes"),
        ({"sizes": (3, 2)}, "sizes"),
        ({"sizes": 2}, "sizes"),
        ({"sizes": (2.0, 3)}, "sizes"),
        ({"fraction": 0.0}, "fraction"),
        ({"fraction": 1.5}, "fraction"),
        ({"fraction": float("nan")}, "fraction"),
        ({"member_spacing_m": -1.0}, "member_spacing_m"),
        ({"member_spacing_m": 0.5}, "two human radii"),
        ({"size": (2, 3)}, "unknown GroupConfig key"),
        ("pairs", "groups="),
    ],
)
def test_bad_group_options_are_rejected(groups, match):
    with pytest.raises(ConfigError, match=match):
        EnvConfig(human_policy="social_force", groups=groups)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"human_policy": "orca"},
        {"human_policy": {"orca": 0.5, "social_force": 0.5}},
        {"human_policy": ("social_force", "orca"), "num_humans": 2},
        {
            "human_policy": "social_force",
            "context_shift": [{"from_goal": 0, "human_policy": "orca"}],
        },
    ],
)
def test_groups_with_orca_humans_are_rejected(kwargs):
    with pytest.raises(ConfigError, match="ORCA groups are not supported"):
        EnvConfig(groups={}, **kwargs)
    with pytest.raises(ConfigError, match="groups=None"):
        gym.make("socnav_envs:GroupCrossing-v0", **kwargs)
    EnvConfig(**kwargs)  # fine without groups


def test_groups_with_a_replayed_crowd_are_rejected():
    with pytest.raises(ConfigError, match="replayed crowd"):
        EnvConfig(scenario="replay", human_policy="social_force", groups={})


def test_linear_and_static_humans_may_walk_in_groups():
    ep = reset_episode(0, human_policy={"linear": 0.5, "static": 0.5}, groups={})
    assert (ep.human_group_ids >= 0).any()


def test_a_crowd_that_cannot_fit_says_so():
    scenario = make_scenario(EnvConfig(circle_radius_m=0.5, start_noise_m=0.0))
    with pytest.raises(RuntimeError, match=r"group 0 \(3 members\)"):
        sample_grouped_humans(
            scenario,
            GroupConfig(sizes=(3, 3), fraction=1.0),
            6,
            np.random.default_rng(0),
            np.zeros((1, 2)),
            np.zeros((1, 2)),
        )
