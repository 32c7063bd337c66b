"""SARL's pickle-free checkpoints validate everything and fail naming the file and the problem;
``load_sarl(env=)`` makes the constructor's env checks."""

import hashlib
import json
import warnings

import gymnasium as gym
import pytest
import torch
from conftest import TINY_NET
from safetensors.torch import load_file, save_file

from socnav_agents import load_pretrained
from socnav_agents.common.checkpoints import CheckpointError, CheckpointNotFoundError
from socnav_agents.sarl import SARL
from socnav_agents.sarl.pretrained import PRETRAINED_DIR, load_sarl, save_pretrained


@pytest.fixture
def saved(tmp_path):
    env = gym.make("CircleCrossing-v0", num_humans=2)
    model = SARL("SarlPolicy", env, il_episodes=0, seed=0, policy_kwargs={"net_arch": TINY_NET})
    stem = tmp_path / "sarl"
    save_pretrained(model, stem)
    return model, stem


def _obs():
    return gym.make("CircleCrossing-v0", num_humans=2).reset(seed=3)[0]


def _sidecar(stem):
    return json.loads(stem.with_suffix(".json").read_text())


def _write_sidecar(stem, data):
    stem.with_suffix(".json").write_text(json.dumps(data))


def _rewrite_weights(stem, change):
    """Apply ``change`` to the tensors and record the new file's hash and shapes (so that only
    the content check can catch it)."""
    weights = stem.with_suffix(".safetensors")
    tensors = load_file(str(weights))
    change(tensors)
    save_file(tensors, str(weights))
    data = _sidecar(stem)
    data["weights_sha256"] = hashlib.sha256(weights.read_bytes()).hexdigest()
    data["tensors"] = {k: list(v.shape) for k, v in tensors.items()}
    _write_sidecar(stem, data)


def test_round_trip_records_the_hash_and_shapes(saved):
    model, stem = saved
    data = _sidecar(stem)
    payload = stem.with_suffix(".safetensors").read_bytes()
    assert data["weights_sha256"] == hashlib.sha256(payload).hexdigest()
    assert data["tensors"]["mlp1.0.weight"] == [32, 13]
    loaded = load_sarl(stem)
    assert torch.equal(
        torch.as_tensor(loaded.policy.state_values(_obs())),
        torch.as_tensor(model.policy.state_values(_obs())),
    )


def test_bundled_sidecar_holds_the_bundled_weights_hash():
    data = json.loads((PRETRAINED_DIR / "sarl.json").read_text())
    payload = (PRETRAINED_DIR / "sarl.safetensors").read_bytes()
    assert data["weights_sha256"] == hashlib.sha256(payload).hexdigest()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "no SHA-256 recorded" warning
        load_pretrained("sarl")


def test_save_writes_the_sidecar_atomically(saved, monkeypatch):
    model, stem = saved
    before = stem.with_suffix(".json").read_text()
    import socnav_envs.files as atomic

    real_replace = atomic.os.replace

    def fail_on_sidecar(src, dst):
        if str(dst).endswith(".json"):
            raise OSError("disk full")
        real_replace(src, dst)

    monkeypatch.setattr(atomic.os, "replace", fail_on_sidecar)
    with torch.no_grad():
        model.policy.value_net.mlp1[0].bias.add_(1.0)
    with pytest.raises(OSError, match="disk full"):
        save_pretrained(model, stem)
    assert stem.with_suffix(".json").read_text() == before  # the old sidecar, whole
    assert sorted(p.name for p in stem.parent.iterdir()) == ["sarl.json", "sarl.safetensors"]
    with pytest.raises(CheckpointError, match="SHA-256"):  # new weights, old sidecar: refused
        load_sarl(stem)


def test_missing_file_is_a_checkpoint_error_and_file_not_found(saved):
    _, stem = saved
    stem.with_suffix(".safetensors").unlink()
    with pytest.raises(CheckpointNotFoundError, match=r"sarl\.safetensors") as info:
        load_sarl(stem)
    assert isinstance(info.value, FileNotFoundError) and isinstance(info.value, CheckpointError)


def test_truncated_weights_are_refused(saved):
    _, stem = saved
    weights = stem.with_suffix(".safetensors")
    weights.write_bytes(weights.read_bytes()[:200])
    with pytest.raises(CheckpointError, match=r"sarl\.safetensors: SHA-256 .* does not match"):
        load_sarl(stem)


def test_corrupt_weights_with_a_matching_hash_are_refused(saved):
    _, stem = saved
    weights = stem.with_suffix(".safetensors")
    weights.write_bytes(b"\xff" * 64)
    data = _sidecar(stem)
    data["weights_sha256"] = hashlib.sha256(weights.read_bytes()).hexdigest()
    _write_sidecar(stem, data)
    with pytest.raises(CheckpointError, match=r"sarl\.safetensors is not a valid safetensors"):
        load_sarl(stem)


def test_tampered_weights_are_refused(saved):
    _, stem = saved
    weights = stem.with_suffix(".safetensors")
    payload = bytearray(weights.read_bytes())
    payload[-1] ^= 1
    weights.write_bytes(bytes(payload))
    with pytest.raises(CheckpointError, match="the weights were modified"):
        load_sarl(stem)


def test_bad_json_is_refused(saved):
    _, stem = saved
    stem.with_suffix(".json").write_text('{"format": "socnav-sarl-v1", ')
    with pytest.raises(CheckpointError, match=r"sarl\.json is not valid JSON"):
        load_sarl(stem)


@pytest.mark.parametrize("key", ["num_slots", "policy_kwargs", "observation"])
def test_missing_keys_are_refused(saved, key):
    _, stem = saved
    data = _sidecar(stem)
    del data[key]
    _write_sidecar(stem, data)
    with pytest.raises(CheckpointError, match=rf"sarl\.json: missing key\(s\) \['{key}'\]"):
        load_sarl(stem)


def test_bad_values_are_refused(saved):
    _, stem = saved
    data = _sidecar(stem)
    _write_sidecar(stem, {**data, "num_actions": "80"})
    with pytest.raises(CheckpointError, match="num_actions='80' must be a positive int"):
        load_sarl(stem)
    _write_sidecar(stem, {**data, "hyperparameters": {"gama": 0.9}})
    with pytest.raises(CheckpointError, match=r"sarl\.json: invalid SARL settings.*gama"):
        load_sarl(stem)


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_non_finite_weights_are_refused(saved, value):
    _, stem = saved

    def poison(tensors):
        tensors["mlp3.0.weight"][0, 0] = value

    _rewrite_weights(stem, poison)
    with pytest.raises(CheckpointError, match=r"tensor 'mlp3.0.weight' contains NaN or inf"):
        load_sarl(stem)


def test_wrong_shapes_are_refused(saved):
    _, stem = saved

    def widen(tensors):
        tensors["mlp1.0.bias"] = torch.zeros(33)

    _rewrite_weights(stem, widen)
    with pytest.raises(CheckpointError, match=r"'mlp1.0.bias' has shape \[33\].*needs \[32\]"):
        load_sarl(stem)


def test_missing_and_extra_tensors_are_refused(saved):
    _, stem = saved

    def rename(tensors):
        tensors["bonus"] = tensors.pop("mlp2.0.bias")

    _rewrite_weights(stem, rename)
    with pytest.raises(CheckpointError, match=r"missing \['mlp2.0.bias'\], unexpected \['bonus'\]"):
        load_sarl(stem)


def test_sidecar_shapes_must_agree(saved):
    _, stem = saved
    data = _sidecar(stem)
    data["tensors"]["mlp1.0.bias"] = [31]
    _write_sidecar(stem, data)
    with pytest.raises(CheckpointError, match=r"sidecar says \[31\]"):
        load_sarl(stem)


def test_sidecar_without_hash_warns_and_still_checks(saved):
    _, stem = saved
    data = _sidecar(stem)
    del data["weights_sha256"]
    _write_sidecar(stem, data)
    with pytest.warns(UserWarning, match="records no SHA-256"):
        load_sarl(stem)
    stem.with_suffix(".safetensors").write_bytes(b"\x00" * 10)
    with pytest.warns(UserWarning), pytest.raises(CheckpointError, match="not a valid safetensors"):
        load_sarl(stem)


# ---------------------------------------------------------------- env compatibility on load
def test_env_checks_are_the_constructors():
    env = gym.make("CircleCrossing-v0", progress_reward=1.0)
    with pytest.raises(ValueError) as made:
        SARL("SarlPolicy", env, il_episodes=0)
    with pytest.raises(ValueError) as loaded:
        load_pretrained("sarl", env=env)
    assert str(loaded.value) == str(made.value) and "progress_reward=1.0" in str(made.value)


def test_lookahead_follows_the_envs_dynamics_and_keeps_the_trained_reward():
    stored = load_pretrained("sarl").policy_kwargs
    other = "paper" if stored["reward"] == "crowdnav" else "crowdnav"
    env = gym.make(
        "CircleCrossing-v0", reward=other, discomfort_dist_m=0.3, world={"time_step_s": 0.2}
    )
    made = SARL("SarlPolicy", env, il_episodes=0).policy_kwargs
    loaded = load_pretrained("sarl", env=env).policy_kwargs
    for key in ("time_step_s", "kinematics", "v_pref_mps"):
        assert loaded[key] == made[key]
    assert loaded["time_step_s"] == 0.2 and made["reward"] == other  # training takes the env's
    # The checkpoint's value was trained with its reward: it keeps it in any env.
    assert (loaded["reward"], loaded["discomfort_dist_m"]) == (
        stored["reward"],
        stored["discomfort_dist_m"],
    )


def test_env_with_another_action_space_is_refused():
    env = gym.make("CircleCrossing-v0", world={"kinematics": "unicycle"})
    with pytest.raises(ValueError, match="action space Discrete"):
        load_pretrained("sarl", env=env)
