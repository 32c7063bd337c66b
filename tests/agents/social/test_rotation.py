"""The ``rotation="heading"`` option of network S: frame invariance and equal code paths."""

import numpy as np
import pytest
import torch

from socnav_agents.social.network import SocialModule, SocialModuleConfig
from socnav_agents.social.tracklets import (
    candidate_tracklets,
    heading_rotation,
    normalize,
    rotate_tracklets,
)
from socnav_agents.socsarl.scoring import NumpySocialScorer
from socnav_envs.core.kinematics import holonomic_action_velocities


def _candidates(seed=0):
    hist = np.cumsum(np.random.default_rng(seed).normal(0.2, 0.1, (11, 4)), axis=0)
    return candidate_tracklets(hist, holonomic_action_velocities(1.0))


def _rotated(tracklets, angle):
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    out = tracklets.copy()
    out[..., :2] = tracklets[..., :2] @ rot.T
    out[..., 2:] = tracklets[..., 2:] @ rot.T
    return out


def test_heading_rotation_puts_the_observed_heading_on_x():
    tr = normalize(_candidates())
    out = rotate_tracklets(tr, *heading_rotation(tr))
    assert np.allclose(out[:, 10, 1], 0.0, atol=1e-12) and np.all(out[:, 10, 0] > 0)
    # A stationary tracklet keeps the world frame.
    still = np.zeros((1, 16, 4))
    assert np.array_equal(rotate_tracklets(still, *heading_rotation(still)), still)


@pytest.mark.parametrize("rotation", ["none", "heading"])
def test_torch_and_numpy_scorers_agree(rotation):
    torch.manual_seed(0)
    module = SocialModule(SocialModuleConfig.from_preset("paper", rotation=rotation)).eval()
    tr = _candidates()
    scorer = NumpySocialScorer(module)
    np.testing.assert_allclose(scorer.score(tr), module.score(tr), atol=1e-5)
    np.testing.assert_allclose(
        scorer.score_candidates(tr[0, :11], tr[:, 11:]), module.score(tr), atol=1e-5
    )


def test_heading_rotation_makes_s_frame_invariant():
    torch.manual_seed(0)
    heading = SocialModule(SocialModuleConfig.from_preset("paper", rotation="heading")).eval()
    plain = SocialModule(SocialModuleConfig.from_preset("paper")).eval()
    tr = _candidates()
    turned = _rotated(tr, 2.0)
    np.testing.assert_allclose(heading.score(turned), heading.score(tr), atol=1e-5)
    assert np.abs(plain.score(turned) - plain.score(tr)).max() > 1e-3  # the spec's S is not


def test_unknown_rotation_is_rejected():
    with pytest.raises(ValueError, match="rotation"):
        SocialModuleConfig.from_preset("paper", rotation="random")
