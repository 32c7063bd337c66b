"""The reward terms: hand-computed cases, and the batched form equal to the scalar one."""

import numpy as np
import pytest

from socnav_envs.rewards import StepEvents, step_reward, step_rewards


def ev(collision=False, reached=False, d=1.0, ratio=0.9):
    return StepEvents(collision, reached, d, ratio, discomfort_dist_m=0.2, time_step_s=0.25)


@pytest.mark.parametrize(
    ("events", "paper", "crowdnav"),
    [
        (ev(collision=True, d=-0.1), -0.25, -0.25),
        (ev(collision=True, reached=True, d=-0.1), -0.25, -0.25),  # collision wins
        (ev(reached=True, d=0.1), 0.9, 1.0),  # goal wins over discomfort
        (ev(d=0.1), -0.1 + 0.05, (0.1 - 0.2) * 0.5 * 0.25),
        (ev(d=0.5), 0.0, 0.0),
        (ev(d=np.inf), 0.0, 0.0),  # no humans
    ],
)
def test_hand_computed(events, paper, crowdnav):
    assert step_reward("paper", events)[0] == pytest.approx(paper)
    assert step_reward("crowdnav", events)[0] == pytest.approx(crowdnav)


@pytest.mark.parametrize("name", ["paper", "crowdnav"])
def test_batched_equals_scalar_exactly(name):
    rng = np.random.default_rng(0)
    n = 500
    collision = rng.random(n) < 0.2
    reached = rng.random(n) < 0.2
    d = rng.uniform(-0.1, 0.5, n)
    ratio = rng.uniform(0.5, 1.0, n)
    batch = step_rewards(name, StepEvents(collision, reached, d, ratio, 0.2, 0.25))
    scalar = [
        step_reward(name, StepEvents(bool(c), bool(r), float(x), float(q), 0.2, 0.25))[0]
        for c, r, x, q in zip(collision, reached, d, ratio)
    ]
    assert np.array_equal(batch, np.array(scalar))


def test_unknown_reward_lists_valid():
    with pytest.raises(ValueError, match="allowed"):
        step_reward("sparse", ev())
