"""Observation layouts and the SARL joint state.

The env's ``Dict`` observation:

====================  ===========  ===============================================================
key                   shape        content
====================  ===========  ===============================================================
``robot``             (9,)         px, py, vx, vy, radius, gx, gy, v_pref, theta (m, m/s, rad)
``humans``            (N, 5)       px, py, vx, vy, radius per human slot (zeros when padded)
``mask``              (N,)         1 where the slot holds an observed human, 0 for padding
                                   (and for an unseen human: sensor, absent replay pedestrian)
====================  ===========  ===============================================================

N is the maximum number of humans. ``"flat"`` concatenates robot, humans (row-major) and mask
into one float32 vector of size 9 + 6 N, for SB3's ``MlpPolicy``.

Every builder of these layouts lives here: :func:`self_row` and :func:`crowd_rows` (one
agent's rows), :func:`robot_observation` (the single-robot env's observation of a state),
:func:`agent_observation` (the multi-robot env's, with its ``is_robot`` flags) and
:func:`robot_rows` (``robot`` rows of many hypothetical next states at once, for SARL's
lookahead).

:func:`joint_state` turns either layout (batched or not) into SARL's rotated 13-vectors (spec
§2), the one function the agents use.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np
from gymnasium import spaces

ROBOT_DIM = 9
HUMAN_DIM = 5
JOINT_DIM = 13
SELF_DIM = 6
#: Finite bound of every Box entry (m, m/s). Nothing in an episode comes near it: the longest
#: time limit (300 s at <= 1.3 m/s) keeps every body within a few hundred metres.
OBS_BOUND = 1e4
ROBOT_FIELDS = ("px", "py", "vx", "vy", "radius", "gx", "gy", "v_pref", "theta")
HUMAN_FIELDS = ("px", "py", "vx", "vy", "radius")


# ---------------------------------------------------------------------------------- builders
def self_row(
    position: np.ndarray,
    velocity: np.ndarray,
    radius: float,
    goal: np.ndarray,
    v_pref: float,
    theta: float,
) -> np.ndarray:
    """The ``robot`` entry of one agent: px, py, vx, vy, radius, gx, gy, v_pref, θ (float32)."""
    # Through Python floats (``tolist``): cheaper than nine NumPy scalar look-ups, same values.
    return np.array(
        [*position.tolist(), *velocity.tolist(), radius, *goal.tolist(), v_pref, theta],
        dtype=np.float32,
    )


def robot_rows(
    positions: np.ndarray,
    velocities: np.ndarray,
    headings: np.ndarray,
    template: np.ndarray,
) -> np.ndarray:
    """``robot`` rows of many states at once: positions (..., 2), velocities (..., 2) and
    headings (...) of the agent, its radius, goal and v_pref taken from ``template`` (..., 9)
    rows (broadcast), float64. SARL's lookahead builds its next states with it."""
    rows = np.empty((*headings.shape, ROBOT_DIM))
    rows[..., 0:2] = positions
    rows[..., 2:4] = velocities
    rows[..., 4:8] = template[..., 4:8]
    rows[..., 8] = headings
    return rows


def crowd_rows(
    num_slots: int,
    positions: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    visible: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``humans`` (num_slots, 5) rows and the ``mask`` of a crowd, padded with zeros.

    ``visible`` ((n,) bool, default all): the humans the agent observes; the others keep their
    slot, masked 0 with a zero row (an unseen human, as padding)."""
    n = len(positions)
    rows = (np.empty if n == num_slots else np.zeros)((num_slots, HUMAN_DIM), dtype=np.float32)
    _fill_crowd(rows, n, positions, velocities, radii)
    if n == num_slots:
        mask = _full_mask(num_slots)
    else:
        mask = np.zeros(num_slots, dtype=np.int8)
        mask[:n] = 1
    if visible is not None:
        _hide(rows, mask, visible)
    return rows, mask


#: num_slots -> a read-only mask of ones (copied: cheaper than ``np.ones``, a Python function).
_ONES: dict[int, np.ndarray] = {}


def _full_mask(num_slots: int) -> np.ndarray:
    """A fresh int8 mask of ``num_slots`` ones."""
    ones = _ONES.get(num_slots)
    if ones is None:
        ones = _ONES[num_slots] = np.ones(num_slots, dtype=np.int8)
        ones.flags.writeable = False
    return ones.copy()


def _fill_crowd(
    rows: np.ndarray, n: int, positions: np.ndarray, velocities: np.ndarray, radii: np.ndarray
) -> None:
    """Write n humans' rows px, py, vx, vy, radius into the first n of ``rows`` (num_slots, 5;
    the caller zeroes the rest): one ``concatenate`` into the float32 rows, each entry the
    float32 cast of its float64 value, as three slice assignments would give."""
    out = rows if n == len(rows) else rows[:n]
    np.concatenate((positions, velocities, np.asarray(radii)[:, None]), axis=1, out=out)


def _hide(rows: np.ndarray, mask: np.ndarray, visible: np.ndarray) -> None:
    """Zero the rows and mask entries of the humans not ``visible`` ((n,) bool)."""
    hidden = np.flatnonzero(~np.asarray(visible, dtype=bool))
    if len(hidden):
        rows[hidden] = 0.0
        mask[hidden] = 0


def robot_observation(
    layout: str,
    num_slots: int,
    positions: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    goal: np.ndarray,
    v_pref: float,
    theta: float,
    visible: np.ndarray | None = None,
    compiled: bool = False,
):
    """The single-robot observation (``layout`` ``"dict"`` or ``"flat"``) of a state whose
    body 0 is the robot and bodies 1.. the humans (``visible``: see :func:`crowd_rows`).

    ``compiled``: the entries written in one compiled call
    (:func:`socnav_envs.observations_jit.fill_observation`, imports numba) instead of a dozen
    NumPy calls; the same arrays, byte for byte (tested)."""
    if compiled and len(positions) - 1 <= num_slots:
        jit = _OBS_JIT[0] or _load_obs_jit()
        shown = _NO_VISIBLE if visible is None else np.asarray(visible, dtype=bool)
        args = (positions, velocities, radii, goal, float(v_pref), float(theta), shown)
        if layout == "dict":
            robot = np.empty(ROBOT_DIM, dtype=np.float32)
            humans = np.empty((num_slots, HUMAN_DIM), dtype=np.float32)
            mask = np.empty(num_slots, dtype=np.int8)
            jit.fill_observation(*args, visible is not None, robot, humans, mask)
            return {"robot": robot, "humans": humans, "mask": mask}
        flat = np.empty(flat_size(num_slots), dtype=np.float32)
        end = ROBOT_DIM + num_slots * HUMAN_DIM
        rows = flat[ROBOT_DIM:end].reshape(num_slots, HUMAN_DIM)
        jit.fill_observation(*args, visible is not None, flat[:ROBOT_DIM], rows, flat[end:])
        return flat
    robot = self_row(positions[0], velocities[0], radii[0], goal, v_pref, theta)
    humans, mask = crowd_rows(num_slots, positions[1:], velocities[1:], radii[1:], visible)
    obs = {"robot": robot, "humans": humans, "mask": mask}
    return obs if layout == "dict" else flatten(obs)


#: :mod:`socnav_envs.observations_jit` once a compiled observation has imported it (numba).
_OBS_JIT: list = [None]
_NO_VISIBLE = np.zeros(0, dtype=bool)


def _load_obs_jit():
    """:mod:`socnav_envs.observations_jit`, imported on first use (it imports numba)."""
    from socnav_envs import observations_jit

    _OBS_JIT[0] = observations_jit
    return observations_jit


class ObservationView(NamedTuple):
    """The inputs of one single-robot observation (:func:`robot_observation`'s arguments after
    ``layout`` and ``num_slots``, in its order): a state whose body 0 is the robot and bodies
    1.. the humans, as the robot sees them.

    ``robot_observation(layout, num_slots, *view)`` builds one; :func:`stack_robot_observations`
    builds a batch of them in one array computation per crowd size (the native vector env).
    """

    positions: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray
    goal: np.ndarray
    v_pref: float
    theta: float
    visible: np.ndarray | None = None


def stack_robot_observations(layout: str, num_slots: int, views: Sequence[ObservationView]):
    """The observations of many views, stacked along a leading axis: exactly
    ``stack_observations([robot_observation(layout, num_slots, *v) for v in views], layout)``
    (every entry is the float32 or int8 cast of the same float64 value), but computed with one
    set of array operations per group of views with the same number of bodies instead of a
    dozen small ones per view."""
    E = len(views)
    if E == 0:
        raise ValueError("stack_robot_observations needs at least one view, got none")
    robot = np.empty((E, ROBOT_DIM), dtype=np.float32)
    humans = np.zeros((E, num_slots, HUMAN_DIM), dtype=np.float32)
    mask = np.zeros((E, num_slots), dtype=np.int8)
    groups: dict[int, list[int]] = {}
    for e, view in enumerate(views):
        groups.setdefault(len(view.positions), []).append(e)
    for m, members in groups.items():
        group = [views[e] for e in members]
        whole = len(members) == E  # (the common case: one crowd size, no fancy indexing)
        G = len(group)
        # (np.concatenate of the rows then a reshape: np.array's stack at a third of its cost)
        pos = np.concatenate([v.positions for v in group]).reshape(G, m, 2)
        vel = np.concatenate([v.velocities for v in group]).reshape(G, m, 2)
        radii = np.concatenate([v.radii for v in group]).reshape(G, m)
        goals = np.concatenate([v.goal for v in group]).reshape(G, 2)
        rows = np.empty((len(group), ROBOT_DIM))
        rows[:, 0:2] = pos[:, 0]
        rows[:, 2:4] = vel[:, 0]
        rows[:, 4] = radii[:, 0]
        rows[:, 5:7] = goals
        rows[:, 7] = [v.v_pref for v in group]
        rows[:, 8] = [v.theta for v in group]
        n = m - 1
        h = humans if whole else np.zeros((len(group), num_slots, HUMAN_DIM), dtype=np.float32)
        k = mask if whole else np.zeros((len(group), num_slots), dtype=np.int8)
        h[:, :n, 0:2] = pos[:, 1:]
        h[:, :n, 2:4] = vel[:, 1:]
        h[:, :n, 4] = radii[:, 1:]
        k[:, :n] = 1
        if any(v.visible is not None for v in group):
            seen = np.array(
                [np.ones(n, dtype=bool) if v.visible is None else v.visible for v in group]
            )
            hidden = ~np.asarray(seen, dtype=bool)
            h[:, :n][hidden] = 0.0
            k[:, :n][hidden] = 0
        if whole:
            robot[:] = rows
        else:
            robot[members], humans[members], mask[members] = rows, h, k
    obs = {"robot": robot, "humans": humans, "mask": mask}
    return obs if layout == "dict" else flatten(obs)


def agent_observation(
    layout: str,
    num_slots: int,
    agent: int,
    num_robots: int,
    positions: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    goal: np.ndarray,
    v_pref: float,
    theta: float,
    visible: np.ndarray | None = None,
):
    """The multi-robot observation of body ``agent``: its own row, every other body (robots
    first, in index order) and ``is_robot`` flags; ``"flat"`` appends the flags to the flat
    single-robot vector (size 9 + 7 N). ``visible``: over the other bodies in that order, see
    :func:`crowd_rows` (an unseen entry is all padding, ``is_robot`` 0 too)."""
    own = self_row(positions[agent], velocities[agent], radii[agent], goal, v_pref, theta)
    others = np.delete(np.arange(len(positions)), agent)
    humans, mask = crowd_rows(
        num_slots, positions[others], velocities[others], radii[others], visible
    )
    is_robot = np.zeros(num_slots, dtype=np.int8)
    is_robot[: len(others)] = others < num_robots
    if visible is not None:
        is_robot &= mask
    obs = {"robot": own, "humans": humans, "mask": mask, "is_robot": is_robot}
    if layout == "dict":
        return obs
    return np.concatenate([flatten(obs), is_robot.astype(np.float32)])


def fit_crowd_slots(obs: Mapping[str, np.ndarray], num_slots: int) -> dict[str, np.ndarray]:
    """A single ``Dict`` observation re-laid on ``num_slots`` human slots (a model trained with
    another maximum crowd size can then act in this env).

    Real humans keep their order. With at most ``num_slots`` of them the result is exactly the
    observation an env with ``num_slots`` slots gives (humans first, zero padding). With more,
    the ``num_slots`` nearest to the robot (centre distance; ties to the lower slot) are kept,
    still in their order: the others are dropped from the view.
    """
    if isinstance(num_slots, bool) or not isinstance(num_slots, (int, np.integer)):
        raise ValueError(f"num_slots={num_slots!r} must be an int >= 1")
    if num_slots < 1:
        raise ValueError(f"num_slots={num_slots} must be >= 1")
    o = as_dict_obs(obs)
    robot, humans, mask = o["robot"], o["humans"], np.asarray(o["mask"]).astype(bool)
    if humans.ndim != 2:
        raise ValueError(f"fit_crowd_slots takes one observation, got humans {humans.shape}")
    real = np.flatnonzero(mask)
    if len(real) > num_slots:
        d = np.hypot(humans[real, 0] - robot[0], humans[real, 1] - robot[1])
        real = np.sort(real[np.argsort(d, kind="stable")[:num_slots]])
    rows = np.zeros((num_slots, HUMAN_DIM), dtype=np.float32)
    rows[: len(real)] = humans[real]
    new_mask = np.zeros(num_slots, dtype=np.int8)
    new_mask[: len(real)] = 1
    return {"robot": np.asarray(robot, dtype=np.float32), "humans": rows, "mask": new_mask}


def crowd_slots(space: spaces.Space) -> tuple[str, int] | None:
    """``(layout, slots)`` of an observation space in one of the env's layouts (``"dict"``
    with its ``mask`` size, or ``"flat"`` of size 9 + 6 N), else ``None``."""
    if isinstance(space, spaces.Dict) and "mask" in space.spaces:
        return "dict", int(space["mask"].shape[0])
    if isinstance(space, spaces.Box) and len(space.shape) == 1:
        n, rest = divmod(space.shape[0] - ROBOT_DIM, HUMAN_DIM + 1)
        if n >= 1 and rest == 0:
            return "flat", n
    return None


def stack_observations(observations: list, layout: str):
    """Observations of one layout stacked along a new leading batch axis (a dict of arrays for
    ``"dict"``, one array for ``"flat"``; ``np.array`` of the list: ``np.stack``'s result at a
    fraction of its cost for many small arrays)."""
    if layout == "dict":
        return {k: np.array([o[k] for o in observations]) for k in observations[0]}
    return np.array(observations)


# ---------------------------------------------------------------------------------- spaces
def action_space(kinematics) -> spaces.Space:
    """The Gymnasium action space of a :class:`~socnav_envs.core.kinematics.RobotKinematics`
    (``Discrete`` table or continuous ``Box``); both envs build every agent's space with it."""
    if kinematics.action_type == "discrete":
        return spaces.Discrete(kinematics.num_discrete_actions)
    low, high = kinematics.continuous_bounds
    return spaces.Box(low.astype(np.float32), high.astype(np.float32))


def dict_space(max_humans: int) -> spaces.Dict:
    return spaces.Dict(
        {
            "robot": spaces.Box(-OBS_BOUND, OBS_BOUND, (ROBOT_DIM,), np.float32),
            "humans": spaces.Box(-OBS_BOUND, OBS_BOUND, (max_humans, HUMAN_DIM), np.float32),
            "mask": spaces.MultiBinary(max_humans),
        }
    )


def flat_space(max_humans: int) -> spaces.Box:
    return spaces.Box(-OBS_BOUND, OBS_BOUND, (flat_size(max_humans),), np.float32)


def flat_size(max_humans: int) -> int:
    return ROBOT_DIM + max_humans * (HUMAN_DIM + 1)


def flatten(obs: Mapping[str, np.ndarray]) -> np.ndarray:
    """Dict observation (batched or not) -> flat float32 vector(s)."""
    robot = np.asarray(obs["robot"], dtype=np.float32)
    lead = robot.shape[:-1]
    humans = np.asarray(obs["humans"], dtype=np.float32).reshape(*lead, -1)
    mask = np.asarray(obs["mask"], dtype=np.float32)
    return np.concatenate([robot, humans, mask], axis=-1)


def unflatten(flat: np.ndarray, max_humans: int | None = None) -> dict[str, np.ndarray]:
    """Flat vector(s) -> Dict observation. ``max_humans`` is inferred from the size if omitted."""
    flat = np.asarray(flat, dtype=np.float32)
    size = flat.shape[-1]
    n = (size - ROBOT_DIM) // (HUMAN_DIM + 1) if max_humans is None else max_humans
    if size != flat_size(n) or n < 0:
        raise ValueError(
            f"flat observation of size {size} does not match any crowd size: expected "
            f"9 + 6 * N (e.g. {flat_size(5)} for N = 5)"
        )
    lead = flat.shape[:-1]
    return {
        "robot": flat[..., :ROBOT_DIM],
        "humans": flat[..., ROBOT_DIM : ROBOT_DIM + n * HUMAN_DIM].reshape(*lead, n, HUMAN_DIM),
        "mask": flat[..., ROBOT_DIM + n * HUMAN_DIM :].astype(np.int8),
    }


def as_dict_obs(obs) -> dict[str, np.ndarray]:
    """Accept either layout and return the Dict one; clear error for anything else."""
    if isinstance(obs, Mapping):
        missing = {"robot", "humans", "mask"} - set(obs)
        if missing:
            raise ValueError(
                f"observation dict lacks keys {sorted(missing)}; expected 'robot', 'humans', 'mask'"
            )
        robot = np.asarray(obs["robot"])
        humans = np.asarray(obs["humans"])
        mask = np.asarray(obs["mask"])
        if (
            robot.shape[-1:] != (ROBOT_DIM,)
            or humans.shape[-1:] != (HUMAN_DIM,)
            or humans.shape[:-1] != mask.shape
            or humans.shape[:-2] != robot.shape[:-1]
        ):
            raise ValueError(
                f"observation shapes robot={robot.shape}, humans={humans.shape}, "
                f"mask={mask.shape} are inconsistent: expected robot (..., 9), "
                "humans (..., N, 5), mask (..., N)"
            )
        return {"robot": robot, "humans": humans, "mask": mask}
    return unflatten(np.asarray(obs))


def joint_state(obs, holonomic: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """SARL's joint state: one rotated 13-vector per human slot, and the mask.

    In the robot-centric frame whose x axis points from the robot to its goal::

        [d_g, v_pref, theta, r, v_x, v_y, p_x^i, p_y^i, v_x^i, v_y^i, r^i, d^i, r + r^i]

    (theta is 0 for a holonomic robot). Works on a single observation or a batch (any leading
    dims), in either layout.

    Returns:
        ``(states, mask)``: float32 (..., N, 13) and bool (..., N). Padded slots keep the robot's
        6 self entries (so the self state is readable with no human) and zeros elsewhere.
    """
    o = as_dict_obs(obs)
    robot = np.asarray(o["robot"], dtype=np.float64)
    humans = np.asarray(o["humans"], dtype=np.float64)
    mask = np.asarray(o["mask"]).astype(bool)
    px, py, vx, vy, r, gx, gy, v_pref, theta = (robot[..., k] for k in range(ROBOT_DIM))
    dx, dy = gx - px, gy - py
    rot = np.arctan2(dy, dx)
    cos, sin = np.cos(rot), np.sin(rot)
    # Filled column by column (computed in float64, stored as float32): the lookahead calls
    # this on every candidate, so it avoids stacking temporaries.
    out = np.empty((*robot.shape[:-1], humans.shape[-2], JOINT_DIM), np.float32)
    out[..., 0] = np.hypot(dx, dy)[..., None]
    out[..., 1] = v_pref[..., None]
    out[..., 2] = 0.0 if holonomic else (theta - rot)[..., None]
    out[..., 3] = r[..., None]
    out[..., 4] = (vx * cos + vy * sin)[..., None]
    out[..., 5] = (vy * cos - vx * sin)[..., None]
    c, s = cos[..., None], sin[..., None]
    hx = humans[..., 0] - px[..., None]
    hy = humans[..., 1] - py[..., None]
    hvx, hvy, hr = humans[..., 2], humans[..., 3], humans[..., 4]
    out[..., 6] = hx * c + hy * s
    out[..., 7] = hy * c - hx * s
    out[..., 8] = hvx * c + hvy * s
    out[..., 9] = hvy * c - hvx * s
    out[..., 10] = hr
    out[..., 11] = np.hypot(hx, hy)
    out[..., 12] = r[..., None] + hr
    out[..., SELF_DIM:][~mask] = 0.0
    return out, mask
