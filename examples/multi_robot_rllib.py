"""Train the robots of ``multi_robot_v0`` with Ray RLlib PPO (one shared policy).

The path for users who train across a cluster: RLlib runs the parallel env through its own
PettingZoo wrapper (``ParallelPettingZooEnv``), so agents that leave mid-episode are handled by
RLlib itself, and ``num_env_runners`` scales sampling over a Ray cluster. Needs the ``ray``
extra (``pip install "socnav[multiagent,ray]"``).

Run::

    python examples/multi_robot_rllib.py                 # 20 PPO iterations
    python examples/multi_robot_rllib.py --tiny          # one tiny iteration (smoke test)
    python examples/multi_robot_rllib.py --env-runners 8 # sample on 8 Ray workers

It prints the robots' success rate before and after training (greedy actions of the shared
module, evaluated on seeded episodes outside RLlib).
"""

from __future__ import annotations

import argparse

import numpy as np
import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

from socnav_envs import multi_robot_v0

ENV_NAME = "socnav_multi_robot_v0"
ENV_KWARGS = {
    "num_robots": 3,
    "num_humans": 3,
    "scenario": "circle",
    "observation": "flat",
    "human_policy": "orca",
}
POLICY = "shared"


def env_creator(config: dict) -> ParallelPettingZooEnv:
    return ParallelPettingZooEnv(multi_robot_v0.parallel_env(**{**ENV_KWARGS, **config}))


def build(args):
    register_env(ENV_NAME, env_creator)
    config = (
        PPOConfig()
        .environment(ENV_NAME, env_config={})
        .env_runners(num_env_runners=args.env_runners)
        .multi_agent(
            policies={POLICY},
            policy_mapping_fn=lambda agent_id, *a, **kw: POLICY,  # parameter sharing
        )
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={POLICY: RLModuleSpec()}))
        .training(
            train_batch_size_per_learner=args.batch,
            minibatch_size=min(args.batch, 256),
            num_epochs=4 if args.tiny else 10,
            lr=3e-4,
            gamma=0.98,
        )
    )
    return config.build_algo() if hasattr(config, "build_algo") else config.build()


def greedy_actions(algo, observations: dict) -> dict:
    """Greedy actions of the shared module for a dict of flat observations."""
    import torch

    agents = list(observations)
    batch = torch.as_tensor(np.stack([observations[a] for a in agents]))
    module = algo.get_module(POLICY)
    with torch.no_grad():
        logits = module.forward_inference({"obs": batch})["action_dist_inputs"]
    return dict(zip(agents, logits.argmax(-1).tolist()))


def success_rate(algo, episodes: int, seed: int) -> float:
    env = multi_robot_v0.parallel_env(**ENV_KWARGS)
    successes = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        while env.agents:
            obs, _, _, _, infos = env.step(greedy_actions(algo, obs))
            successes += [i["is_success"] for i in infos.values() if "is_success" in i]
    return float(np.mean(successes))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=20)
    parser.add_argument("--batch", type=int, default=4000, help="agent steps per iteration")
    parser.add_argument("--env-runners", type=int, default=0, help="Ray sampling workers")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes")
    parser.add_argument("--tiny", action="store_true", help="one iteration of 128 steps")
    args = parser.parse_args()
    if args.tiny:
        args.iterations, args.batch, args.episodes = 1, 128, 1
    ray.init(num_cpus=max(2, args.env_runners + 1), include_dashboard=False, log_to_driver=False)
    try:
        algo = build(args)
        before = success_rate(algo, args.episodes, seed=10_000)
        for i in range(args.iterations):
            result = algo.train()
            runners = result.get("env_runners", {})
            ret = runners.get("episode_return_mean", float("nan"))
            print(f"iteration {i + 1}: episode return mean {ret:.2f}")
        after = success_rate(algo, args.episodes, seed=10_000)
        print(f"success before: {before:.2f}   success after: {after:.2f}")
        algo.stop()
    finally:
        ray.shutdown()


if __name__ == "__main__":
    main()
