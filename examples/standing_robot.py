"""How often does the crowd walk into a robot that stands still? A baseline for every scenario.

    python examples/standing_robot.py                      # the social group, 50 episodes each
    python examples/standing_robot.py -s corridor-sf-v0 -n 250

A collision counts whoever moves into whom. In some scenes the humans themselves run into a
robot that does nothing (a narrow corridor leaves a social-force human no room to pass a robot
standing in the middle); a policy that stops there is hit as often. This script measures that
floor: the robot commands zero velocity for the whole episode, on the benchmark scenarios' own
env settings and seeds (the first ``-n`` of each), and prints the fraction of episodes in which
a human touched it.
"""

from __future__ import annotations

import argparse

import numpy as np

from socnav_agents.benchmark.suite import SCENARIO_GROUPS, get_scenarios


def standing_collisions(scenario, episodes: int) -> float:
    """Fraction of ``episodes`` seeded episodes in which a human touched a robot at rest."""
    env = scenario.make_env(action_type="continuous")
    hit = 0
    for seed in scenario.seeds(episodes):
        env.reset(seed=seed)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
            done = terminated or truncated
        hit += bool(info["metrics"]["collision"])
    env.close()
    return hit / episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "-s",
        "--scenarios",
        nargs="+",
        default=["social"],
        help=f"scenario or group names (groups: {', '.join(SCENARIO_GROUPS)})",
    )
    parser.add_argument("-n", "--episodes", type=int, default=50)
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    print("| scenario | episodes | a human walked into the standing robot |")
    print("|---|---:|---:|")
    for scenario in get_scenarios(args.scenarios):
        rate = standing_collisions(scenario, args.episodes)
        print(f"| {scenario.name} | {args.episodes} | {rate:.2f} |")


if __name__ == "__main__":
    main()
