"""Train the robots of ``multi_robot_v0`` with Ray RLlib PPO (one shared policy).

The path for users who train across a cluster: RLlib runs the parallel env through its own
PettingZoo wrapper (``ParallelPettingZooEnv``), so agents that leave mid-episode are handled by
RLlib itself, and ``num_env_runners`` scales sampling over a Ray cluster. Written for RLlib's
new API stack (``RLModule``, ``Learner``, ``EnvRunner``; checked with Ray 2.61). Needs the
``ray`` extra (``pip install "socnav[multiagent,ray]"``; ``ray[rllib]`` pins its own
Gymnasium, so give it its own venv).

Two things it adds around the env (for training only; the evaluation uses the plain env):

* ``__all__``: RLlib's wrapper ends an episode only when every agent of the last step
  terminated, or every one truncated. When the last robots leave in one step, one terminated
  (goal or collision) and another truncated (time limit), it sets neither and RLlib steps an
  env that has ended (``call reset() before step()``). :class:`SocNavRLlibEnv` ends the
  episode when every agent has left.
* The paper's reward is sparse (nothing until a goal is reached): on it alone, an earlier
  version of this script learned in 20 iterations to avoid collisions but reached no goal. As
  in ``multi_robot_ppo_sb3.py``, training turns on the env's potential-based progress term
  (``progress_reward``: ``k * (d_goal before - d_goal after)`` per step; ``--progress-reward 0``
  trains on the paper's reward alone).

Run::

    python examples/multi_robot_rllib.py                 # 20 PPO iterations of 4000 steps
    python examples/multi_robot_rllib.py --tiny          # one tiny iteration (smoke test)
    python examples/multi_robot_rllib.py --env-runners 8 # sample on 8 Ray workers

It prints the robots' success rate before and after training (greedy actions of the shared
module, evaluated on seeded episodes outside RLlib).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import ray
import torch
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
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


class SocNavRLlibEnv(ParallelPettingZooEnv):
    """RLlib's ``ParallelPettingZooEnv`` that ends the episode when every agent has left."""

    def step(self, action_dict):
        obs, rewards, terminateds, truncateds, infos = self.par_env.step(action_dict)
        done = not self.par_env.agents
        # The episode is terminated if all of the last agents terminated, truncated otherwise;
        # each agent's own flag stays as the env gave it (RLlib bootstraps truncated agents).
        terminateds["__all__"] = done and all(terminateds.values())
        truncateds["__all__"] = done and not terminateds["__all__"]
        return obs, rewards, terminateds, truncateds, infos


def env_creator(config: dict) -> SocNavRLlibEnv:
    return SocNavRLlibEnv(multi_robot_v0.parallel_env(**{**ENV_KWARGS, **config}))


def build(args):
    register_env(ENV_NAME, env_creator)
    config = (
        PPOConfig()
        .environment(ENV_NAME, env_config={"progress_reward": args.progress_reward})
        .env_runners(num_env_runners=args.env_runners)
        .multi_agent(
            policies={POLICY},
            policy_mapping_fn=lambda agent_id, *a, **kw: POLICY,  # parameter sharing
        )
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(
                rl_module_specs={
                    POLICY: RLModuleSpec(model_config=DefaultModelConfig(fcnet_hiddens=[64, 64]))
                }
            )
        )
        .training(
            train_batch_size_per_learner=args.batch,
            minibatch_size=min(args.batch, 256),
            num_epochs=4 if args.tiny else 10,
            lr=3e-4,
            gamma=0.98,
            lambda_=0.95,
            entropy_coeff=0.01,
        )
        .debugging(seed=args.seed)
    )
    return config.build_algo()


def success_rate(algo, episodes: int, seed: int) -> float:
    """Fraction of robots that reach their goal with the shared module's greedy actions, over
    ``episodes`` episodes (seeds seed..) of the plain env (no shaping)."""
    module = algo.get_module(POLICY)  # the local (or first remote) EnvRunner's copy
    env = multi_robot_v0.parallel_env(**ENV_KWARGS)
    successes = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        while env.agents:
            batch = torch.as_tensor(np.stack([obs[a] for a in env.agents]))
            with torch.no_grad():
                logits = module.forward_inference({"obs": batch})["action_dist_inputs"]
            obs, _, _, _, infos = env.step(dict(zip(env.agents, logits.argmax(-1).tolist())))
            successes += [i["is_success"] for i in infos.values() if "is_success" in i]
    return float(np.mean(successes))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=20)
    parser.add_argument("--batch", type=int, default=4000, help="env steps per iteration")
    parser.add_argument("--env-runners", type=int, default=0, help="Ray sampling workers")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes")
    parser.add_argument(
        "--progress-reward", type=float, default=1.0, help="the env's shaping term (0: off)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tiny", action="store_true", help="one iteration of 128 steps")
    args = parser.parse_args()
    if args.tiny:
        args.iterations, args.batch, args.episodes = 1, 128, 1

    # The driver holds the Learner (and, with --env-runners 0, the EnvRunner): a 64x64 MLP
    # gains little from intra-op threads (in the SB3 example they cost 6x on 2 shared cores).
    torch.set_num_threads(1)
    ray.init(num_cpus=max(2, args.env_runners + 1), include_dashboard=False, log_to_driver=False)
    try:
        algo = build(args)
        before = success_rate(algo, args.episodes, seed=10_000)
        start = time.perf_counter()
        for i in range(args.iterations):
            result = algo.train()
            runners = result.get("env_runners", {})
            ret = runners.get("episode_return_mean", float("nan"))
            steps = runners.get("num_env_steps_sampled_lifetime", 0)
            print(
                f"iteration {i + 1}: episode return mean {ret:.2f} "
                f"(summed over robots, shaping included), {steps:.0f} env steps so far"
            )
        seconds = time.perf_counter() - start
        after = success_rate(algo, args.episodes, seed=10_000)
        print(f"training: {args.iterations} iterations in {seconds:.0f} s")
        print(f"success before: {before:.2f}   success after: {after:.2f}")
        algo.stop()
    finally:
        ray.shutdown()


if __name__ == "__main__":
    main()
