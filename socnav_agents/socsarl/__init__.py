"""SOCSARL and SOCSARL-OL: any value-based base policy plus the social module S.

See the "Online context learning (SOCSARL-OL)" section of ``docs/social.md``::

    from socnav_agents import load_pretrained

    policy = load_pretrained("socsarl-ol")  # bundled SARL + bundled S, adapted online
    policy.reset()                          # at every episode start
    action, _ = policy.predict(obs, deterministic=True)
    policy.adaptation_events                # every retrain of S
"""

from socnav_agents.social.online import (
    AdaptationCheck,
    AdaptationEvent,
    OnlineContextLearner,
    StateBuffer,
)
from socnav_agents.socsarl.pretrained import load_socsarl
from socnav_agents.socsarl.scoring import NumpySocialScorer
from socnav_agents.socsarl.social_policy import SocialNavigationPolicy

__all__ = [
    "AdaptationCheck",
    "AdaptationEvent",
    "NumpySocialScorer",
    "OnlineContextLearner",
    "SocialNavigationPolicy",
    "StateBuffer",
    "load_socsarl",
]
