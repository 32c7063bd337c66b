"""SARL: attention value network + one-step lookahead, trained by imitation then TD learning."""

from socnav_agents.sarl.policies import (
    Lookahead,
    ObservationMismatchError,
    SarlPolicy,
    ValueNetwork,
)
from socnav_agents.sarl.sarl import SARL

__all__ = ["SARL", "Lookahead", "ObservationMismatchError", "SarlPolicy", "ValueNetwork"]
