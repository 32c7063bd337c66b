"""Network S: presets, output modes, config JSON, safetensors save/load and its validation."""

import json
import pickle

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from socnav_agents.social.network import (
    CheckpointError,
    SocialModule,
    SocialModuleConfig,
    load_social_module,
    save_social_module,
)


def test_presets_architecture():
    paper = SocialModule()
    assert paper.config.preset == "paper"
    assert paper.gru.num_layers == 1 and paper.gru.hidden_size == 16 and paper.gru.input_size == 4
    assert any(isinstance(m, torch.nn.BatchNorm1d) for m in paper.head)
    widths = [m.out_features for m in paper.head if isinstance(m, torch.nn.Linear)]
    assert widths == [80, 40, 20, 1]
    ref = SocialModule(preset="reference")
    assert ref.gru.num_layers == 3 and ref.gru.dropout == 0.5
    assert not any(isinstance(m, torch.nn.BatchNorm1d) for m in ref.head)


def test_forward_probability_and_binary():
    torch.manual_seed(0)
    module = SocialModule().eval()
    x = torch.randn(7, 16, 4)
    p = module(x)
    assert p.shape == (7,) and torch.all((p >= 0) & (p <= 1))
    module.config = SocialModuleConfig.from_preset("paper", output="binary")
    b = module(x)
    assert set(b.tolist()) <= {0.0, 1.0}
    torch.testing.assert_close(b, torch.round(p))


def test_config_json_round_trip_and_rejects_unknown_keys():
    config = SocialModuleConfig.from_preset("reference", output="binary")
    assert SocialModuleConfig.from_json(config.to_json()) == config
    with pytest.raises(ValueError, match="hiden_size"):
        SocialModuleConfig.from_dict({"hiden_size": 3})
    with pytest.raises(ValueError, match="valid presets"):
        SocialModuleConfig.from_preset("papr")
    with pytest.raises(ValueError, match="valid outputs"):
        SocialModuleConfig(output="logit")


def test_score_normalises_restores_mode_and_rejects_nan():
    torch.manual_seed(1)
    module = SocialModule()
    module.train()
    rng = np.random.default_rng(0)
    tracklets = rng.normal(size=(80, 16, 4))
    shifted = tracklets.copy()
    shifted[..., :2] += 100.0  # same tracklets elsewhere in the world
    s = module.score(tracklets)
    assert s.shape == (80,) and s.dtype == np.float32
    np.testing.assert_allclose(module.score(shifted), s, atol=1e-5)
    assert module.training  # mode restored
    assert module.score(tracklets[0]).shape == ()
    tracklets[3, 5, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        module.score(tracklets)


def test_save_load_round_trip(tmp_path):
    torch.manual_seed(2)
    module = SocialModule(preset="reference")
    path = save_social_module(module, tmp_path / "s.safetensors")
    sidecar = json.loads(path.with_suffix(".json").read_text())
    assert sidecar["config"]["preset"] == "reference"
    loaded = load_social_module(path)
    x = np.random.default_rng(0).normal(size=(5, 16, 4))
    np.testing.assert_allclose(loaded.score(x), module.score(x), atol=1e-7)


def _saved(tmp_path):
    path = save_social_module(SocialModule(), tmp_path / "s.safetensors")
    return path, json.loads(path.with_suffix(".json").read_text())


def _rewrite(path, tensors, sidecar):
    save_file(tensors, str(path))
    import hashlib

    sidecar["weights_sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    path.with_suffix(".json").write_text(json.dumps(sidecar))


def test_load_rejects_tampered_weights(tmp_path):
    path, _ = _saved(tmp_path)
    data = bytearray(path.read_bytes())
    data[-3] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="SHA-256"):
        load_social_module(path)


def test_load_rejects_pickle_file(tmp_path):
    path, _ = _saved(tmp_path)
    path.write_bytes(pickle.dumps({"gru.weight_ih_l0": np.zeros(3)}))
    with pytest.raises(CheckpointError):
        load_social_module(path)


def test_load_rejects_missing_extra_and_misshapen_tensors(tmp_path):
    path, sidecar = _saved(tmp_path)
    tensors = dict(SocialModule().state_dict())
    missing = {k: v for k, v in tensors.items() if k != "gru.weight_hh_l0"}
    _rewrite(path, missing, dict(sidecar))
    with pytest.raises(CheckpointError, match="missing \\['gru.weight_hh_l0'\\]"):
        load_social_module(path)
    _rewrite(path, {**tensors, "bonus": torch.zeros(2)}, dict(sidecar))
    with pytest.raises(CheckpointError, match="unexpected \\['bonus'\\]"):
        load_social_module(path)
    _rewrite(path, {**tensors, "gru.weight_hh_l0": torch.zeros(48, 15)}, dict(sidecar))
    with pytest.raises(CheckpointError, match="shape"):
        load_social_module(path)


def test_load_rejects_bad_sidecar(tmp_path):
    path, sidecar = _saved(tmp_path)
    path.with_suffix(".json").write_text(json.dumps({**sidecar, "extra": 1}))
    with pytest.raises(CheckpointError, match="expected keys"):
        load_social_module(path)
    path.with_suffix(".json").write_text(
        json.dumps({**sidecar, "config": {**sidecar["config"], "colour": "red"}})
    )
    with pytest.raises(CheckpointError, match="colour"):
        load_social_module(path)
    path.with_suffix(".json").unlink()
    with pytest.raises(CheckpointError, match="not found"):
        load_social_module(path)
