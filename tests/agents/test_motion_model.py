"""The crowd motion model of the observation-only SARL lookahead (socnav_agents.sarl.motion_model):
hand-built crowds whose next velocities are known."""

from pathlib import Path

import numpy as np
import pytest

from socnav_agents.sarl.motion_model import (
    CrowdMotionModel,
    MotionModelConfig,
    fit_prior,
    repulsion,
)
from socnav_envs.core.config import ConfigError
from socnav_envs.humans.social_force import SocialForceConfig, SocialForcePolicy

DT = 0.25
DATA = Path(__file__).parent / "social" / "data"
#: One social-force candidate: the env's own parameters (τ 0.5 s, A 5.1 m/s², robot alike).
TRUE_SF = dict(relaxation_times_s=(0.5,), human_strengths_mps2=(5.1,), robot_factors=(1.0,))


def obs(robot_xyv, humans, mask=None):
    """A parsed batch of one observation: robot (px, py, vx, vy), humans (n, 4) rows."""
    humans = np.asarray(humans, dtype=np.float64)
    n = len(humans)
    h = np.zeros((1, n, 5))
    h[0, :, 0:4] = humans
    h[0, :, 4] = 0.3
    robot = np.zeros((1, 9))
    robot[0, 0:4] = robot_xyv
    robot[0, 4] = 0.3
    robot[0, 7] = 1.0
    m = np.ones((1, n), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)[None]
    return {"robot": robot, "humans": h, "mask": m}


FAR_ROBOT = (1e6, 1e6, 0.0, 0.0)


def test_repulsion_is_the_social_force_models_neighbour_force():
    rng = np.random.default_rng(0)
    p = rng.uniform(-2, 2, (5, 2))
    v = rng.uniform(-1, 1, (5, 2))
    rp, rv = np.array([[0.3, -0.2]]), np.array([[0.5, 0.4]])
    cfg = MotionModelConfig()
    policy = SocialForcePolicy(SocialForceConfig(agent_strength_mps2=1.0))
    policy.indices = np.arange(5)
    env_all = policy.neighbour_force(p, v, rp, rv)
    env_humans = policy.neighbour_force(p, v, np.zeros((0, 2)), np.zeros((0, 2)))
    ours_h = repulsion(p, v, p, v, cfg, exclude_self=True)
    ours_r = repulsion(p, v, rp, rv, cfg, exclude_self=False)
    np.testing.assert_allclose(ours_h, env_humans, atol=1e-12)
    np.testing.assert_allclose(ours_h + ours_r, env_all, atol=1e-12)


def test_intent_inferred_from_one_step_and_prediction_by_hand():
    # One human, nobody near: v goes (1, 0) -> (0.75, 0.25). With τ = 0.5 s the inverted
    # relaxation gives u = v_prev + τ (v − v_prev)/Δt = (0.5, 0.5), and the next velocity is
    # v + Δt (u − v)/τ = (0.625, 0.375).
    cfg = MotionModelConfig(**TRUE_SF, prior_errors=(1.0, 0.0))
    model = CrowdMotionModel(cfg, online=False)
    first = model.step(obs(FAR_ROBOT, [[0.0, 0.0, 1.0, 0.0]]))
    np.testing.assert_allclose(first[0, 0], [1.0, 0.0])  # first sight: constant velocity
    pred = model.step(obs(FAR_ROBOT, [[0.1875, 0.0625, 0.75, 0.25]]))
    np.testing.assert_allclose(pred[0, 0], [0.625, 0.375], atol=1e-12)
    assert model.last_choice.tolist() == [1]


def sf_crowd(steps, robot_visible=True, seed=0):
    """Observations of 4 social-force humans (the env's model, goals hidden from the model)
    around a robot walking at (0.5, 0), and the velocities they walk at next."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-3, 3, (4, 2))
    # Goals far off, so each human's goal direction stays put (the model's intent is last
    # step's, exact when the direction does not turn).
    goals = -p * 1e5
    v = np.zeros((4, 2))
    policy = SocialForcePolicy()
    policy.indices = np.arange(4)
    rp, rv = np.array([-2.0, 0.0]), np.array([0.5, 0.0])
    out = []
    for _ in range(steps):
        agents = (rp[None], rv[None]) if robot_visible else (np.zeros((0, 2)),) * 2
        nxt = policy._desired(
            p, v, goals, np.ones(4), np.full(4, 0.3), *agents, (), DT, np.zeros(0)
        )
        out.append((obs((*rp, *rv), np.concatenate([p, v], axis=1)), nxt))
        p, v = p + nxt * DT, nxt
        rp = rp + rv * DT
    return out


def test_social_force_candidate_predicts_a_social_force_crowd_exactly():
    model = CrowdMotionModel(MotionModelConfig(**TRUE_SF, prior_errors=(1.0, 0.0)), online=False)
    errors = []
    for k, (o, nxt) in enumerate(sf_crowd(12)):
        pred = model.step(o)[0]
        if k >= 1:  # the intent is known after two observations
            errors.append(np.abs(pred - nxt).max())
    assert max(errors) < 1e-6  # the goal direction still turns by ~1e-7 rad a step
    cv = np.mean([np.abs(o["humans"][0, :, 2:4] - n).max() for o, n in sf_crowd(12)[1:]])
    assert cv > 0.01  # the crowd does change its velocities


def test_online_scores_move_from_constant_velocity_to_the_crowds_model():
    cfg = MotionModelConfig(prior_errors=None)  # all zero: constant velocity first
    frozen, online = CrowdMotionModel(cfg, online=False), CrowdMotionModel(cfg, online=True)
    for o, _ in sf_crowd(20):
        frozen.step(o)
        online.step(o)
    assert frozen.last_choice.tolist() == [0]  # frozen: the offline choice throughout
    chosen = cfg.candidates()[int(online.last_choice[0])]
    assert chosen == (0.5, 5.1, 5.1)
    scores = online.scores()
    assert scores[int(online.last_choice[0])] < 1e-6 < scores[0]
    assert online.chosen_error_sum < frozen.chosen_error_sum


def test_online_scores_follow_a_robot_the_crowd_stops_seeing():
    cfg = MotionModelConfig(
        relaxation_times_s=(0.5,), human_strengths_mps2=(5.1,), robot_factors=(1.0, 0.0)
    )
    model = CrowdMotionModel(cfg, online=True)
    for o, _ in sf_crowd(10, robot_visible=False):
        model.step(o)
    assert cfg.candidates()[int(model.last_choice[0])] == (0.5, 5.1, 0.0)


def test_constant_velocity_crowd_keeps_constant_velocity():
    model = CrowdMotionModel(MotionModelConfig(), online=True)
    p = np.array([[0.0, 0.0], [3.0, 1.0]])
    v = np.array([[0.5, 0.0], [0.0, -0.4]])
    for k in range(8):
        pred = model.step(obs(FAR_ROBOT, np.concatenate([p + k * DT * v, v], axis=1)))
        np.testing.assert_allclose(pred[0], v)
    assert model.last_choice.tolist() == [0]
    assert model.scores()[0] == 0.0


def test_huber_score_update_by_hand():
    # Online, ρ = 0.5, c = 0.1 m/s: a human predicted at 1 m/s that stops (error 1 m/s) adds
    # (1 − ρ)·c·(2e − c) = 0.5 · 0.1 · 1.9 = 0.095 to constant velocity's score.
    cfg = MotionModelConfig(forgetting=0.5, huber_mps=0.1)
    model = CrowdMotionModel(cfg, online=True)
    robot = [(1e6 + 0.25 * k, 1e6, 1.0, 0.0) for k in range(3)]  # the robot walks on
    model.step(obs(robot[0], [[0.0, 0.0, 1.0, 0.0]]))
    model.step(obs(robot[1], [[0.25, 0.0, 1.0, 0.0]]))
    assert model.scores()[0] == 0.0
    model.step(obs(robot[2], [[0.25, 0.0, 0.0, 0.0]]))
    assert model.scores()[0] == pytest.approx(0.095)


def test_same_observation_twice_updates_nothing_and_jumps_start_an_episode():
    model = CrowdMotionModel(MotionModelConfig(), online=True)
    crowd = sf_crowd(4)
    for o, _ in crowd[:3]:
        model.step(o)
    before = model.scores()
    again = model.step(crowd[2][0])
    np.testing.assert_array_equal(model.scores(), before)
    assert again.shape == (1, 4, 2)
    jumped = obs(FAR_ROBOT, [[9.0, 9.0, 1.0, 0.0]] * 4)
    jumped["robot"] = crowd[3][0]["robot"]
    pred = model.step(jumped)
    assert model.episodes_detected == 1
    np.testing.assert_allclose(pred[0], [[1.0, 0.0]] * 4)  # a fresh episode: first sight
    model.reset()
    np.testing.assert_array_equal(model.scores(), np.zeros(model.num_candidates))


def test_masked_slots_and_non_finite_rows():
    model = CrowdMotionModel(MotionModelConfig(), online=True)
    o = obs(FAR_ROBOT, [[0.0, 0.0, 1.0, 0.0], [np.nan, 0.0, 0.0, 0.0]], mask=[True, False])
    pred = model.step(o)  # a padded slot's values are never read
    np.testing.assert_allclose(pred[0, 0], [1.0, 0.0])
    bad = obs(FAR_ROBOT, [[0.0, np.inf, 1.0, 0.0]])
    with pytest.raises(ValueError, match="non-finite"):
        model.step(bad)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"relaxation_times_s": (0.5, 0.0)}, "relaxation_times_s holds 0.0"),
        ({"human_strengths_mps2": ()}, "at least one"),
        ({"robot_factors": (-1.0,)}, "robot_factors holds -1.0"),
        ({"forgetting": 1.0}, "forgetting=1.0"),
        ({"huber_mps": 0.0}, "huber_mps=0.0"),
        ({"margin_m": float("nan")}, "margin_m=nan"),
        ({"margin_min_robot_strength_mps2": -1.0}, "margin_min_robot_strength_mps2=-1.0"),
        ({"prior_errors": (0.0, 1.0)}, "prior_errors holds 2 values; the grid has 25"),
        ({"prior_errors": (float("inf"),) * 25}, "prior_errors holds inf"),
    ],
)
def test_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        MotionModelConfig(**kwargs)


def test_config_dict_round_trip_and_unknown_key():
    cfg = MotionModelConfig(forgetting=0.7, prior_errors=tuple(range(25)))
    assert MotionModelConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ConfigError, match="unknown motion_model key"):
        MotionModelConfig.from_dict({"forgeting": 0.7})


def test_fit_prior_constant_velocity_error_by_hand():
    # Constant velocity's offline error is the mean Huber loss of v_{t+1} − v_t over every
    # pedestrian step whose prediction had an inferred intent (the velocity at t is the last
    # step's displacement / Δt; a pair counts from a pedestrian's fourth position on).
    name = str(DATA / "eth_small.txt")
    cfg, summary = fit_prior([name], window_steps=10_000)
    from socnav_envs.replay.scene import load_recording

    losses = []
    for track in load_recording(name).tracks(DT):
        v = np.diff(track.positions, axis=0) / DT
        e = np.linalg.norm(np.diff(v, axis=0), axis=1)[1:]  # its first step has no intent
        losses.extend(np.where(e <= 0.1, e**2, 0.1 * (2 * e - 0.1)))
    assert summary["pairs"] == len(losses) > 0
    assert cfg.prior_errors[0] == pytest.approx(np.mean(losses), abs=1e-6)
    assert len(cfg.prior_errors) == cfg.num_candidates
    with pytest.raises(ValueError, match="window_steps=2"):
        fit_prior([name], window_steps=2)


#: ORCA candidates only (one horizon, the "observed" rule), beside constant velocity.
ORCA_ONLY = dict(
    relaxation_times_s=(0.5,), human_strengths_mps2=(5.1,), robot_factors=(1.0,),
    orca_time_horizons_s=(5.0,), orca_preferred=("observed",),
)  # fmt: skip


def _orca_crowd(steps):
    """Three humans crossing in front of a robot, each step one RVO2 update by the project's
    kernel in which every human prefers its current velocity (and the robot keeps its own):
    the crowd the ORCA candidate's "observed" rule assumes. Returns (robot, humans) per step."""
    from socnav_envs.humans import orca_kernel

    p = np.array([[-2.0, 0.1], [2.0, -0.1], [0.0, -2.0]])
    v = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 0.8]])
    rp, rv = np.array([0.0, 1.5]), np.array([0.0, -0.5])
    radii = np.full(4, 0.3 + 0.01, dtype=np.float32)
    speeds = np.array([1.0, 1.0, 0.8, 10.0], dtype=np.float32)
    params = np.array([10.0, 5.0, 5.0, DT], dtype=np.float32)
    empty = orca_kernel.build_obstacles(())
    out = []
    for _ in range(steps):
        out.append((np.concatenate([rp, rv]), np.concatenate([p, v], axis=1)))
        pos = np.concatenate([p, rp[None]]).astype(np.float32)
        vel = np.concatenate([v, rv[None]]).astype(np.float32)
        new = orca_kernel.orca_velocities(
            pos, vel, vel, radii, speeds, np.arange(4), np.arange(3), params, 10, empty
        ).astype(np.float64)
        p, v = p + DT * new, new
        rp = rp + DT * rv
    return out


def test_orca_candidate_predicts_an_orca_crowd_exactly():
    model = CrowdMotionModel(MotionModelConfig(**ORCA_ONLY))
    assert model.config.candidates() == [None, (0.5, 5.1, 5.1), ("orca", 5.0, "observed")]
    crowd = _orca_crowd(14)
    cv_err, orca_err = [], []
    for k, (robot, humans) in enumerate(crowd[:-1]):
        pred = model.step(obs(robot, humans))[0]
        if k >= 1:  # from the second sight on
            nxt = crowd[k + 1][1][:, 2:4]
            orca_err.append(np.abs(pred - nxt).max() if model.last_choice[0] == 2 else np.inf)
            cv_err.append(np.abs(humans[:, 2:4] - nxt).max())
    # The crowd does avoid (constant velocity is off by more than 5 cm/s at some step), and
    # once the online score has moved to it the ORCA candidate predicts every step to float32
    # rounding.
    assert max(cv_err) > 0.05
    chosen = [e for e in orca_err if np.isfinite(e)]
    assert len(chosen) >= 8 and max(chosen) < 1e-5
    assert model.last_margin_m[0] == 0.0  # no margin under an ORCA candidate


def test_orca_candidate_sees_the_robot():
    # The same first two observations with the robot far away: the humans' predicted
    # velocities differ (ORCA humans avoid the robot reciprocally).
    crowd = _orca_crowd(3)
    near, far = CrowdMotionModel(MotionModelConfig(**ORCA_ONLY)), None
    far = CrowdMotionModel(MotionModelConfig(**ORCA_ONLY))
    for robot, humans in crowd[:2]:
        near.step(obs(robot, humans))
        far.step(obs(FAR_ROBOT, humans))
    orca_near = near._tracks[0].pred[2]
    orca_far = far._tracks[0].pred[2]
    assert np.abs(orca_near - orca_far).max() > 0.01


def test_orca_fastest_rule_walks_back_up_to_speed():
    # One human alone, seen at 1.0 m/s and then slowed to 0.5 m/s along +x: "observed" keeps
    # 0.5, "fastest" predicts (1.0, 0) (nobody within reach, so ORCA returns the preference).
    cfg = MotionModelConfig(**{**ORCA_ONLY, "orca_preferred": ("observed", "fastest")})
    model = CrowdMotionModel(cfg)
    model.step(obs(FAR_ROBOT, [[0.0, 0.0, 1.0, 0.0]]))
    model.step(obs(FAR_ROBOT, [[0.25, 0.0, 0.5, 0.0]]))
    pred = model._tracks[0].pred
    np.testing.assert_allclose(pred[2, 0], [0.5, 0.0], atol=1e-7)
    np.testing.assert_allclose(pred[3, 0], [1.0, 0.0], atol=1e-7)


def test_orca_off_by_default_and_old_dicts_load():
    cfg = MotionModelConfig()
    assert cfg.orca_time_horizons_s == () and cfg.num_candidates == 25
    old = {k: v for k, v in cfg.to_dict().items() if not k.startswith("orca_")}
    assert MotionModelConfig.from_dict(old) == cfg
    on = MotionModelConfig(orca_time_horizons_s=(5.0, 2.0), orca_preferred=("observed", "fastest"))
    assert on.num_candidates == 29
    assert on.candidates()[25:] == [
        ("orca", 5.0, "observed"), ("orca", 5.0, "fastest"),
        ("orca", 2.0, "observed"), ("orca", 2.0, "fastest"),
    ]  # fmt: skip
    assert MotionModelConfig.from_dict(on.to_dict()) == on
    with pytest.raises(ConfigError, match="26 candidates"):
        MotionModelConfig(orca_time_horizons_s=(5.0,), prior_errors=[0.0] * 25)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"orca_time_horizons_s": (5.0, 0.0)}, "orca_time_horizons_s holds 0.0"),
        ({"orca_time_horizons_s": 5.0}, "orca_time_horizons_s=5.0 must be"),
        ({"orca_preferred": ("goal",)}, "orca_preferred holds 'goal'"),
        ({"orca_preferred": ()}, "orca_preferred=\\(\\) must be a non-empty"),
        ({"orca_preferred": "observed"}, "orca_preferred='observed' must be"),
        ({"orca_neighbor_dist_m": 0.0}, "orca_neighbor_dist_m=0.0"),
        ({"orca_max_neighbors": 0}, "orca_max_neighbors=0"),
        ({"orca_max_neighbors": 2.0}, "orca_max_neighbors=2.0"),
    ],
)
def test_orca_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        MotionModelConfig(**kwargs)
