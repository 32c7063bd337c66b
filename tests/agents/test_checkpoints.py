"""The one checkpoint save / load pair (socnav_agents.common.checkpoints) and its formats."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest
import torch
from torch import nn

from socnav_agents.common.checkpoints import (
    PRETRAINED_DIR,
    CheckpointError,
    CheckpointNotFoundError,
    load_checkpoint,
    save_checkpoint,
)
from socnav_agents.ppo.policy import load_ppo, save_ppo
from socnav_agents.sarl.pretrained import load_sarl, save_pretrained
from socnav_agents.social.network import load_social_module, save_social_module


def _net() -> nn.Module:
    net = nn.Linear(2, 3)
    net.register_buffer("scale", torch.ones(2))
    return net


def _build(sidecar, path):
    if sidecar.get("width") != 3:
        raise CheckpointError(f"{path}: width must be 3")
    return _net()


def test_bundled_ppo_saves_back_byte_for_byte(tmp_path):
    policy = load_ppo()
    out = save_ppo(SimpleNamespace(policy=policy.policy), tmp_path / "ppo", record=policy.record)
    assert out == tmp_path / "ppo.json"
    for suffix in (".json", ".safetensors"):
        shipped = (PRETRAINED_DIR / "ppo").with_suffix(suffix).read_bytes()
        assert (tmp_path / "ppo").with_suffix(suffix).read_bytes() == shipped, suffix


def test_bundled_social_module_saves_back_byte_for_byte(tmp_path):
    module = load_social_module()
    shipped = PRETRAINED_DIR / "social_module.safetensors"
    metadata = json.loads(shipped.with_suffix(".json").read_text())["metadata"]
    out = save_social_module(module, tmp_path / "s.safetensors", metadata=metadata)
    assert out.read_bytes() == shipped.read_bytes()
    assert (tmp_path / "s.json").read_bytes() == shipped.with_suffix(".json").read_bytes()


def test_bundled_sarl_saves_back_byte_for_byte(tmp_path):
    model = load_sarl(PRETRAINED_DIR / "sarl")
    save_pretrained(model, tmp_path / "sarl", record=model.pretrained_record)
    for suffix in (".json", ".safetensors"):
        shipped = (PRETRAINED_DIR / "sarl").with_suffix(suffix).read_bytes()
        assert (tmp_path / "sarl").with_suffix(suffix).read_bytes() == shipped, suffix


def test_pair_round_trip_and_checks(tmp_path):
    net = _net()
    with torch.no_grad():
        net.weight.copy_(torch.arange(6.0).reshape(3, 2))
    weights = tmp_path / "n.safetensors"
    assert save_checkpoint(weights, net.state_dict(), {"format": "f", "width": 3}) == (
        tmp_path / "n.json"
    )
    sidecar = json.loads((tmp_path / "n.json").read_text())
    assert sidecar["tensors"] == {"bias": [3], "scale": [2], "weight": [3, 2]}
    loaded, read = load_checkpoint(weights, _build, what="toy", format_name="f")
    assert torch.equal(loaded.weight, torch.arange(6.0).reshape(3, 2))
    assert read["width"] == 3
    with pytest.raises(CheckpointError, match="format 'f', expected 'g'"):
        load_checkpoint(weights, _build, what="toy", format_name="g")
    # the format's build sees the sidecar and names the file
    (tmp_path / "n.json").write_text(json.dumps({**sidecar, "width": 4}))
    with pytest.raises(CheckpointError, match=r"n\.json: width must be 3"):
        load_checkpoint(weights, _build, what="toy")
    # weights of another checkpoint: the digest differs
    (tmp_path / "n.json").write_text(json.dumps(sidecar))
    save_checkpoint(tmp_path / "m.safetensors", _net().state_dict(), {"width": 3})
    weights.write_bytes((tmp_path / "m.safetensors").read_bytes())
    with pytest.raises(CheckpointError, match="does not match the sidecar"):
        load_checkpoint(weights, _build, what="toy")
    with pytest.raises(CheckpointNotFoundError, match="toy checkpoint file not found"):
        load_checkpoint(tmp_path / "none.safetensors", _build, what="toy")


def test_required_sidecar_keys_are_checked_before_the_build(tmp_path):
    weights = tmp_path / "r.safetensors"
    save_checkpoint(weights, _net().state_dict(), {"format": "f", "width": 3})
    built = []

    def build(sidecar, path):
        built.append(path)
        return _build(sidecar, path)

    with pytest.raises(CheckpointError, match=r"r\.json: missing key\(s\) \['depth'\]; needs "):
        load_checkpoint(weights, build, what="toy", required=("width", "depth"))
    assert built == []  # refused before the format's build ran
    loaded, read = load_checkpoint(weights, build, what="toy", required=("format", "width"))
    assert read["width"] == 3 and built == [tmp_path / "r.json"]
    # the formats pass their keys: a PPO sidecar without "hidden" names it
    out = save_ppo(SimpleNamespace(policy=load_ppo().policy), tmp_path / "ppo")
    sidecar = json.loads(out.read_text())
    del sidecar["hidden"]
    out.write_text(json.dumps(sidecar))
    with pytest.raises(CheckpointError, match=r"ppo\.json: missing key\(s\) \['hidden'\]"):
        load_ppo(tmp_path / "ppo")


def test_optional_tensor_of_an_older_file_keeps_the_built_value(tmp_path):
    state = {k: v for k, v in _net().state_dict().items() if k != "scale"}
    weights = tmp_path / "old.safetensors"
    save_checkpoint(weights, state, {"width": 3})
    with pytest.raises(CheckpointError, match=r"missing \['scale'\]"):
        load_checkpoint(weights, _build, what="toy")
    loaded, _ = load_checkpoint(weights, _build, what="toy", optional=("scale",))
    assert torch.equal(loaded.scale, torch.ones(2))


def test_save_refuses_before_writing(tmp_path):
    state = _net().state_dict()
    with pytest.raises(ValueError, match=r"must end in \.safetensors, got .*n\.pt"):
        save_checkpoint(tmp_path / "n.pt", state, {})
    with pytest.raises(ValueError, match=r"\['weights_sha256'\] are written by save_checkpoint"):
        save_checkpoint(tmp_path / "n.safetensors", state, {"weights_sha256": "x"})
    with pytest.raises(TypeError):
        save_checkpoint(tmp_path / "n.safetensors", state, {"when": object()})
    assert list(tmp_path.iterdir()) == []
    nan = {**state, "bias": torch.tensor([0.0, float("nan"), 0.0])}
    save_checkpoint(tmp_path / "n.safetensors", nan, {"width": 3})
    with pytest.raises(CheckpointError, match="'bias' contains NaN or inf"):
        load_checkpoint(tmp_path / "n.safetensors", _build, what="toy")
