"""The bundled observation-only SARL with a crowd motion model (``sarl-mm``, issue 22)."""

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
from socnav_agents.sarl.motion_model import MotionModelConfig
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
