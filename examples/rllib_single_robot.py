"""Train the single robot of ``CircleCrossing-v0`` with Ray RLlib PPO on the native vector env.

RLlib's new API stack (``RLModule``, ``Learner``, ``EnvRunner``; checked with Ray 2.61) builds
each env runner's envs with ``gymnasium.make_vec``; its ``gym_env_vectorize_mode`` picks how.
``"vector_entry_point"`` (this script's default, ``--vectorize native``) hands the id's own
vector entry point the whole batch: every env runner steps ``--num-envs`` worlds in one
:class:`~socnav_envs.envs.vector.SocNavVectorEnv` (one process, the crowds batched), with the
autoreset RLlib expects (``NEXT_STEP``). ``--vectorize sync`` is RLlib's default (Gymnasium's
``SyncVectorEnv`` of single envs), for comparison; ``--compare-sampling`` measures the two
side by side on RLlib's own sampling path (``EnvRunner.sample``: env steps, the module's
batched forward pass, RLlib's episode bookkeeping).

``--env-runners N`` samples on N Ray workers, each with its own vector env; with 0 the driver
samples. Seeding: RLlib resets env runner w's env with ``seed + w`` (its seed per worker), and a
Gymnasium vector env seeds world i with ``seed + i``, so world 1 of runner 0 and world 0 of
runner 1 would play the same episodes. :class:`DistinctWorldSeeds` seeds world i of runner w
with ``(seed + w) * num_envs + i`` instead: every world of one run has its own seed.

Needs ``ray[rllib]``, which pins its own Gymnasium: give it its own venv
(``pip install "socnav[rllib]"``, docs/rllib.md).

The reward is the env's (``reward="paper"``) plus its potential-based progress term
(``progress_reward``, ``--progress-reward``, default 1): on the sparse reward alone PPO sees
no goal for a long time. The success rate is measured outside RLlib on the plain env (no
progress term; greedy actions of the trained module, seeded episodes).

Run::

    python examples/rllib_single_robot.py                    # 10 PPO iterations of 4000 steps
    python examples/rllib_single_robot.py --tiny             # one tiny iteration (smoke test)
    python examples/rllib_single_robot.py --compare-sampling # native vs sync sampling rate
    python examples/rllib_single_robot.py --env-runners 4    # sample on 4 Ray workers
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import ray
import torch
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
from ray.tune.registry import register_env

import socnav_envs  # noqa: F401  (registers the ids on the driver; RLlib's workers import it)

ENV_ID = "socnav_envs:CircleCrossing-v0"
ENV_KWARGS = {"num_humans": 5, "human_policy": "orca", "observation": "flat"}
#: The name the env creator is registered under with RLlib.
RLLIB_ENV = "socnav_circle_crossing"
#: --vectorize -> RLlib's gym_env_vectorize_mode (gymnasium.VectorizeMode values).
VECTORIZE = {"native": "vector_entry_point", "sync": "sync"}


class DistinctWorldSeeds(gym.vector.VectorWrapper):
    """``reset(seed=s)`` seeds world i with ``s * num_envs + i`` (the vector env's own
    ``reset(seed=s)`` uses ``s + i``); a list of seeds or None passes through unchanged."""

    def reset(self, *, seed=None, options=None):
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seed = [int(seed) * self.num_envs + i for i in range(self.num_envs)]
        return self.env.reset(seed=seed, options=options)


def env_creator(context: dict):
    """RLlib's env creator: with ``num_envs`` in ``context`` (``gym_env_vectorize_mode=
    "vector_entry_point"``) the native vector env of that many worlds, in
    :class:`DistinctWorldSeeds`; without (``"sync"``), one single env. The other entries of
    ``context`` (the config's ``env_config``) are the env's keywords."""
    kwargs = {k: v for k, v in context.items() if k != "num_envs"}
    if "num_envs" in context:
        return DistinctWorldSeeds(
            gym.make_vec(
                ENV_ID,
                num_envs=context["num_envs"],
                vectorization_mode="vector_entry_point",
                **kwargs,
            )
        )
    return gym.make(ENV_ID, **kwargs)


def make_config(args) -> PPOConfig:
    """The PPO config: ``args.num_envs`` worlds per env runner, vectorized as
    ``args.vectorize`` says, the env's progress term at ``args.progress_reward``."""
    register_env(RLLIB_ENV, env_creator)
    return (
        PPOConfig()
        .environment(RLLIB_ENV, env_config={**ENV_KWARGS, "progress_reward": args.progress_reward})
        .env_runners(
            num_env_runners=args.env_runners,
            num_envs_per_env_runner=args.num_envs,
            gym_env_vectorize_mode=VECTORIZE[args.vectorize],
        )
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[64, 64]))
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


def greedy_actions(module, obs: np.ndarray) -> np.ndarray:
    """The module's most likely action for each row of a batch of flat observations."""
    with torch.no_grad():
        out = module.forward_inference({"obs": torch.as_tensor(obs, dtype=torch.float32)})
    return out["action_dist_inputs"].argmax(-1).numpy()


def success_rate(module, episodes: int, seed: int) -> float:
    """Fraction of ``episodes`` seeded episodes (seeds seed..) of the plain env (no progress
    term) in which the module's greedy actions reach the goal."""
    env = gym.make(ENV_ID, **ENV_KWARGS)
    successes = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        done = False
        while not done:
            action = int(greedy_actions(module, obs[None])[0])
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        successes.append(bool(info["is_success"]))
    env.close()
    return float(np.mean(successes))


def sampling_rate(args, vectorize: str, steps: int, rounds: int) -> float:
    """Env steps per second of the sampling thread's CPU time (``time.thread_time``: other
    jobs on a shared machine and Ray's own threads do not count) of RLlib's local env runner
    sampling ``steps`` steps (module forward passes and episode bookkeeping included), best of
    ``rounds`` after one warm-up round."""
    algo = make_config(
        argparse.Namespace(**{**vars(args), "vectorize": vectorize, "env_runners": 0})
    ).build_algo()
    runner = algo.env_runner
    runner.sample(num_timesteps=steps, explore=True)  # warm-up
    best = 0.0
    for _ in range(rounds):
        t0 = time.thread_time()
        episodes = runner.sample(num_timesteps=steps, explore=True)
        seconds = time.thread_time() - t0
        best = max(best, sum(len(e) for e in episodes) / seconds)
    algo.stop()
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--batch", type=int, default=4000, help="env steps per iteration")
    parser.add_argument("--num-envs", type=int, default=16, help="worlds per env runner")
    parser.add_argument("--env-runners", type=int, default=0, help="Ray sampling workers")
    parser.add_argument("--vectorize", choices=sorted(VECTORIZE), default="native")
    parser.add_argument("--episodes", type=int, default=50, help="evaluation episodes")
    parser.add_argument(
        "--progress-reward", type=float, default=1.0, help="the env's shaping term (0: off)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tiny", action="store_true", help="one iteration of 256 steps")
    parser.add_argument(
        "--compare-sampling", action="store_true", help="time native vs sync sampling, no training"
    )
    args = parser.parse_args()
    for flag in ("iterations", "batch", "num_envs", "episodes"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag.replace('_', '-')}={getattr(args, flag)} must be >= 1")
    if args.env_runners < 0:
        parser.error(f"--env-runners={args.env_runners} must be >= 0")
    if args.tiny:
        args.iterations, args.batch, args.episodes, args.num_envs = 1, 256, 2, 4

    # The driver holds the Learner (and, with --env-runners 0, the EnvRunner): a 64x64 MLP
    # gains little from intra-op threads on a small machine.
    torch.set_num_threads(1)
    ray.init(num_cpus=max(2, args.env_runners + 1), include_dashboard=False, log_to_driver=False)
    try:
        if args.compare_sampling:
            steps = 2000 if not args.tiny else 200
            for name in ("native", "sync"):
                rate = sampling_rate(args, name, steps, rounds=3 if not args.tiny else 1)
                print(f"{name}: {rate:,.0f} env steps/s sampled, CPU time ({args.num_envs} worlds)")
            return
        algo = make_config(args).build_algo()
        module = algo.get_module()
        before = success_rate(module, args.episodes, seed=10_000)
        start = time.perf_counter()
        for i in range(args.iterations):
            result = algo.train()
            runners = result["env_runners"]
            print(
                f"iteration {i + 1}: episode return mean "
                f"{runners.get('episode_return_mean', float('nan')):.3f} (progress term "
                f"included), {runners['num_env_steps_sampled_lifetime']:.0f} env steps so far",
                flush=True,
            )
        seconds = time.perf_counter() - start
        after = success_rate(algo.get_module(), args.episodes, seed=10_000)
        print(f"training: {args.iterations} iterations in {seconds:.0f} s")
        print(f"success before: {before:.2f}   success after: {after:.2f}")
        algo.stop()
    finally:
        ray.shutdown()


if __name__ == "__main__":
    main()
