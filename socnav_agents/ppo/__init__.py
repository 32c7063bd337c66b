"""The PPO baseline: SB3 PPO in the robot-centric frame with a deep-set extractor over humans.

* :mod:`~socnav_agents.ppo.frame` — the goal-frame observation and actions
  (:class:`~socnav_agents.ppo.frame.RobotCentric`);
* :mod:`~socnav_agents.ppo.features` — :class:`~socnav_agents.ppo.features.DeepSetExtractor`;
* :mod:`~socnav_agents.ppo.policy` — pickle-free save/load and
  :class:`~socnav_agents.ppo.policy.PPOPolicy`, which acts on any env of the family
  (``load_pretrained("ppo")``, the benchmark's ``ppo``).

Trained by ``examples/train_ppo.py`` (docs/ppo.md; the run: docs/records/ppo_training.md).
"""

from socnav_agents.ppo.features import DeepSetExtractor
from socnav_agents.ppo.frame import RobotCentric, robot_centric, to_goal_action, to_world_action

__all__ = [
    "DeepSetExtractor",
    "RobotCentric",
    "robot_centric",
    "to_goal_action",
    "to_world_action",
]
