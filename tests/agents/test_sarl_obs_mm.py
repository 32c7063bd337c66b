"""The bundled observation-only SARL with a crowd motion model (``sarl-mm``)."""

import json
import shutil

import gymnasium as gym
import numpy as np
import pytest

from socnav_agents import load_pretrained
from socnav_agents.benchmark.policy_specs import (
    BUILTIN_POLICIES,
    build_policy_object,
    parse_policy_spec,
    policy_information,
)
from socnav_agents.common.checkpoints import CheckpointError
from socnav_agents.sarl.motion_model import CrowdMotionModel, MotionModelConfig
from socnav_agents.sarl.pretrained import PRETRAINED_DIR, load_sarl, load_sarl_mm


def sf_env():
    return gym.make("CircleCrossing-v0", num_humans=6, human_policy="social_force")


def test_loads_and_predicts_from_observations_alone():
    model = load_pretrained("sarl-mm")
    assert model.information == "observations" and not model.query_env
    assert model.policy.motion_model.online
    env = sf_env()
    obs, _ = env.reset(seed=4)
    a, _ = model.predict(obs)  # no env anywhere
    b, _ = load_pretrained("sarl-mm").predict(obs, env=sf_env())  # an env is ignored
    assert int(a) == int(b)
    size = sum(p.stat().st_size for p in PRETRAINED_DIR.glob("sarl-mm.*"))
    assert size < 5 * 2**20
    assert not load_sarl_mm(online=False).policy.motion_model.online


def test_query_env_is_refused():
    with pytest.raises(ValueError, match="observation-only"):
        load_pretrained("sarl-mm", query_env=True)


def test_checkpoint_motion_model_is_validated(tmp_path):
    for suffix in (".json", ".safetensors"):
        shutil.copy(PRETRAINED_DIR / f"sarl-mm{suffix}", tmp_path / f"m{suffix}")
    sidecar = json.loads((tmp_path / "m.json").read_text())
    sidecar["policy_kwargs"]["motion_model"]["forgetting"] = 1.5
    (tmp_path / "m.json").write_text(json.dumps(sidecar))
    with pytest.raises(CheckpointError, match="forgetting=1.5"):
        load_sarl_mm(tmp_path / "m")
    with pytest.raises(CheckpointError, match="holds no crowd motion model"):
        load_sarl_mm(PRETRAINED_DIR / "sarl-obs")


def lookahead_q(model, obs, env=None):
    return model.policy.lookahead(obs, env).q_values[0]


def test_constant_velocity_choice_is_the_constant_velocity_lookahead():
    # Frozen at the ETH/UCY fit the model predicts constant velocity (the offline choice), so
    # the lookahead is the plain observation-only one of the same weights, exactly.
    mm = load_sarl_mm(online=False)
    assert int(np.argmin(mm.policy.motion_model_config["prior_errors"])) == 0
    cv = load_sarl(query_env=False)
    env = sf_env()
    obs, _ = env.reset(seed=2)
    for _ in range(5):
        np.testing.assert_array_equal(lookahead_q(mm, obs), lookahead_q(cv, obs))
        obs, *_ = env.step(int(cv.predict(obs)[0]))


def test_exact_model_gives_the_privileged_lookahead():
    # A motion model holding only the env's social-force parameters predicts the humans'
    # coming velocities (once each intent is inferred), so its lookahead is the privileged one
    # (query_env: the env's own human policies) up to float32 rounding of the observation and
    # the turn of each goal direction over one step, which the one-step intent misses.
    cfg = MotionModelConfig(
        relaxation_times_s=(0.5,),
        human_strengths_mps2=(5.1,),
        robot_factors=(1.0,),
        prior_errors=(1.0, 0.0),
    )
    mm = load_sarl(query_env=False)
    mm.policy_kwargs = {**mm.policy_kwargs, "motion_model": cfg.to_dict(), "motion_online": False}
    weights = mm.policy.value_net.state_dict()
    mm._setup_model()
    mm.policy.value_net.load_state_dict(weights)
    env = gym.make("CircleCrossing-v0", num_humans=1, human_policy="social_force")
    oracle = load_sarl(env=env, query_env=True)
    obs, _ = env.reset(seed=0)
    model_err, cv_err = [], []
    for k in range(6):
        q_mm = lookahead_q(mm, obs)
        velocities = mm.policy.motion_model._tracks[0].pred[1]
        if k >= 1:
            truth = env.unwrapped.human_step_velocities()
            model_err.append(np.abs(velocities[0] - truth[0]).max())
            cv_err.append(np.abs(obs["humans"][0, 2:4] - truth[0]).max())
            np.testing.assert_allclose(q_mm, lookahead_q(oracle, obs, env), atol=1e-3)
        obs, _, term, trunc, _ = env.step(int(oracle.predict(obs, env=env)[0]))
        assert not (term or trunc)
    # Off by the turn of the goal direction over a step and float32 rounding only.
    assert max(model_err) < 1e-3 and max(cv_err) > 10 * max(model_err)


def test_reset_drops_the_episode_and_benchmark_builtin():
    model = load_pretrained("sarl-mm")
    env = sf_env()
    obs, _ = env.reset(seed=1)
    for _ in range(4):
        obs, *_ = env.step(int(model.predict(obs)[0]))
    assert model.policy.motion_model.scores().any()
    model.reset()
    np.testing.assert_array_equal(
        model.policy.motion_model.scores(), model.policy.motion_model_config["prior_errors"]
    )
    assert BUILTIN_POLICIES["sarl-mm"] == ("pretrained", "sarl-mm")
    built = build_policy_object(parse_policy_spec("sarl-mm"), env)
    assert policy_information(built, "sarl-mm") == "observations"


def margin_lookahead(margin_m, min_robot_strength=0.0):
    """The bundled sarl-mm's lookahead with a social-force motion model of margin ``margin_m``
    (chosen: its offline score is the lower; robot repulsion A_r = 5.1 m/s², the margin's
    threshold ``min_robot_strength``) for a robot at the origin and a human standing 0.4 m
    (edge to edge) ahead of it."""
    model = load_sarl_mm()
    cfg = MotionModelConfig(
        relaxation_times_s=(0.5,),
        human_strengths_mps2=(5.1,),
        robot_factors=(1.0,),
        prior_errors=(1.0, 0.0),
        margin_m=margin_m,
        margin_min_robot_strength_mps2=min_robot_strength,
    )
    model.policy.motion_model = CrowdMotionModel(cfg)
    humans = np.zeros((2, 5), dtype=np.float32)
    humans[0] = [0.0, 1.0, 0.0, 0.0, 0.3]
    obs = {
        "robot": np.array([0, 0, 0, 0, 0.3, 4.0, 0.0, 1.0, 0], dtype=np.float32),
        "humans": humans,
        "mask": np.array([1, 0], dtype=np.float32),
    }
    return model.policy.lookahead(obs), model.policy.kinematics


def test_motion_model_margin_counts_near_passes_as_collisions():
    plain, kin = margin_lookahead(0.0)
    near, _ = margin_lookahead(0.3)
    vel = plain.velocities[0]
    towards = int(np.argmax(vel[:, 1]))  # full speed at the human: edge 0.4 -> 0.15 m
    away = int(np.argmin(vel[:, 1]))
    assert not plain.terminal.any()  # nothing overlaps within a step
    assert near.terminal[0, towards] and not near.terminal[0, away]
    assert near.rewards[0, towards] == -0.25  # the collision reward
    # A margin every candidate falls within leaves the choice to the real overlaps.
    every, _ = margin_lookahead(2.0)
    np.testing.assert_array_equal(every.terminal, plain.terminal)
    np.testing.assert_array_equal(every.q_values, plain.q_values)


def test_motion_model_margin_only_under_a_strong_enough_robot_repulsion():
    plain, _ = margin_lookahead(0.0)
    near, _ = margin_lookahead(0.3)
    # The chosen candidate's A_r is 5.1 m/s²: a threshold at it keeps the margin, above it
    # the lookahead is the margin-free one exactly.
    kept, _ = margin_lookahead(0.3, min_robot_strength=5.1)
    dropped, _ = margin_lookahead(0.3, min_robot_strength=5.2)
    np.testing.assert_array_equal(kept.terminal, near.terminal)
    np.testing.assert_array_equal(kept.q_values, near.q_values)
    np.testing.assert_array_equal(dropped.terminal, plain.terminal)
    np.testing.assert_array_equal(dropped.q_values, plain.q_values)
    assert near.terminal.any() and not plain.terminal.any()


def test_bundled_file_saves_back_byte_for_byte(tmp_path):
    from socnav_agents.sarl.pretrained import save_pretrained

    model = load_sarl_mm()
    save_pretrained(model, tmp_path / "sarl-mm", record=model.pretrained_record)
    for suffix in (".json", ".safetensors"):
        got = (tmp_path / "sarl-mm").with_suffix(suffix).read_bytes()
        assert got == (PRETRAINED_DIR / "sarl-mm").with_suffix(suffix).read_bytes(), suffix


def test_same_seed_same_episode_with_or_without_reset():
    def actions(model, reset):
        env = sf_env()
        out = []
        for seed in (5, 6):
            if reset:
                model.reset()
            obs, _ = env.reset(seed=seed)
            for _ in range(25):
                a = int(model.predict(obs)[0])
                out.append(a)
                obs, _, term, trunc, _ = env.step(a)
                if term or trunc:
                    break
        return out

    model = load_pretrained("sarl-mm")
    first = actions(model, reset=True)
    assert actions(model, reset=True) == first
    # Without reset() the jump to the next episode's crowd is detected: the same actions.
    fresh = load_pretrained("sarl-mm")
    assert actions(fresh, reset=False) == first
    assert fresh.policy.motion_model.episodes_detected >= 1


def test_bundled_orca_candidates_predict_orca_humans_better_than_constant_velocity():
    # v3: the bundled model holds two ORCA candidates (horizon 5 s; "observed", "fastest")
    # after the 25 of v2. Among the env's ORCA humans (the robot visible to them) their summed
    # one-step loss is below constant velocity's; no margin while one of them predicts.
    model = load_pretrained("sarl-mm")
    mm = model.policy.motion_model
    assert mm.config.candidates()[25:] == [("orca", 5.0, "observed"), ("orca", 5.0, "fastest")]
    env = gym.make("CircleCrossing-v0", num_humans=5, human_policy="orca", robot_visible=True)
    obs, _ = env.reset(seed=7)
    model.reset()
    for _ in range(30):
        action, _ = model.predict(obs)
        if mm.last_choice[0] >= 25:
            assert mm.last_margin_m[0] == 0.0
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    assert mm.error_count > 50
    assert mm.error_sum[25] < mm.error_sum[0]
