"""SB3 zips load without running pickled code: crafted zips whose pickles write a marker file do
not write it (SARL.load, sb3:ALGO:file.zip); a real PPO zip predicts as SB3's own loader does."""

import base64
import dataclasses
import io
import json
import os
import zipfile

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import TINY_NET

from socnav_agents.benchmark import cli
from socnav_agents.benchmark.policy_specs import PolicyError, build_policy_object, parse_policy_spec
from socnav_agents.benchmark.runner import run_episodes
from socnav_agents.benchmark.suite import BenchmarkScenario
from socnav_agents.common.sb3_loading import (
    PickledObjectError,
    load_sb3,
    pickle_free_objects,
)
from socnav_agents.sarl import SARL

PPO = pytest.importorskip("stable_baselines3").PPO


class WritesMarker:
    """Unpickling this object creates the file ``path`` (what a hostile zip would do)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _flat_env():
    return gym.make("CircleCrossing-v0", num_humans=1, observation="flat")


@pytest.fixture(scope="module")
def ppo_zip(tmp_path_factory):
    """A real PPO, trained for a few hundred steps, saved by SB3."""
    torch.set_num_threads(1)
    model = PPO(
        "MlpPolicy",
        _flat_env(),
        n_steps=64,
        batch_size=32,
        n_epochs=2,
        seed=0,
        device="cpu",
        policy_kwargs={"net_arch": [16, 16], "activation_fn": torch.nn.Tanh},
    )
    model.learn(320)
    path = tmp_path_factory.mktemp("ppo") / "ppo.zip"
    model.save(path)
    return path


def _rewrite(src, dst, data=None, files=None):
    """Copy the zip ``src`` to ``dst`` with its ``data`` JSON changed by ``data(dict)`` and
    entries replaced by ``files`` (name -> bytes)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            payload = zin.read(name)
            if name == "data" and data is not None:
                content = json.loads(payload)
                data(content)
                payload = json.dumps(content).encode()
            if files and name in files:
                payload = files[name]
            zout.writestr(name, payload)
    return dst


def _pickled(obj):
    return base64.b64encode(cloudpickle.dumps(obj)).decode()


def _evil_entry(marker):
    def change(content):
        content["evil"] = {
            ":type:": "<class 'object'>",
            ":serialized:": _pickled(WritesMarker(marker)),
        }

    return change


def _evil_space(marker):
    def change(content):  # the record still says Box, the pickle does something else
        content["observation_space"][":serialized:"] = _pickled(WritesMarker(marker))

    return change


def _evil_weights(marker):
    buffer = io.BytesIO()
    torch.save({"weight": WritesMarker(marker)}, buffer)
    return {"policy.pth": buffer.getvalue()}


def _observations(n=40):
    env = _flat_env()
    obs, _ = env.reset(seed=0)
    out = []
    rng = np.random.default_rng(0)
    for _ in range(n):
        out.append(obs)
        obs, _, term, trunc, _ = env.step(int(rng.integers(80)))
        if term or trunc:
            obs, _ = env.reset()
    return np.stack(out)


def test_real_ppo_zip_predicts_as_sb3s_own_loader(ppo_zip, monkeypatch):
    reference = PPO.load(ppo_zip, device="cpu")
    monkeypatch.setattr(cloudpickle, "loads", _refuse)
    import stable_baselines3.common.save_util as save_util

    monkeypatch.setattr(save_util.cloudpickle, "loads", _refuse)
    model = load_sb3(PPO, ppo_zip, device="cpu")
    obs = _observations()
    ours = model.predict(obs, deterministic=True)[0]
    assert np.array_equal(ours, reference.predict(obs, deterministic=True)[0])
    for a, b in zip(model.policy.state_dict().values(), reference.policy.state_dict().values()):
        assert torch.equal(a, b)
    assert model.observation_space == reference.observation_space
    assert model.action_space == reference.action_space
    assert model.policy_kwargs["activation_fn"] is torch.nn.Tanh
    assert model.clip_range(1.0) == pytest.approx(0.2)


def _refuse(*args, **kwargs):
    raise AssertionError("the pickle-free loader unpickled something")


def test_crafted_extra_entry_is_refused_and_never_runs(ppo_zip, tmp_path):
    marker = tmp_path / "marker"
    evil = _rewrite(ppo_zip, tmp_path / "evil.zip", data=_evil_entry(marker))
    with pytest.raises(PickledObjectError, match=r"evil\.zip: entry 'evil'.*allow_pickle=True"):
        load_sb3(PPO, evil, device="cpu")
    assert not marker.exists()
    with pytest.warns(UserWarning, match="unpickles"):  # SB3's own loader does run it
        load_sb3(PPO, evil, device="cpu", allow_pickle=True)
    assert marker.exists()


def test_crafted_space_pickle_is_never_run(ppo_zip, tmp_path):
    marker = tmp_path / "marker"
    evil = _rewrite(ppo_zip, tmp_path / "evil.zip", data=_evil_space(marker))
    model = load_sb3(PPO, evil, device="cpu")  # rebuilt from the record, the pickle ignored
    assert not marker.exists()
    assert model.observation_space == _flat_env().observation_space


def test_crafted_weights_pickle_is_refused_and_never_runs(ppo_zip, tmp_path):
    marker = tmp_path / "marker"
    evil = _rewrite(ppo_zip, tmp_path / "evil.zip", files=_evil_weights(marker))
    with pytest.raises(PickledObjectError, match=r"policy\.pth holds more than tensors"):
        load_sb3(PPO, evil, device="cpu")
    assert not marker.exists()


def test_not_a_zip(tmp_path):
    bad = tmp_path / "model.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(PickledObjectError, match="not a readable Stable-Baselines3 zip"):
        pickle_free_objects(PPO, bad)


def test_unknown_policy_class_is_refused(ppo_zip, tmp_path):
    def change(content):
        content["policy_class"]["__module__"] = "somewhere.else"

    odd = _rewrite(ppo_zip, tmp_path / "odd.zip", data=change)
    with pytest.raises(PickledObjectError, match=r"'policy_class'.*not one of PPO's own policies"):
        load_sb3(PPO, odd)


def test_class_outside_the_allowed_modules_is_refused(ppo_zip, tmp_path):
    def change(content):
        content["policy_kwargs"]["activation_fn"] = "<class 'subprocess.Popen'>"

    odd = _rewrite(ppo_zip, tmp_path / "odd.zip", data=change)
    with pytest.raises(PickledObjectError, match=r"subprocess\.Popen is not from torch"):
        load_sb3(PPO, odd)


# ---------------------------------------------------------------- SARL.load
@pytest.fixture(scope="module")
def sarl_zip(tmp_path_factory):
    env = gym.make("CircleCrossing-v0", num_humans=2)
    model = SARL("SarlPolicy", env, il_episodes=0, seed=0, policy_kwargs={"net_arch": TINY_NET})
    path = tmp_path_factory.mktemp("sarl") / "sarl.zip"
    model.save(path)
    return path, model


def test_sarl_zip_loads_without_unpickling(sarl_zip, monkeypatch):
    path, model = sarl_zip
    import stable_baselines3.common.save_util as save_util

    monkeypatch.setattr(save_util.cloudpickle, "loads", _refuse)
    env = gym.make("CircleCrossing-v0", num_humans=4)
    loaded = SARL.load(path, env=env)
    obs, _ = env.reset(seed=1)
    assert np.array_equal(loaded.policy.state_values(obs), model.policy.state_values(obs))


def test_crafted_sarl_zip_never_runs(sarl_zip, tmp_path):
    path, _ = sarl_zip
    marker = tmp_path / "marker"
    evil = _rewrite(path, tmp_path / "evil.zip", data=_evil_entry(marker))
    with pytest.raises(PickledObjectError, match="entry 'evil'"):
        SARL.load(evil)
    assert not marker.exists()
    with pytest.warns(UserWarning, match="allow_pickle=True"):
        SARL.load(evil, allow_pickle=True)
    assert marker.exists()


# ---------------------------------------------------------------- socnav-bench sb3:ALGO:file
def test_bench_sb3_spec_never_runs_a_crafted_zip(ppo_zip, tmp_path):
    marker = tmp_path / "marker"
    evil = _rewrite(ppo_zip, tmp_path / "evil.zip", data=_evil_entry(marker))
    spec = parse_policy_spec(f"sb3:PPO:{evil}")
    with pytest.raises(PolicyError, match="PickledObjectError"):
        build_policy_object(spec, _flat_env())
    assert not marker.exists()
    good = build_policy_object(parse_policy_spec(f"sb3:PPO:{ppo_zip}"), _flat_env())
    assert good.observation_space.shape == (15,)
    with pytest.warns(UserWarning, match="unpickles"):  # what --allow-pickle sets on the spec
        build_policy_object(dataclasses.replace(spec, allow_pickle=True), _flat_env())
    assert marker.exists()


def test_allow_pickle_travels_with_the_spec_to_the_workers(ppo_zip, tmp_path):
    """No process-wide switch: a worker unpickles only a spec that allows it."""
    scenario = BenchmarkScenario(
        name="tiny-pickle-v0",
        env_id="socnav_envs:CircleCrossing-v0",
        env_kwargs=(("num_humans", 2),),
        base_seed=0,
        episodes=2,  # two tasks: two worker processes (one task would run in-process)
        description="test scenario",
        route_m=8.0,
    )
    marker = tmp_path / "marker"
    evil = _rewrite(ppo_zip, tmp_path / "evil.zip", data=_evil_entry(marker))
    spec = parse_policy_spec(f"evil=sb3:PPO:{evil}")
    failures: list = []
    assert run_episodes([spec], [scenario], workers=2, progress=False, failures=failures) == []
    assert failures[0]["kind"] == "build" and "PickledObjectError" in failures[0]["error"]
    assert not marker.exists()
    pickled = dataclasses.replace(spec, allow_pickle=True)
    records = run_episodes([pickled], [scenario], workers=2, progress=False)
    assert [(r["policy"], r["seed"]) for r in records] == [("evil", 0), ("evil", 1)]
    assert marker.exists()  # unpickled in a worker process, the main one never built it


def test_cli_allow_pickle_flag_is_passed_as_an_argument(monkeypatch):
    from socnav_agents.benchmark import bench

    seen = {}

    def fake_run(**kwargs):
        seen.update(kwargs)
        raise ValueError("stop here")

    monkeypatch.setattr(bench, "run_benchmark", fake_run)
    before = dict(os.environ)
    assert cli.main(["--allow-pickle", "-p", "orca", "--no-progress"]) == 2
    assert seen["allow_pickle"] is True
    assert cli.main(["-p", "orca", "--no-progress"]) == 2
    assert seen["allow_pickle"] is False
    assert dict(os.environ) == before
    assert "--allow-pickle" in cli.build_parser().format_help()
