"""The reward terms: hand-computed cases, and the batched form equal to the scalar one."""

import numpy as np
import pytest

from socnav_envs.rewards import (
    REWARDS,
    StepEvents,
    scalar_step_reward,
    step_reward,
    step_rewards,
)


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


@pytest.mark.parametrize("name", ["paper", "crowdnav"])
def test_scalar_fast_path_equals_step_reward_bit_for_bit(name):
    """The env step's scalar path (plain Python values, no StepEvents) gives the very floats of
    step_reward, and step_rewards' batch equals it too: random events plus the edge cases
    (no humans: inf; exactly at d_c; a collision that also reached the goal; negative d)."""
    rng = np.random.default_rng(1)
    n = 4000
    collision = (rng.random(n) < 0.2).tolist()
    reached = (rng.random(n) < 0.2).tolist()
    d = rng.uniform(-0.3, 0.6, n)
    d[:40] = np.inf
    d[40:80] = 0.2  # on the comfort boundary: no discomfort
    d[80:120] = rng.uniform(1e-300, 1e-290, 40)
    ratio = rng.uniform(1e-6, 1.0, n)
    ratio[:30] = 1.0
    events = StepEvents(np.array(collision), np.array(reached), d, ratio, 0.2, 0.25)
    batch = step_rewards(name, events)
    for k, (c, r, x, q) in enumerate(zip(collision, reached, d.tolist(), ratio.tolist())):
        want, want_terms = step_reward(name, StepEvents(c, r, x, q, 0.2, 0.25))
        got, terms = scalar_step_reward(name, c, r, x, q, 0.2, 0.25)
        assert type(got) is float and got.hex() == want.hex()
        assert list(terms) == list(want_terms) == ["collision", "goal", "discomfort"]
        assert all(type(v) is float for v in terms.values())
        assert [v.hex() for v in terms.values()] == [v.hex() for v in want_terms.values()]
        assert batch[k].hex() == got.hex()


def test_scalar_fast_path_hand_computed():
    """Known answers: collision wins, goal over discomfort, discomfort -0.1 + d/2."""
    assert scalar_step_reward("paper", True, True, -0.1, 0.9, 0.2, 0.25) == (
        -0.25,
        {"collision": -0.25, "goal": 0.0, "discomfort": 0.0},
    )
    assert scalar_step_reward("paper", False, True, 0.1, 0.9, 0.2, 0.25)[0] == 0.9
    assert scalar_step_reward("paper", False, False, 0.1, 0.9, 0.2, 0.25)[0] == -0.1 + 0.05
    assert scalar_step_reward("crowdnav", False, True, 0.1, 0.9, 0.2, 0.25)[0] == 1.0
    got = scalar_step_reward("crowdnav", False, False, 0.1, 0.9, 0.2, 0.25)[0]
    assert got == (0.1 - 0.2) * 0.5 * 0.25


def test_scalar_fast_path_uses_a_registered_reward(monkeypatch):
    """A reward registered in REWARDS (or a built-in name re-bound) goes through its own
    function, not the built-in formulas; an unknown name lists the valid ones."""

    def sparse(ev):
        return {"collision": -1.0 if ev.collision else 0.0, "goal": 0.0, "discomfort": 0.0}

    monkeypatch.setitem(REWARDS, "sparse", sparse)
    monkeypatch.setitem(REWARDS, "paper", sparse)
    assert scalar_step_reward("sparse", True, False, 0.5, 1.0, 0.2, 0.25)[0] == -1.0
    assert scalar_step_reward("paper", True, False, 0.5, 1.0, 0.2, 0.25)[0] == -1.0
    with pytest.raises(ValueError, match="allowed"):
        scalar_step_reward("nope", False, False, 0.5, 1.0, 0.2, 0.25)


@pytest.mark.parametrize("name", ["paper", "crowdnav"])
def test_scalar_fast_path_terms_are_python_floats_for_numpy_scalars(name):
    """NumPy scalars in (as a caller of RouteProgress.advance may pass): the same values, and
    the terms come back as Python floats, as step_reward gives them."""
    d, q = np.float64(0.05), np.float64(0.75)
    for c, r in [(False, False), (False, True), (True, False)]:
        got, terms = scalar_step_reward(name, c, r, d, q, 0.2, 0.25)
        want, want_terms = step_reward(name, StepEvents(c, r, d, q, 0.2, 0.25))
        assert got == want and terms == want_terms
        assert all(type(v) is float for v in terms.values()) and type(got) is float
