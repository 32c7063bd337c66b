"""A deep-set feature extractor over human slots, for SB3 policies on the robot-centric view.

Each human slot's 7 entries, with the robot's 6 self entries, pass through one shared MLP
(13 → ``hidden`` → ``hidden``); the embeddings of the real humans are pooled by a masked mean
and a masked max (zeros with no human), and concatenated with the self entries and the raw
entries of the ``nearest`` closest humans (by distance, nearest first; zeros where there are
fewer): ``features = [mean, max, self, nearest]`` of size ``2·hidden + 6 + 7·nearest``.
Permutation-invariant, any number of humans up to the slot count, padding ignored exactly.
"""

from __future__ import annotations

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from socnav_agents.ppo.frame import HUMAN_FEATURES
from socnav_envs.observations import SELF_DIM


class DeepSetExtractor(BaseFeaturesExtractor):
    """Masked mean- and max-pooled per-human embeddings, plus the robot's own entries.

    Args:
        observation_space: the :class:`~socnav_agents.ppo.frame.RobotCentric` Box
            (6 + 8 N entries).
        hidden: width of the per-human MLP (64).
        nearest: closest humans whose raw entries are features too (0: none).
    """

    def __init__(self, observation_space: spaces.Box, hidden: int = 64, nearest: int = 0) -> None:
        size = observation_space.shape[0]
        n, rest = divmod(size - SELF_DIM, HUMAN_FEATURES + 1)
        if rest or n < 1:
            raise ValueError(
                f"observation of size {size} is not a robot-centric view (6 + 8 N, N >= 1)"
            )
        if isinstance(hidden, bool) or not isinstance(hidden, int) or hidden < 1:
            raise ValueError(f"hidden={hidden!r} must be an int >= 1")
        if isinstance(nearest, bool) or not isinstance(nearest, int) or not 0 <= nearest <= n:
            raise ValueError(f"nearest={nearest!r} must be an int in [0, {n}] (the slots)")
        super().__init__(
            observation_space, features_dim=2 * hidden + SELF_DIM + nearest * HUMAN_FEATURES
        )
        self.num_slots = n
        self.hidden = hidden
        self.nearest = nearest
        self.embed = nn.Sequential(
            nn.Linear(SELF_DIM + HUMAN_FEATURES, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
        )

    def forward(self, obs: th.Tensor) -> th.Tensor:
        n = self.num_slots
        own = obs[:, :SELF_DIM]
        humans = obs[:, SELF_DIM : SELF_DIM + n * HUMAN_FEATURES].reshape(-1, n, HUMAN_FEATURES)
        mask = obs[:, SELF_DIM + n * HUMAN_FEATURES :]
        rows = th.cat([own[:, None, :].expand(-1, n, -1), humans], dim=-1)
        emb = self.embed(rows) * mask[..., None]
        count = mask.sum(dim=1, keepdim=True)
        mean = emb.sum(dim=1) / count.clamp(min=1.0)
        # ReLU embeddings are >= 0, so masked-out zeros never exceed a real human's maximum.
        # Without autograd (acting, validation) amax gives max's values without the indices
        # that only max's backward needs (~10x cheaper); the same bits, since no embedding is
        # ever -0.0 (ReLU of an addmm whose bias is never -0.0, times a 0/1 mask).
        peak = emb.max(dim=1).values if emb.requires_grad else emb.amax(dim=1)
        if not self.nearest:
            return th.cat([mean, peak, own], dim=-1)
        # Distance column (index 5 of the human entries); padding sorts last and is zeroed.
        distance = th.where(mask > 0, humans[..., 5], th.full_like(mask, float("inf")))
        order = th.argsort(distance, dim=1, stable=True)[:, : self.nearest]
        rows = th.gather(humans, 1, order[..., None].expand(-1, -1, HUMAN_FEATURES))
        rows = rows * th.gather(mask, 1, order)[..., None]
        return th.cat([mean, peak, own, rows.flatten(1)], dim=-1)
