"""SARL: attention value network + one-step lookahead, trained by imitation then TD learning."""

from socnav_agents.sarl.sarl import SARL
from socnav_agents.sarl.value_policy import (
    Lookahead,
    ObservationMismatchError,
    SarlPolicy,
    ValueNetwork,
)

__all__ = ["SARL", "Lookahead", "ObservationMismatchError", "SarlPolicy", "ValueNetwork"]
