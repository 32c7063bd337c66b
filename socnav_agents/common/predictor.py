"""SB3's ``predict`` for the built-in policies that act on socnav observations, written once.

:class:`ObservationPredictor` owns the signature every built-in shares,
``predict(observation, state=None, episode_start=None, deterministic=True, env=None)``, and the
checks of its observation (:func:`~socnav_agents.common.preprocessing.parse_observation`:
layout, shapes, NaN/inf, each named); a subclass implements only how a checked batch becomes
actions (:meth:`ObservationPredictor._predict_batch`). The SARL classes keep SB3's own
``BasePolicy``/``BaseAlgorithm`` ``predict`` (same signature) because they are SB3 objects.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from socnav_agents.common.preprocessing import parse_observation


class ObservationPredictor:
    """Base of the policies whose ``predict`` takes a socnav observation.

    :meth:`predict` checks the observation (Dict or flat, one or a batch), hands the batch to
    :meth:`_predict_batch` and returns SB3's ``(action, state)``: one action for an unbatched
    observation, an array of them for a batch; ``state`` is passed through unchanged.
    """

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
        env: Any = None,
    ) -> tuple[Any, Any]:
        """``(action, state)`` for ``observation``, as SB3's ``predict``.

        Args:
            observation: one observation or a batch (leading axis), Dict or flat layout.
            state: passed through (no built-in is recurrent).
            episode_start: bool or (B,) bools, true where an episode restarts; for the policies
                that keep per-episode state (the others ignore it).
            deterministic: greedy (``True``) or, where the policy has one, sampled action.
            env: the env that produced ``observation``, for the policies that read it (the
                others accept and ignore it, so every built-in takes the same call).

        Raises:
            ValueError: a malformed observation or a non-finite value in it, naming where.
        """
        batch, single = parse_observation(observation)
        actions = self._predict_batch(observation, batch, episode_start, deterministic, env)
        return (actions[0] if single else actions), state

    def _predict_batch(
        self,
        observation: Any,
        batch: dict[str, np.ndarray],
        episode_start: Any,
        deterministic: bool,
        env: Any,
    ) -> np.ndarray:
        """The ``(B, ...)`` actions of a checked batch.

        Args:
            observation: the observation as given (for code that reads its own layout).
            batch: it checked and batched: float64 ``robot`` (B, 9), ``humans`` (B, N, 5),
                bool ``mask`` (B, N).
            episode_start, deterministic, env: as :meth:`predict`.
        """
        raise NotImplementedError(f"{type(self).__name__} must implement _predict_batch")
