"""SOCSARL / SOCSARL-OL: the combination rule, the online loop, resets, loading."""

from __future__ import annotations

import dataclasses
import json
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import TINY_NET

import socnav_envs  # noqa: F401
from socnav_agents import load_pretrained
from socnav_agents.sarl import SARL
from socnav_agents.social import SocialModule, load_bundled_social_module
from socnav_agents.social.online import AdaptationEvent
from socnav_agents.socsarl import NumpySocialScorer, SocialNavigationPolicy, load_socsarl
from socnav_agents.socsarl.checkpoint import SarlBase

DT = 0.25


@pytest.fixture(scope="module")
def tiny_sarl():
    """An untrained tiny SARL: the wrapper's plumbing does not depend on its quality."""
    env = gym.make("CircleCrossing-v0", num_humans=2)
    return SARL("SarlPolicy", env, policy_kwargs={"net_arch": TINY_NET}, seed=0)


def constant_module(bias: float = 2.0) -> SocialModule:
    """Paper-preset S whose output is sigmoid(bias) for every tracklet."""
    torch.manual_seed(0)
    module = SocialModule()
    last = module.head[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.fill_(bias)
    return module.eval()


def observation(t: int, zigzag: bool) -> dict[str, np.ndarray]:
    """Step t of a constructed history: robot walking +y, 2 humans (straight or zigzag)."""
    robot = np.array([0.0, -4.0 + 0.125 * t, 0.0, 0.5, 0.3, 0.0, 4.0, 1.0, 0.0])
    humans = np.zeros((2, 5))
    for i, x0 in enumerate((-2.0, 2.0)):
        dx = 0.25 * (1 if t % 2 else -1) if zigzag else 0.0
        humans[i] = [x0 + dx, 3.0 - 0.1 * t, 0.0, -0.4, 0.3]
    return {"robot": robot, "humans": humans, "mask": np.ones(2)}


def run(policy, steps: int, zigzag: bool, start: int = 0):
    for t in range(start, start + steps):
        policy.predict(observation(t, zigzag))


def same_weights(a: dict, b: dict) -> bool:
    return all(torch.equal(a[k], b[k]) for k in a)


def test_wrong_social_module_triggers_exactly_one_retrain_that_helps(tiny_sarl):
    # S says "social" (0.73) everywhere; zigzagging humans have rho < 0.9 -> label 0: wrong.
    policy = SocialNavigationPolicy(tiny_sarl, constant_module(1.0), online=True, retrain_epochs=50)
    run(policy, 100, zigzag=True)
    assert len(policy.adaptation_checks) == 2  # steps 48 and 96 (3 robot tracklets each)
    (event,) = policy.adaptation_events
    assert event.step == 48 and event.time_s == 48 * DT
    assert event.accuracy_before == 0.0 and event.accuracy_after == 1.0
    assert event.train_accuracy_after > event.train_accuracy_before
    assert event.loss_after < event.loss_before
    assert event.num_checked == 6  # N = 3 x 2 humans
    assert (event.num_human_tracklets, event.num_robot_tracklets, event.data_size) == (6, 3, 9)
    assert not policy.adaptation_checks[1].retrained  # the retrained S is right afterwards


def test_reference_one_gradient_step_lowers_the_loss(tiny_sarl):
    policy = SocialNavigationPolicy(tiny_sarl, constant_module(), online=True)
    run(policy, 48, zigzag=True)
    (event,) = policy.adaptation_events
    assert event.gradient_steps == 1 and event.loss_after < event.loss_before


def test_right_social_module_triggers_no_retrain(tiny_sarl):
    policy = SocialNavigationPolicy(tiny_sarl, constant_module(), online=True)
    run(policy, 100, zigzag=False)  # straight humans: rho = 1 -> social, S agrees
    assert [c.accuracy for c in policy.adaptation_checks] == [1.0, 1.0]
    assert policy.adaptation_events == []


def test_offline_socsarl_never_adapts(tiny_sarl):
    policy = SocialNavigationPolicy(tiny_sarl, constant_module(), online=False)
    before = {k: v.clone() for k, v in policy.social_module.state_dict().items()}
    run(policy, 100, zigzag=True)
    assert policy.adaptation_events == [] and policy.adaptation_checks == []
    assert same_weights(before, policy.social_module.state_dict())


@pytest.mark.parametrize("carry_over", [False, True])
def test_reset_restores_initial_weights_unless_carry_over(tiny_sarl, carry_over):
    given = constant_module()
    given_state = {k: v.clone() for k, v in given.state_dict().items()}
    policy = SocialNavigationPolicy(
        tiny_sarl, given, online=True, carry_over=carry_over, retrain_epochs=5
    )
    run(policy, 48, zigzag=True)
    assert len(policy.adaptation_events) == 1
    adapted = {k: v.clone() for k, v in policy.social_module.state_dict().items()}
    assert not same_weights(adapted, policy.initial_state)
    policy.reset()
    now = policy.social_module.state_dict()
    assert same_weights(now, adapted if carry_over else policy.initial_state)
    assert same_weights(given.state_dict(), given_state)  # the caller's module is untouched
    # episode_start in predict resets as well, and events keep their episode index
    run(policy, 48, zigzag=True)
    policy.predict(observation(0, True), episode_start=np.array([True]))
    assert policy.history_lengths == [1]  # the new episode's first state only
    assert [e.episode for e in policy.adaptation_events] == [0, 1]


def test_social_weight_zero_picks_the_base_actions(tiny_sarl):
    env = gym.make("CircleCrossing-v0", num_humans=2)
    policy = SocialNavigationPolicy(tiny_sarl, social_weight=0.0, online=True)
    obs, _ = env.reset(seed=3)
    policy.reset()
    for _ in range(30):
        action, _ = policy.predict(obs, deterministic=True)
        assert action == tiny_sarl.predict(obs, deterministic=True)[0]
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    assert np.all(policy.last_social_term == 0.0)


def test_social_term_is_zero_before_eleven_states(tiny_sarl):
    policy = SocialNavigationPolicy(tiny_sarl, constant_module(), online=False, combination="paper")
    for t in range(10):
        action, _ = policy.predict(observation(t, False))
        assert np.all(policy.last_social_term == 0.0)
        assert action == tiny_sarl.predict(observation(t, False))[0]
    policy.predict(observation(10, False))
    np.testing.assert_allclose(policy.last_social_term, 0.6 / (1 + np.exp(-2.0)), rtol=1e-5)


def test_last_base_q_and_social_term_give_the_choice(tiny_sarl):
    policy = SocialNavigationPolicy(tiny_sarl, online=False, combination="paper")
    for t in range(14):
        obs = observation(t, zigzag=t % 3 == 0)
        action, _ = policy.predict(obs)
        actions, q = tiny_sarl.policy.action_values(obs)
        np.testing.assert_array_equal(policy.last_actions, actions)
        np.testing.assert_array_equal(policy.last_base_q[0], q)
        assert policy.last_eligible.all()  # the literal rule: every candidate
        both = policy.last_base_q[0] + policy.last_social_term[0]
        assert action == policy.last_actions[np.argmax(both)]
    assert np.ptp(policy.last_social_term) > 0.0  # the real S, on: the term varies


def spread_q_base(spread: float):
    """A base whose Q over 80 candidates is a ramp of ``spread`` (best: action 0)."""

    class Ramp:
        def action_values(self, obs):
            return np.arange(80), -np.linspace(0.0, spread, 80)

    return Ramp()


@pytest.mark.parametrize("delta", [0.0, 0.002, 0.01])
def test_trust_region_chooses_by_s_only_within_delta_of_the_best_q(delta):
    base = spread_q_base(0.04)
    policy = SocialNavigationPolicy(base, online=False, trust_region_delta=delta)
    assert policy.combination == "trust_region"  # the default
    paper = SocialNavigationPolicy(base, online=False, combination="paper")
    q = base.action_values(None)[1]
    within = q >= q.max() - delta
    for t in range(14):
        action, _ = policy.predict(observation(t, zigzag=True))
        paper.predict(observation(t, zigzag=True))
        np.testing.assert_array_equal(policy.last_eligible[0], within)
        assert within[action]  # never outside the trust region
        term = policy.last_social_term[0]
        assert np.all(term[~within] == 0.0)  # S is not scored outside it
        if t >= 10 and within.sum() > 1:  # S scores E exactly as the literal rule does
            np.testing.assert_allclose(term[within], paper.last_social_term[0][within], atol=1e-6)
            assert action == np.flatnonzero(within)[np.argmax((q + term)[within])]
        elif t < 10 or delta == 0.0:
            assert action == 0  # the base's choice
    if delta == 0.01:
        assert within.sum() > 1 and paper.predict(observation(14, True))[0] not in np.flatnonzero(
            within
        )  # the literal rule leaves the region: S dominates a 0.04 spread of Q


def test_combination_options_are_checked(tiny_sarl):
    with pytest.raises(ValueError, match=r"combination='sum' is not valid; allowed: \['trust"):
        SocialNavigationPolicy(tiny_sarl, combination="sum")
    for bad in (-0.001, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="trust_region_delta must be finite and >= 0"):
            SocialNavigationPolicy(tiny_sarl, trust_region_delta=bad)


def test_choice_breakdown_example_records_every_social_step(tmp_path, load_example):
    example = load_example("socsarl_choice_breakdown")
    out = tmp_path / "b.png"
    rec = example.main(["--episodes", "1", "--max-steps", "30", "--plot", str(out)])
    (episode,) = rec.episodes
    assert episode["outcome"] in {"cut", "collision"}
    if episode["outcome"] == "cut":  # the social term is on from the 11th state: steps 11..30
        assert len(rec.follows_social) == len(rec.q_spread) == 20
    summary = rec.summary()
    assert summary["spread of λ·S (median)"] > 0.0
    assert -1.0 <= summary["cos(velocity, goal) (median)"] <= 1.0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit, match="unknown scenario 'nope'"):
        example.main(["--scenario", "nope", "--plot", str(out)])


def test_variants_example_binary_output_adds_lambda_or_nothing(load_example):
    variants = load_example("socsarl_variants")
    env = gym.make("CircleCrossing-v0", num_humans=5)
    policy = variants.binary_output(env=env)
    assert policy.output == "binary" and policy.online
    obs, _ = env.reset(seed=0)
    terms = []
    for _ in range(14):
        action, _ = policy.predict(obs, env=env)
        terms.append(policy.last_social_term)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    values = set(np.unique(np.concatenate(terms)).tolist())
    assert values <= {0.0, 0.6} and 0.6 in values  # λ·round(S): on from the 11th state


def test_variants_example_factories_switch_one_option(load_example, tmp_path, monkeypatch):
    variants = load_example("socsarl_variants")
    env = gym.make("CircleCrossing-v0", num_humans=5)
    expected = {
        "binary_output": ("paper", "binary"),
        "orca_fallback": ("paper", "probability"),
        "delta_0_001": ("trust_region", "probability"),
        "check_every_1": ("trust_region", "probability"),
        "retrain_epochs_10": ("trust_region", "probability"),
    }
    for name, (combination, output) in expected.items():
        policy = getattr(variants, name)(env=env)
        assert (policy.combination, policy.output, policy.online) == (combination, output, True)
    assert variants.orca_fallback(env=env).orca_fallback_radius_m == 2.0
    assert variants.delta_0_003(env=env).trust_region_delta == 0.003
    assert variants.check_every_1(env=env).learner.settings.check_every == 1
    missing = tmp_path / "nope.safetensors"
    monkeypatch.setenv("SOCNAV_UNIT_BUG_S", str(missing))
    with pytest.raises(FileNotFoundError, match="train-unit-bug --out .*nope.safetensors"):
        variants.unit_bug(env=env)


@pytest.mark.slow
def test_variants_example_trains_a_unit_bug_module(load_example, tmp_path, monkeypatch):
    variants = load_example("socsarl_variants")
    # The tests' own copy of an ETH/UCY recording (the shared data folder beside the checkout
    # need not exist where the tests run).
    recording = Path(__file__).parent / "social" / "data" / "crowds_zara01.txt"
    out = variants.train_unit_bug(recording, tmp_path / "s.safetensors", epochs=1)
    monkeypatch.setenv("SOCNAV_UNIT_BUG_S", str(out))
    policy = variants.unit_bug(env=gym.make("CircleCrossing-v0", num_humans=5))
    assert policy.combination == "paper"
    assert torch.equal(policy.social_module.input_scale, torch.ones(4))  # run on metres


def test_candidate_tracklets_match_step_by_step_propagation(tiny_sarl):
    env = gym.make("CircleCrossing-v0", num_humans=0)
    policy = SocialNavigationPolicy(tiny_sarl, online=False)
    obs, _ = env.reset(seed=0)
    positions = [obs["robot"][:2].copy()]
    for t in range(11):
        policy.predict(obs)
        if t < 10:
            obs, *_ = env.step(3 * 16 + (t % 4))
            positions.append(obs["robot"][:2].copy())
    velocities = tiny_sarl.policy.lookahead(obs).velocities[0]
    tracklets = policy.candidate_tracklets(0, velocities)
    assert tracklets.shape == (80, 16, 4)
    observed = np.array(positions)
    np.testing.assert_allclose(tracklets[:, :11, :2], np.broadcast_to(observed, (80, 11, 2)))
    np.testing.assert_allclose(tracklets[0, 1:11, 2:], np.diff(observed, axis=0) / DT, atol=1e-9)
    for a in (0, 37, 79):  # the env itself, stepped 5 times with action a
        sim = gym.make("CircleCrossing-v0", num_humans=0)
        o, _ = sim.reset(seed=0)
        for t in range(10):
            o, *_ = sim.step(3 * 16 + (t % 4))
        prev = o["robot"][:2].copy()
        for k in range(5):
            o, *_ = sim.step(a)
            np.testing.assert_allclose(tracklets[a, 11 + k, :2], o["robot"][:2], atol=1e-6)
            np.testing.assert_allclose(
                tracklets[a, 11 + k, 2:], (o["robot"][:2] - prev) / DT, atol=1e-5
            )
            prev = o["robot"][:2].copy()


def assert_scorer_matches(scorer, module, x):
    """Full tracklets, and candidates sharing their 11 observed points, against the module."""
    np.testing.assert_allclose(scorer.probabilities(x), module.score(x), atol=1e-5)
    shared = x.copy()
    shared[:, :11] = x[0, :11]
    np.testing.assert_allclose(
        scorer.candidate_probabilities(shared[0, :11], shared[:, 11:]),
        module.score(shared),
        atol=1e-5,
    )


def test_numpy_scorer_matches_torch_module():
    x = np.random.default_rng(0).normal(size=(80, 16, 4))
    for module in (load_bundled_social_module(), SocialModule(preset="reference").eval()):
        assert_scorer_matches(NumpySocialScorer(module), module, x)


def test_numpy_scorer_applies_the_module_input_scale():
    # A module trained with a data-derived input scale (train's input-scale option) divides its
    # input by it inside logits(); the NumPy mirror must too, also after the scale changes.
    x = np.random.default_rng(1).normal(size=(80, 16, 4))
    module = load_bundled_social_module()
    scorer = NumpySocialScorer(module)
    scorer.probabilities(x)  # cache the weights at scale 1
    module.set_input_scale(np.array([2.0, 3.0, 0.5, 4.0]))
    assert not np.allclose(module.score(x), load_bundled_social_module().score(x), atol=1e-3)
    assert_scorer_matches(scorer, module, x)


def test_binary_output_and_torch_inference_agree(tiny_sarl):
    a = SocialNavigationPolicy(tiny_sarl, online=False, output="binary", inference="numpy")
    b = SocialNavigationPolicy(tiny_sarl, online=False, output="binary", inference="torch")
    for t in range(12):
        assert a.predict(observation(t, True))[0] == b.predict(observation(t, True))[0]
    assert set(np.unique(a.last_social_term)) <= {0.0, 0.6}
    np.testing.assert_array_equal(a.last_social_term, b.last_social_term)


def test_action_values_only_base_uses_env_kinematics(tiny_sarl):
    class OnlyActionValues:
        def action_values(self, obs):
            return tiny_sarl.policy.action_values(obs)

    full = SocialNavigationPolicy(tiny_sarl, online=False)
    thin = SocialNavigationPolicy(OnlyActionValues(), online=False)
    for t in range(14):
        assert full.predict(observation(t, True))[0] == thin.predict(observation(t, True))[0]
    np.testing.assert_allclose(full.last_social_term, thin.last_social_term)
    with pytest.raises(TypeError, match="action_values"):
        SocialNavigationPolicy(object())


def test_orca_fallback_is_an_option(tiny_sarl):
    from socnav_agents.baselines.reactive import ORCAPolicy

    obs = observation(0, False)  # humans 2 m away sideways, 7 m ahead: none within 1 m
    policy = SocialNavigationPolicy(tiny_sarl, online=False, orca_fallback_radius_m=1.0)
    assert policy.predict(obs)[0] == ORCAPolicy().predict(obs)[0]
    assert policy.last_used_orca.tolist() == [True]


def test_events_have_the_documented_fields_and_reach_the_logger(tiny_sarl):
    class Recorder:
        def __init__(self):
            self.records, self.dumps = {}, []

        def record(self, key, value):
            self.records[key] = value

        def dump(self, step):
            self.dumps.append(step)

    logger = Recorder()
    policy = SocialNavigationPolicy(tiny_sarl, constant_module(), online=True, logger=logger)
    run(policy, 48, zigzag=True)
    (event,) = policy.adaptation_events
    documented = {
        "episode", "step", "total_step", "time_s", "accuracy_before", "accuracy_after",
        "train_accuracy_before", "train_accuracy_after", "loss_before", "loss_after",
        "num_checked", "num_human_tracklets", "num_robot_tracklets", "data_size",
        "gradient_steps", "duration_s",
    }  # fmt: skip
    assert {f.name for f in dataclasses.fields(AdaptationEvent)} == documented
    assert set(event.to_dict()) == documented and event.duration_s > 0
    assert logger.records["social/accuracy_before"] == 0.0 and logger.dumps == [48]


def test_online_rejects_batches_and_bad_options(tiny_sarl):
    policy = SocialNavigationPolicy(tiny_sarl, online=True)
    batch = {k: np.stack([v, v]) for k, v in observation(0, False).items()}
    with pytest.raises(ValueError, match="one env at a time"):
        policy.predict(batch)
    actions, _ = SocialNavigationPolicy(tiny_sarl, online=False).predict(batch)
    assert actions.shape == (2,)
    with pytest.raises(ValueError, match="inference"):
        SocialNavigationPolicy(tiny_sarl, inference="jax")
    with pytest.raises(ValueError, match="output"):
        SocialNavigationPolicy(tiny_sarl, output="logit")
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match=r"num_threads must be None or an int >= 1, got "):
            SocialNavigationPolicy(tiny_sarl, num_threads=bad)
    threads = SocialNavigationPolicy(tiny_sarl, online=False, num_threads=np.int64(2)).num_threads
    assert type(threads) is int and threads == 2  # stored as a plain int (the JSON records it)


def test_seeded_runs_are_deterministic(tiny_sarl):
    def events():
        p = SocialNavigationPolicy(
            tiny_sarl, constant_module(), retrain_epochs=3, retrain_batch_size=4, seed=7
        )
        run(p, 48, zigzag=True)
        return [(e.loss_after, e.accuracy_after) for e in p.adaptation_events]

    assert events() == events()


def test_bundled_social_module_loads_without_pickle(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("unpickling is not allowed")

    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(torch, "load", refuse)
    module = load_pretrained("social_module")
    assert isinstance(module, SocialModule) and not module.training
    assert load_pretrained("social_module", output="binary").config.output == "binary"


def test_pretrained_socsarl_loaders(tmp_path):
    online = load_pretrained("socsarl-ol")
    fixed = load_pretrained("socsarl", social_weight=0.3)
    assert online.online and not fixed.online and fixed.social_weight == 0.3
    env = gym.make("CircleCrossing-v0", num_humans=3)
    obs, _ = env.reset(seed=0)
    online.reset()
    assert env.action_space.contains(int(online.predict(obs, deterministic=True, env=env)[0]))
    with pytest.raises(FileNotFoundError, match="SOCSARL needs SARL weights"):
        load_socsarl(sarl_path=tmp_path / "missing")


def episode_actions(policy, env, seed: int, steps: int = 40) -> list[int]:
    policy.reset()
    obs, _ = env.reset(seed=seed)
    actions = []
    for _ in range(steps):
        action, _ = policy.predict(obs, env=env)
        actions.append(int(action))
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    return actions


def test_save_load_round_trip_is_pickle_free_and_checked(tmp_path):
    from socnav_agents.social.network import CheckpointError

    env = gym.make("CircleCrossing-v0", num_humans=5)
    policy = load_pretrained("socsarl-ol", env=env, trust_region_delta=0.003, check_every=1)
    out = policy.save(tmp_path / "ol")
    assert out == tmp_path / "ol.json"
    record = json.loads(out.read_text())
    assert record["base"]["path"] is None and record["options"]["trust_region_delta"] == 0.003
    for f in (tmp_path / "ol.social.safetensors", tmp_path / "ol.social.json"):
        assert f.exists() and not f.read_bytes().startswith(b"\x80")  # not a pickle
    again = SocialNavigationPolicy.load(tmp_path / "ol", env=env)
    assert (again.combination, again.trust_region_delta, again.learner.settings.check_every) == (
        "trust_region",
        0.003,
        1,
    )
    assert episode_actions(again, env, 5) == episode_actions(policy, env, 5)
    # a custom base cannot be named: refuse rather than write a checkpoint that cannot load
    with pytest.raises(ValueError, match="pass sarl_path="):
        SocialNavigationPolicy(load_pretrained("sarl"), online=False).save(tmp_path / "x")
    # tampering and foreign content are refused, naming the file
    bad = dict(record, options={**record["options"], "lambda": 1})
    (tmp_path / "ol.json").write_text(json.dumps(bad))
    with pytest.raises(CheckpointError, match=r"ol\.json: unknown option\(s\) \['lambda'\]"):
        SocialNavigationPolicy.load(tmp_path / "ol")
    (tmp_path / "ol.json").write_text("{")
    with pytest.raises(CheckpointError, match=r"ol\.json: not a readable SOCSARL checkpoint"):
        SocialNavigationPolicy.load(tmp_path / "ol")
    (tmp_path / "ol.json").write_text(json.dumps(record))
    weights = tmp_path / "ol.social.safetensors"
    weights.write_bytes(weights.read_bytes()[:-8] + b"\x00" * 8)
    with pytest.raises(CheckpointError, match="ol.social"):
        SocialNavigationPolicy.load(tmp_path / "ol")
    with pytest.raises(CheckpointError, match="no SOCSARL checkpoint"):
        SocialNavigationPolicy.load(tmp_path / "missing")


def test_save_keeps_the_initial_s_unless_carry_over(tiny_sarl, tmp_path):
    sarl = load_pretrained("sarl", query_env=False)  # synthetic observations: no env to query
    for carry in (False, True):
        policy = SocialNavigationPolicy(
            sarl,
            constant_module(1.0),
            online=True,
            carry_over=carry,
            retrain_epochs=50,
            sarl_base=SarlBase(),  # the bundled SARL (save() records it)
        )
        run(policy, 96, zigzag=True)  # adapts S (see test_online_retrain...)
        assert policy.adaptation_events
        policy.save(tmp_path / f"p{carry}")
        loaded = SocialNavigationPolicy.load(tmp_path / f"p{carry}")
        expected = policy.social_module.state_dict() if carry else policy.initial_state
        assert same_weights(loaded.social_module.state_dict(), expected)


def test_non_finite_q_is_an_error_not_an_action():
    class NanBase:
        def action_values(self, obs):
            q = np.zeros(80)
            q[7] = np.nan
            return np.arange(80), q

    policy = SocialNavigationPolicy(NanBase(), online=False)
    with pytest.raises(FloatingPointError, match=r"non-finite Q values \(1 of 80\)"):
        policy.predict(observation(0, False))
