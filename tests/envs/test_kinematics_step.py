"""The one-action path of ``RobotKinematics.action_velocities`` (the single env's step): the
same arrays as the batch path, its own copies, and the same errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from socnav_envs.core.kinematics import RobotKinematics


def test_one_discrete_action_equals_the_batch_path():
    """Every action, as int and as np.int64: the rows of the batch path's result, fresh
    writable arrays (the table is not exposed). Action 16 * 4 + 4 is the fastest speed at a
    heading of pi/2: (0, v_pref)."""
    k = RobotKinematics("holonomic", "discrete", 1.0, 0.25)
    every_v, every_h = k.action_velocities(np.arange(80), 0.3)
    for a in range(80):
        for action in (a, np.int64(a)):
            v, h = k.action_velocities(action, 0.3, single=True)
            assert v.shape == (1, 2) and h.shape == (1,)
            assert v.tobytes() == every_v[a : a + 1].tobytes()
            assert h.tobytes() == every_h[a : a + 1].tobytes()
            assert not np.shares_memory(v, k._table) and v.flags.writeable
    v, h = k.action_velocities(68, 0.0, single=True)
    assert abs(v[0, 0]) < 1e-15 and v[0, 1] == 1.0 and h[0] == math.pi / 2
    v[0, 0] = 5.0  # a caller's change does not reach the table
    assert k.action_velocities(68, 0.0, single=True)[0][0, 0] != 5.0
    # (an integral float is a valid action, through the general path)
    assert k.action_velocities(3.0, 0.0, single=True)[0].tobytes() == every_v[3:4].tobytes()


@pytest.mark.parametrize("action", [80, -1, np.int64(80), True, 3.5, [3]])
def test_one_discrete_action_keeps_the_checks(action):
    k = RobotKinematics("holonomic", "discrete", 1.0, 0.25)
    with pytest.raises(ValueError):
        k.action_velocities(action, 0.0, single=True)
