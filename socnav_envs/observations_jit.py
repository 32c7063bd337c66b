"""The single-robot observation written in one compiled call (Numba, ``@njit(cache=True,
error_model="numpy")``, no ``fastmath``).

:func:`~socnav_envs.observations.robot_observation` fills the ``robot`` row, the ``humans`` rows
and the ``mask`` with a dozen NumPy calls; :func:`fill_observation` writes the same entries
into arrays the caller allocates: each float32 entry is the cast (round to nearest) of the same
float64 value, padded and hidden slots are ``0.0``, the mask ``1`` for a shown human and ``0``
elsewhere, so the observation is the same bytes (tested against the NumPy builder). Importing
this module imports ``numba``; the env uses it only when its world runs compiled (the ``numba``
ORCA backend, the default).
"""

from __future__ import annotations

from numba import njit


@njit(cache=True, error_model="numpy")
def fill_observation(
    positions, velocities, radii, goal, v_pref, theta, visible, use_visible, robot, humans, mask
):
    """Write the observation of a state whose body 0 is the robot and bodies 1.. the humans.

    Args:
        positions: (m, 2) float64 body positions.
        velocities: (m, 2) float64 body velocities.
        radii: (m,) float64 body radii.
        goal: (2,) float64 the robot's goal.
        v_pref: the robot's preferred speed.
        theta: the robot's heading.
        visible: (m - 1,) bool, the humans shown (read only when ``use_visible``).
        use_visible: whether ``visible`` applies (else every human is shown).
        robot: (9,) out, px, py, vx, vy, radius, gx, gy, v_pref, theta.
        humans: (num_slots, 5) out, px, py, vx, vy, radius per slot (zeros when not shown).
        mask: (num_slots,) out, 1 for a shown human, else 0 (int8, or float32 for the flat
            layout's mask).
    """
    robot[0] = positions[0, 0]
    robot[1] = positions[0, 1]
    robot[2] = velocities[0, 0]
    robot[3] = velocities[0, 1]
    robot[4] = radii[0]
    robot[5] = goal[0]
    robot[6] = goal[1]
    robot[7] = v_pref
    robot[8] = theta
    n = positions.shape[0] - 1
    for i in range(humans.shape[0]):
        if i < n and (not use_visible or visible[i]):
            humans[i, 0] = positions[i + 1, 0]
            humans[i, 1] = positions[i + 1, 1]
            humans[i, 2] = velocities[i + 1, 0]
            humans[i, 3] = velocities[i + 1, 1]
            humans[i, 4] = radii[i + 1]
            mask[i] = 1
        else:
            for k in range(5):
                humans[i, k] = 0.0
            mask[i] = 0
