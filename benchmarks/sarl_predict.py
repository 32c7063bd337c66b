"""SARL ``predict`` latency: the batched lookahead vs. a naive per-candidate loop.

    python benchmarks/sarl_predict.py [--repeats 300] [--out docs/benchmarks/sarl_predict.md]

Both run in this process on the same observations (CircleCrossing-v0, 5 and 10 ORCA humans,
bundled weights, one torch thread). The naive loop is the reference implementation's way: for
each of the 80 candidates, propagate, compute the reward and the joint state, and run one
value-network forward pass. Prints a Markdown table and writes it to ``--out``.

A second table splits the default ``predict`` into the value network's forward pass and, within
it, the matrix products alone (the same products on arrays of the same shapes): the floor of any
float32 implementation on this BLAS, with the multiply-adds they do and the rate achieved.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from _table import markdown_table, write_report

import socnav_envs  # noqa: F401,E402
from socnav_agents import load_pretrained
from socnav_agents.common.blas import one_blas_thread
from socnav_envs.core.metrics import min_distance_over_step
from socnav_envs.observations import joint_state
from socnav_envs.rewards import StepEvents, step_reward


class Coming:
    """The env as the ``query_env`` lookahead sees it: the humans' velocities for the coming step
    of one recorded state (what ``SocNavEnv.human_step_velocities`` returned there; the env
    computes them once per state for its own step, so they are not the policy's cost)."""

    def __init__(self, velocities: np.ndarray) -> None:
        self.velocities = velocities
        self.unwrapped = self

    def human_step_velocities(self) -> np.ndarray:
        return self.velocities


def naive_predict(policy, obs, env: Coming) -> int:
    """One candidate at a time, one forward pass each (same maths as the batched lookahead)."""
    robot = np.asarray(obs["robot"], np.float64)
    humans = np.asarray(obs["humans"], np.float64)
    if policy.query_env:  # the humans move at their coming velocities
        humans[:, 2:4] = env.velocities.astype(np.float32)
    mask = np.asarray(obs["mask"]).astype(bool)
    dt = policy.time_step_s
    vel, heading = policy.kinematics.all_discrete_velocities(float(robot[8]))
    discount = policy.gamma ** (dt * robot[7])
    best, best_q = 0, -np.inf
    for a in range(policy.num_actions):
        v = vel[a]
        nxt_pos = robot[0:2] + v * dt
        d = min_distance_over_step(robot[0:2], v, humans[:, 0:2], humans[:, 2:4], dt)
        edge = np.where(mask, d - robot[4] - humans[:, 4], np.inf)
        d_min = float(edge.min()) if edge.size else float("inf")
        reached = bool(np.linalg.norm(nxt_pos - robot[5:7]) < robot[4])
        events = StepEvents(d_min < 0, reached, d_min, 1.0, policy.discomfort_dist_m, dt)
        r = step_reward(policy.reward, events)[0]
        nxt_robot = robot.copy()
        nxt_robot[0:2], nxt_robot[2:4], nxt_robot[8] = nxt_pos, v, heading[a]
        nxt_humans = humans.copy()
        nxt_humans[:, 0:2] += humans[:, 2:4] * dt
        s, m = joint_state({"robot": nxt_robot, "humans": nxt_humans, "mask": mask})
        with torch.no_grad():
            value = float(policy.value_net(torch.from_numpy(s)[None], torch.from_numpy(m)[None]))
        q = r + (0.0 if (d_min < 0 or reached) else discount * value)
        if q > best_q:
            best, best_q = a, q
    return best


def matmul_shapes(net, b: int, n: int) -> list[tuple[int, int, int]]:
    """(rows, inner, cols) of the products of ``ValueNetwork.numpy_forward`` on B states x N
    human slots: MLP1, MLP2's hidden layers, ATT's e_i half and ATT's other layers per human;
    ATT's e_m half, MLP2's last layer (on the pooled sum) and MLP3 per state."""
    layers = net._numpy_layers()
    d = layers["mlp1"][-1][0].shape[1]
    att_first = layers["attention"][0][0][:d]
    per_human = [*layers["mlp1"], *layers["mlp2"][:-1], (att_first, None)]
    per_human += layers["attention"][1:]
    per_state = [(att_first, None), layers["mlp2"][-1], *layers["mlp3"]]
    return [(b * n, *w.shape) for w, _ in per_human] + [(b, *w.shape) for w, _ in per_state]


def matmul_floor_ms(shapes, repeats: int) -> float:
    """Median time (ms) of the products alone, on random float32 arrays of those shapes."""
    rng = np.random.default_rng(0)
    pairs = [
        (rng.standard_normal((m, k), np.float32), rng.standard_normal((k, c), np.float32))
        for m, k, c in shapes
    ]

    def products(_):
        for a, w in pairs:
            a @ w

    with one_blas_thread():
        return median_ms(products, [None], repeats)


def forward_ms(policy, observations, repeats: int) -> float:  # (obs, Coming) pairs
    """Median time (ms) of the value network's NumPy forward pass alone, on the joint states
    that ``predict`` passes it for ``observations``."""
    net = policy.value_net
    captured = []
    original = net.numpy_forward

    def capture(states, mask):
        captured.append((states, mask))
        return original(states, mask)

    net.numpy_forward = capture
    try:
        for o, env in observations:
            policy.lookahead(o, env)
    finally:
        del net.numpy_forward

    def forward(k):
        with one_blas_thread():
            original(*captured[k])

    return median_ms(forward, list(range(len(captured))), repeats)


def median_ms(fn, observations, repeats: int, blocks: int = 3) -> float:
    """Median latency (ms) of ``fn`` over ``repeats`` calls; the least disturbed of ``blocks``."""
    medians = []
    for _ in range(blocks):
        times = []
        for k in range(repeats):
            obs = observations[k % len(observations)]
            t = time.perf_counter()
            fn(obs)
            times.append(time.perf_counter() - t)
        medians.append(np.median(times))
    return float(min(medians) * 1e3)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--repeats", type=int, default=300)
    p.add_argument("--naive-repeats", type=int, default=100)
    p.add_argument("--out", default="docs/benchmarks/sarl_predict.md")
    args = p.parse_args()
    torch.set_num_threads(1)
    model = load_pretrained("sarl")
    policy = model.policy
    rows, split = [], []
    for n in (5, 10):
        env = gym.make("CircleCrossing-v0", num_humans=n)
        obs, _ = env.reset(seed=0)
        observations = []  # (observation, its Coming)
        for _ in range(30):
            observations.append((obs, Coming(env.unwrapped.human_step_velocities())))
            obs, _, term, trunc, _ = env.step(int(model.predict(obs, env=env)[0]))
            if term or trunc:
                obs, _ = env.reset()

        def predict(pair):
            return model.predict(pair[0], env=pair[1])[0]

        agree = np.mean([naive_predict(policy, *pair) == predict(pair) for pair in observations])
        for pair in observations[:5]:  # warm-up
            predict(pair)
        policy.inference = "numpy"  # the default
        batched = median_ms(predict, observations, args.repeats)
        policy.inference = "torch"
        batched_torch = median_ms(predict, observations, args.repeats)
        policy.inference = "numpy"
        naive = median_ms(
            lambda pair: naive_predict(policy, *pair), observations, args.naive_repeats
        )
        rows.append((n, batched, batched_torch, naive, naive / batched, agree))
        forward = forward_ms(policy, observations, args.repeats)
        shapes = matmul_shapes(policy.value_net, policy.num_actions, n)
        floor = matmul_floor_ms(shapes, args.repeats)
        macs = sum(m * k * c for m, k, c in shapes)
        split.append(
            (
                n,
                f"{batched:.3f}",
                f"{forward:.3f}",
                f"{floor:.3f}",
                f"{macs / 1e6:.1f}",
                f"{2 * macs / floor / 1e6:.0f}",
                f"{floor / batched:.0%}",
            )
        )
    lines = [
        "| humans | batched predict, default numpy inference (ms, median) "
        "| batched, torch inference (ms) | naive 80-pass loop (ms, median) "
        "| speed-up (naive / batched default) | same action |",
        "|---|---|---|---|---|---|",
    ]
    for n, b, bt, nv, ratio, agree in rows:
        lines.append(f"| {n} | {b:.3f} | {bt:.3f} | {nv:.2f} | {ratio:.1f}x | {agree:.0%} |")
    table = "\n".join(lines)
    header = (
        "# SARL predict latency\n\n"
        "Generated by `python benchmarks/sarl_predict.py` (bundled `sarl` weights, "
        "CircleCrossing-v0 ORCA humans, one torch thread; the default NumPy inference, the torch "
        "inference and the naive loop in the same process on the same 30 observations; targets: "
        "median <= 1 ms at 5 humans, <= 2 ms at 10, >= 20x the naive loop). Each figure is the "
        "median of `--repeats` calls, the least disturbed of 3 such blocks (machines are "
        "shared).\n\n"
        f"Machine: {platform.processor() or platform.machine()}, {platform.python_version()}, "
        f"torch {torch.__version__}, numpy {np.__version__}, load average "
        f"{', '.join(f'{x:.2f}' for x in os.getloadavg())} at the end of the run.\n\n"
    )
    split_table = markdown_table(
        (
            "humans",
            "predict (ms)",
            "value-net forward (ms)",
            "its matrix products alone (ms)",
            "multiply-adds (M)",
            "GFLOP/s of the products",
            "products / predict",
        ),
        split,
    )
    split_text = (
        "Where the default `predict` goes (same run; the forward pass timed on the inputs the "
        "lookahead gave it, the products on random float32 arrays of the same shapes, one BLAS "
        "thread). The products are the floor of any float32 implementation on this BLAS:\n\n"
    )
    print(table + "\n\n" + split_table)
    write_report(Path(args.out), header + table + "\n\n" + split_text + split_table + "\n")


if __name__ == "__main__":
    main()
