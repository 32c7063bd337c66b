"""A fixed-capacity ring buffer of SARL joint-state transitions."""

from __future__ import annotations

import numpy as np

from socnav_envs.observations import JOINT_DIM


class TransitionBuffer:
    """Replay memory of ``(s, mask, r, s', mask', terminated, discount)`` on joint states.

    The joint states are stored already rotated (``float32`` (N, 13)), so a training batch is
    three array gathers. Sampling draws from the generator it is given, so a seeded run is
    reproducible.

    Args:
        capacity: maximum number of transitions (oldest overwritten first).
        num_slots: number of human slots N of every stored state.
    """

    def __init__(self, capacity: int, num_slots: int) -> None:
        if capacity < 1:
            raise ValueError(f"capacity={capacity} must be >= 1")
        self.capacity = int(capacity)
        self.num_slots = int(num_slots)
        n = self.num_slots
        self.states = np.zeros((capacity, n, JOINT_DIM), np.float32)
        self.masks = np.zeros((capacity, n), bool)
        self.next_states = np.zeros((capacity, n, JOINT_DIM), np.float32)
        self.next_masks = np.zeros((capacity, n), bool)
        self.rewards = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, np.float32)
        self.discounts = np.zeros(capacity, np.float32)
        self.pos = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, s, m, r, s2, m2, terminated, discount) -> None:
        """Add a batch of K transitions (leading axis K on every argument)."""
        k = len(r)
        idx = (self.pos + np.arange(k)) % self.capacity
        self.states[idx] = s
        self.masks[idx] = m
        self.rewards[idx] = r
        self.next_states[idx] = s2
        self.next_masks[idx] = m2
        self.terminated[idx] = terminated
        self.discounts[idx] = discount
        self.pos = int((self.pos + k) % self.capacity)
        self.size = int(min(self.size + k, self.capacity))

    def sample(self, batch_size: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        idx = rng.integers(0, self.size, size=batch_size)
        return (
            self.states[idx],
            self.masks[idx],
            self.rewards[idx],
            self.next_states[idx],
            self.next_masks[idx],
            self.terminated[idx],
            self.discounts[idx],
        )
