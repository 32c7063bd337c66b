"""Shared agent utilities: observation checks, env introspection, replay buffer, evaluation."""

from socnav_agents.common.buffers import TransitionBuffer
from socnav_agents.common.evaluation import evaluate_policy_metrics
from socnav_agents.common.preprocessing import env_config, parse_observation

__all__ = ["TransitionBuffer", "env_config", "evaluate_policy_metrics", "parse_observation"]
