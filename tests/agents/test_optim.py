"""The one optimizer registry: every site accepts the same names, rejects others the same way,
and builds the optimizer it built before (class and arguments)."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import TINY_NET

from socnav_agents.common.optim import OPTIMIZERS, make_optimizer
from socnav_agents.sarl import SARL
from socnav_agents.sarl.value_policy import SGD_MOMENTUM
from socnav_agents.social.datasets import TrackletDataset
from socnav_agents.social.network import SocialModule
from socnav_agents.social.online import OnlineContextLearner
from socnav_agents.social.training import TrainSettings, train_social_module

NAMES = ["adam", "rmsprop", "sgd"]


def _params():
    return [torch.nn.Parameter(torch.zeros(3))]


def test_registry_names_and_classes():
    assert sorted(OPTIMIZERS) == NAMES
    for name, cls in OPTIMIZERS.items():
        opt = make_optimizer(name, _params(), lr=0.1)
        assert type(opt) is cls and opt.defaults["lr"] == 0.1
        assert opt.defaults["weight_decay"] == 0.0
    assert make_optimizer("sgd", _params(), lr=0.1).defaults["momentum"] == 0.0
    assert make_optimizer("sgd", _params(), lr=0.1, sgd_momentum=0.9).defaults["momentum"] == 0.9
    assert make_optimizer("rmsprop", _params(), lr=0.1, sgd_momentum=0.9).defaults["momentum"] == 0


def _toy_dataset(n=8):
    rng = np.random.default_rng(0)
    tracklets = np.cumsum(rng.normal(scale=0.1, size=(n, 16, 4)), axis=1).astype(np.float32)
    return TrackletDataset(
        tracklets=tracklets - tracklets[:, :1],
        labels=(np.arange(n) % 2).astype(np.int8),
        scene_ids=np.zeros(n, np.int32),
        track_ids=np.arange(n, dtype=np.int32),
        scene_names=("toy",),
        info={},
    )


@pytest.mark.parametrize(
    "build",
    [
        lambda name: SARL("SarlPolicy", gym.make("CircleCrossing-v0"), optimizer=name),
        lambda name: SARL("SarlPolicy", gym.make("CircleCrossing-v0"), il_optimizer=name),
        lambda name: OnlineContextLearner(SocialModule(), optimizer=name),
        lambda name: TrainSettings(optimizer=name),
        lambda name: train_social_module(_toy_dataset(), optimizer=name, progress=False),
    ],
    ids=["sarl", "sarl-il", "online", "settings", "train"],
)
def test_every_site_rejects_a_bad_name_listing_the_valid_ones(build):
    with pytest.raises(ValueError, match=r"'lbfgs' is not valid; allowed: \['adam', 'rmsprop'"):
        build("lbfgs")


def test_sarl_sgd_keeps_its_momentum_and_s_sgd_has_none():
    env = gym.make("CircleCrossing-v0", num_humans=1)
    model = SARL("SarlPolicy", env, optimizer="sgd", policy_kwargs={"net_arch": TINY_NET})
    assert type(model.policy.optimizer) is torch.optim.SGD
    assert model.policy.optimizer.defaults["momentum"] == SGD_MOMENTUM == 0.9
    il = model.policy.make_optimizer("sgd", 0.01)  # the imitation optimizer (il_optimizer)
    assert il.defaults["momentum"] == 0.9 and il.defaults["lr"] == 0.01
    rl = SARL("SarlPolicy", env, optimizer="adam", policy_kwargs={"net_arch": TINY_NET})
    assert type(rl.policy.optimizer) is torch.optim.Adam
    assert rl.policy.optimizer.defaults["lr"] == 1e-3

    learner = OnlineContextLearner(SocialModule(), optimizer="sgd", lr=0.5)
    built = []
    original = torch.optim.SGD.__init__

    def spy(self, params, **kwargs):
        built.append(kwargs)
        original(self, params, **kwargs)

    rng = np.random.default_rng(0)
    learner.human_tracklets = list(np.cumsum(rng.normal(scale=0.1, size=(4, 16, 4)), axis=1))
    learner.robot_tracklets = list(np.cumsum(rng.normal(scale=0.1, size=(2, 16, 4)), axis=1))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(torch.optim.SGD, "__init__", spy)
        learner.retrain(0, np.stack(learner.human_tracklets), np.ones(4, np.int64), 0.0)
        train_social_module(_toy_dataset(), optimizer="sgd", epochs=1, progress=False)
    assert [b["momentum"] for b in built] == [0.0, 0.0]
    assert built[0]["lr"] == 0.5 and built[1]["weight_decay"] == 0.0
