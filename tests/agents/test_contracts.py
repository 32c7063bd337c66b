"""Client contracts of the benchmark and the agents: no silent wrong result, clear errors."""

import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from socnav_agents.benchmark import cli
from socnav_agents.benchmark.bench import run_benchmark
from socnav_agents.benchmark.policy_specs import PolicyError, parse_policy_spec
from socnav_agents.benchmark.runner import run_episodes
from socnav_agents.benchmark.suite import SCENARIOS, BenchmarkScenario

FIXTURES = Path(__file__).with_name("bench_fixtures.py")
TINY = BenchmarkScenario(
    name="tiny-contracts-v0",
    env_id="socnav_envs:CircleCrossing-v0",
    env_kwargs=(("human_policy", "orca"), ("num_humans", 2)),
    base_seed=3,
    episodes=4,
    description="test scenario",
    route_m=8.0,
)
QUIET = ["--no-progress", "--no-video", "--no-plots"]


@pytest.fixture
def tiny(monkeypatch):
    monkeypatch.setitem(SCENARIOS, TINY.name, TINY)
    return TINY


def test_duplicate_labels_are_refused(tiny, tmp_path, capsys):
    mine = f"x={FIXTURES}:make_goal_seeker"
    with pytest.raises(PolicyError, match=r"label 'x' is given twice.*LABEL=SPEC"):
        run_benchmark([mine, "x=goal-seeking"], [tiny.name], episodes=1, out_dir=None, log=print)
    # a label equal to another policy's bare spec collides too
    with pytest.raises(PolicyError, match=r"label 'orca' is given twice"):
        run_benchmark(["orca", "orca=goal-seeking"], [tiny.name], episodes=1, out_dir=None)
    out = tmp_path / "dup"
    argv = ["-p", mine, "x=goal-seeking", "-s", tiny.name, "-n", "1", "-j", "1", "-o", str(out)]
    assert cli.main([*argv, *QUIET]) == 2
    assert "label 'x' is given twice" in capsys.readouterr().err
    assert not out.exists()  # refused before anything was written


@pytest.mark.parametrize("bad", ["0", "-3", "two"])
def test_cli_episode_count_must_be_positive(tiny, tmp_path, capsys, bad):
    argv = ["-p", "goal-seeking", "-s", tiny.name, "-n", bad, "-o", str(tmp_path / "o")]
    with pytest.raises(SystemExit) as exc:
        cli.main([*argv, *QUIET])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"argument --episodes/-n: must be an integer >= 1, got {bad!r}" in err
    assert not (tmp_path / "o").exists()
    with pytest.raises(SystemExit):
        cli.main(["-p", "goal-seeking", "-s", tiny.name, "-j", "0", *QUIET])
    assert "argument --workers/-j: must be an integer >= 1, got '0'" in capsys.readouterr().err


def _policy_dir(tmp_path: Path, name: str) -> Path:
    """A policy file importing a helper module that sits beside it (and nowhere on sys.path)."""
    folder = tmp_path / "policies"
    folder.mkdir()
    (folder / f"{name}_helper.py").write_text("ACTION = 64  # full speed along +x\n")
    (folder / "mypol.py").write_text(
        f"from {name}_helper import ACTION\n\n\ndef make_policy():\n    return lambda obs: ACTION\n"
    )
    return folder


@pytest.mark.parametrize("workers", [1, 2])
def test_a_policy_file_imports_the_modules_beside_it(tiny, tmp_path, workers):
    name = f"beside_{workers}_{os.getpid()}"
    folder = _policy_dir(tmp_path, name)
    spec = parse_policy_spec(f"still={folder / 'mypol.py'}:make_policy")
    failures: list = []
    records = run_episodes(
        [spec], [tiny], episodes=2, workers=workers, progress=False, failures=failures
    )
    assert failures == []
    assert [r["seed"] for r in records] == [3, 4]
    assert all(r["steps"] > 0 and r["path_length_m"] > 0 for r in records)


def test_backend_is_validated_before_anything_runs(tiny, tmp_path):
    out = tmp_path / "bogus"
    with pytest.raises(ValueError, match=r"backend='bogus' is not valid; allowed: local, ray"):
        run_benchmark(["goal-seeking"], [tiny.name], episodes=1, out_dir=out, backend="bogus")
    assert not out.exists()
    with pytest.raises(ValueError, match=r"workers must be an int >= 1 \(or None: .*\), got 0"):
        run_benchmark(["goal-seeking"], [tiny.name], episodes=1, out_dir=None, workers=0)


def test_allow_pickle_is_an_argument_not_a_process_setting(tiny, tmp_path, monkeypatch):
    monkeypatch.delenv("SOCNAV_ALLOW_PICKLE", raising=False)
    before = dict(os.environ)
    assert cli.main(["--allow-pickle", "--list"]) == 0
    out = tmp_path / "run"
    argv = ["--allow-pickle", "-p", "goal-seeking", "-s", tiny.name, "-n", "1", "-o", str(out)]
    assert cli.main([*argv, *QUIET]) == 0
    assert dict(os.environ) == before  # nothing process-wide was set
    payload = run_benchmark(
        ["goal-seeking"], [tiny.name], episodes=1, out_dir=None, allow_pickle=True
    )
    assert payload["episodes"][0]["policy"] == "goal-seeking"
    with pytest.raises(ValueError, match="allow_pickle=1 must be True or False"):
        run_benchmark(["goal-seeking"], [tiny.name], episodes=1, out_dir=None, allow_pickle=1)


def test_ppo_predict_refuses_a_nan_observation():
    from socnav_agents import load_pretrained

    ppo = load_pretrained("ppo")
    env = gym.make("socnav_envs:CircleCrossing-v0", num_humans=3)
    obs, _ = env.reset(seed=0)
    flat = gym.make("socnav_envs:CircleCrossing-v0", num_humans=3, observation="flat")
    fobs, _ = flat.reset(seed=0)
    assert ppo.predict(obs)[0] == ppo.predict(fobs)[0]  # the same state in either layout
    bad = {k: v.copy() for k, v in obs.items()}
    bad["humans"][1, 2] = np.nan
    with pytest.raises(ValueError, match=r"non-finite.*'humans'.*\[1, 2\]"):
        ppo.predict(bad)
    fobs[0] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        ppo.predict(fobs)


def _socsarl_ol():
    from socnav_agents import load_pretrained

    return load_pretrained("socsarl-ol")


def test_socsarl_ol_detects_a_new_episode_without_reset():
    env = gym.make("socnav_envs:CircleCrossing-v0", num_humans=5, human_policy="social_force")
    policy = _socsarl_ol()
    learner = policy.learner
    obs, _ = env.reset(seed=0)
    steps, done = 0, False
    while not done:  # one whole episode, never reset by the caller
        action, _ = policy.predict(obs, env=env.unwrapped)
        obs, _, terminated, truncated, _ = env.step(action)
        steps, done = steps + 1, terminated or truncated
    assert steps > 16 and learner.total_steps == steps
    assert learner.episode == 0 and policy.episodes_detected == 0  # no false start mid-episode
    assert learner.robot_tracklets  # the episode's tracklets
    obs, _ = env.reset(seed=1)  # the robot jumps back to its start
    policy.predict(obs, env=env.unwrapped)
    assert policy.episodes_detected == 1 and learner.episode == 1
    assert learner.robot_tracklets == [] and learner.human_tracklets == []
    state = policy.social_module.state_dict()
    assert all(np.array_equal(state[k], v) for k, v in learner.initial_state.items())


def _moved(obs, robot_dx_m=0.0, humans_dx_m=0.0):
    out = {k: v.copy() for k, v in obs.items()}
    out["robot"][0] += robot_dx_m
    out["humans"][out["mask"], 0] += humans_dx_m
    return out


def test_socsarl_ol_detects_a_new_episode_from_the_humans_on_a_loop_route():
    """LongMultiGoal's routes end where they start: the robot does not jump, the humans do."""
    from socnav_agents import load_pretrained

    env = gym.make("socnav_envs:LongMultiGoal-v0", num_humans=5, human_policy="social_force")
    # Hand-moved observations are not the env's state: an observation-only base (the
    # privileged query_env SARL refuses them, test_privileged_contract.py).
    policy = load_pretrained("socsarl-ol", sarl_kwargs={"query_env": False})
    obs, _ = env.reset(seed=0)
    walk = [obs, _moved(obs, 0.2, 0.3), _moved(obs, 0.4, 0.6)]  # 0.8 m/s and 1.2 m/s
    for o in walk:
        policy.predict(o, env=env.unwrapped)
    assert policy.episodes_detected == 0 and policy.learner.total_steps == 3
    teleported = _moved(walk[-1], 0.0, 2.0)  # robot in place, every human 2 m away: 8 m/s
    policy.predict(teleported, env=env.unwrapped)
    assert policy.episodes_detected == 1 and policy.learner.episode == 1
    one = _moved(teleported, 0.0, 0.0)
    one["humans"][0, 1] += 1.6  # a single human 1.6 m in one step (6.4 m/s) suffices
    policy.predict(one, env=env.unwrapped)
    assert policy.episodes_detected == 2
