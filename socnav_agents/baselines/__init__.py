"""Non-learning robot policies in the SB3 ``predict`` API, for benchmarks and demonstrations."""

from socnav_agents.baselines.reactive import (
    GoalSeekingPolicy,
    ORCAPolicy,
    RobotPolicy,
    SocialForceRobotPolicy,
)

BASELINES = {
    "orca": ORCAPolicy,
    "social_force": SocialForceRobotPolicy,
    "goal_seeking": GoalSeekingPolicy,
}

__all__ = ["BASELINES", "GoalSeekingPolicy", "ORCAPolicy", "RobotPolicy", "SocialForceRobotPolicy"]
