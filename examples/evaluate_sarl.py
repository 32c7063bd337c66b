"""Evaluate SARL (bundled weights or a saved model) and the baselines on seeded test episodes.

    python examples/evaluate_sarl.py                       # bundled weights, 500 episodes
    python examples/evaluate_sarl.py --model sarl.zip --episodes 100 --baselines

Scenarios: CircleCrossing-v0 with 5 ORCA humans (the training scenario), CircleCrossing-v0
with 5-10 social-force humans, SquareCrossing-v0 with 5 ORCA humans; robot visible. Episode k
is reset with seed k.
"""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import torch

import socnav_envs  # noqa: F401
from socnav_agents import load_pretrained
from socnav_agents.baselines import BASELINES
from socnav_agents.common.evaluation import evaluate_policy_metrics
from socnav_agents.sarl import SARL

SCENARIOS = {
    "circle-orca-5": ("CircleCrossing-v0", {"num_humans": 5, "human_policy": "orca"}),
    "circle-sf-5-10": (
        "CircleCrossing-v0",
        {"num_humans": (5, 10), "human_policy": "social_force"},
    ),
    "square-orca-5": ("SquareCrossing-v0", {"num_humans": 5, "human_policy": "orca"}),
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--model", default=None, help="SB3 zip (default: the bundled weights)")
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenarios", nargs="*", default=list(SCENARIOS), choices=list(SCENARIOS))
    p.add_argument("--baselines", action="store_true", help="also evaluate ORCA and goal seeking")
    p.add_argument("--json", default=None, help="append one JSON line per result to this file")
    args = p.parse_args()
    torch.set_num_threads(1)
    print("| scenario | policy | success | collision | timeout | time (s) | extra-distance ratio |")
    print("|---|---|---|---|---|---|---|")
    for name in args.scenarios:
        env_id, kwargs = SCENARIOS[name]
        env = gym.make(env_id, **kwargs)
        model = SARL.load(args.model, env=env) if args.model else load_pretrained("sarl", env=env)
        policies = {"SARL": model}
        if args.baselines:
            policies.update({k: cls(env) for k, cls in BASELINES.items()})
        for pname, policy in policies.items():
            m = evaluate_policy_metrics(policy, env, args.episodes, seed=args.seed)
            print(
                f"| {name} | {pname} | {m['success']:.3f} | {m['collision']:.3f} | "
                f"{m['timeout']:.3f} | {m['time_s']:.2f} | {m['extra_distance_ratio']:.3f} |",
                flush=True,
            )
            if args.json:
                with open(args.json, "a") as f:
                    f.write(json.dumps({"scenario": name, "policy": pname, **m}) + "\n")


if __name__ == "__main__":
    main()
