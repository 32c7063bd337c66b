"""Train SARL on CircleCrossing-v0 (5 ORCA humans, robot visible) and export pickle-free weights.

    python examples/train_sarl.py --out socnav_agents/pretrained/sarl

The defaults are the bundled weights' recipe (docs/records/sarl_training.md): CrowdNav's reward, the
``query_env`` lookahead and the imitation warm start alone (``--timesteps 0``); the paper's full
recipe is ``--reward paper --no-query-env --timesteps 300000``. The observation-only ``sarl-obs``
weights: ``--init-from socnav_agents/pretrained/sarl --no-query-env --human-policy social_force
--num-humans 5-10 --timesteps 40000`` (docs/records/sarl_obs.md has the run).
The observation-only ``sarl-mm`` (a crowd motion model in the lookahead, fitted offline on
ETH/UCY and updated online): ``--init-from socnav_agents/pretrained/sarl --no-query-env
--motion-model --timesteps 0`` (docs/records/sarl_obs.md).

Reads top to bottom: training envs (a SubprocVecEnv, the main process does the batched
lookahead and the gradient steps), the model, an evaluation callback that records success vs
wall time (the learning curve) and keeps the best weights, training, final evaluation, export.
"""

from __future__ import annotations

import argparse
import json
import shlex
import signal
import sys
import time
from pathlib import Path

import gymnasium as gym
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import socnav_envs  # noqa: F401  (registers the envs)
from socnav_agents.common.evaluation import evaluate_policy_metrics
from socnav_agents.sarl import SARL
from socnav_agents.sarl.pretrained import save_pretrained

EVAL_SEED = 1_000_000  # validation episodes; the 500 test episodes use seeds 0..499


class CurveCallback(BaseCallback):
    """Every ``eval_freq`` env steps: validation metrics -> logger ``eval/``, the curve, and a
    copy of the best weights (highest success − collision, then lowest time)."""

    def __init__(
        self, eval_env: gym.Env, eval_freq: int, n_episodes: int, t0: float, max_wall_s: float
    ) -> None:
        super().__init__()
        self.max_wall_s = max_wall_s
        self.stop = False
        signal.signal(signal.SIGTERM, self._request_stop)
        signal.signal(signal.SIGINT, self._request_stop)
        self.eval_env = eval_env
        self.eval_freq, self.n_episodes, self.t0 = eval_freq, n_episodes, t0
        self.curve: list[dict] = []
        self.best_key = None
        self.best_state = None
        self._next = 0

    def _evaluate(self) -> None:
        m = evaluate_policy_metrics(self.model, self.eval_env, self.n_episodes, seed=EVAL_SEED)
        m.update(
            wall_s=time.time() - self.t0,
            timesteps=self.num_timesteps,
            episodes=self.model._episode_num,
        )
        self.curve.append(m)
        for k in ("success", "collision", "timeout", "time_s"):
            self.logger.record(f"eval/{k}", m[k])
        self.logger.record("eval/success_rate", m["success"])
        key = (round(m["success"] - m["collision"], 3), -m["time_s"])
        if self.best_key is None or key > self.best_key:
            self.best_key = key
            net = self.model.policy.value_net
            self.best_state = {k: v.clone() for k, v in net.state_dict().items()}
        print(
            f"[eval] t={m['wall_s']:.0f}s steps={self.num_timesteps} eps={m['episodes']} "
            f"success={m['success']:.3f} collision={m['collision']:.3f} "
            f"time={m['time_s']:.2f} ratio={m['extra_distance_ratio']:.3f}",
            flush=True,
        )

    def _request_stop(self, *_) -> None:
        self.stop = True  # finish the step, evaluate, export

    def _on_step(self) -> bool:
        if not self.model.imitation_done and self.model.il_episodes > 0:
            return not self.stop  # demonstrations: nothing to validate yet
        if self.num_timesteps >= self._next:
            self._next = self.num_timesteps + self.eval_freq
            self._evaluate()
        return not self.stop and time.time() - self.t0 < self.max_wall_s

    def _on_training_end(self) -> None:
        self._evaluate()


def plot_curve(curve: list[dict], path: Path) -> None:
    """Validation success and collision (left) and the successes' time and extra-distance
    ratio (right) against wall time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [c["wall_s"] / 60 for c in curve]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 3.6))
    ax.plot(t, [c["success"] for c in curve], "o-", label="success")
    ax.plot(t, [c["collision"] for c in curve], "s-", label="collision")
    ax.set_xlabel("wall time (min, imitation included)")
    ax.set_ylabel("rate (validation episodes)")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    ax2.plot(t, [c["time_s"] for c in curve], "o-", color="tab:green", label="time (s)")
    ax2.set_xlabel("wall time (min, imitation included)")
    ax2.set_ylabel("time to goal (s, successes)", color="tab:green")
    ax2.grid(alpha=0.3)
    ax3 = ax2.twinx()
    ratio = [c["extra_distance_ratio"] for c in curve]
    ax3.plot(t, ratio, "^-", color="tab:purple", label="extra-distance ratio")
    ax3.set_ylabel("extra-distance ratio (successes)", color="tab:purple")
    fig.suptitle("SARL on CircleCrossing-v0, 5 ORCA humans (validation seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def parse_num_humans(text: str) -> int | tuple[int, int]:
    """``"5"`` -> 5, ``"5-10"`` -> (5, 10)."""
    low, _, high = text.partition("-")
    try:
        return (int(low), int(high)) if high else int(low)
    except ValueError:
        raise SystemExit(f"--num-humans {text!r}: expected N or LOW-HIGH (e.g. 5-10)") from None


def parse_human_policy(text: str) -> str | dict[str, float]:
    """``"orca"`` -> ``"orca"``, ``"orca:0.5,social_force:0.5"`` -> a mixture dict."""
    if ":" not in text:
        return text
    out = {}
    for part in text.split(","):
        name, _, frac = part.partition(":")
        try:
            out[name.strip()] = float(frac)
        except ValueError:
            raise SystemExit(f"--human-policy {text!r}: expected NAME:FRACTION,...") from None
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", default="socnav_agents/pretrained/sarl", help="output path stem")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--timesteps",
        type=int,
        default=0,
        help="RL (TD) env steps after the imitation warm start (default 0: the bundled weights "
        "are the warm start; within 20 min the TD phase trades directness for no safety gain, "
        "docs/records/sarl_training.md; paper: --reward paper --no-query-env --timesteps 300000)",
    )
    p.add_argument("--n-envs", type=int, default=4)
    p.add_argument("--vec-env", choices=["subproc", "dummy"], default="subproc")
    p.add_argument("--il-episodes", type=int, default=2000, help="ORCA demonstrations")
    p.add_argument(
        "--init-from",
        default=None,
        help="warm start: the value network of this SARL checkpoint stem (e.g. "
        "socnav_agents/pretrained/sarl) instead of the imitation phase, which is skipped; "
        "the lookahead takes this run's options",
    )
    p.add_argument("--il-epochs", type=int, default=50)
    p.add_argument(
        "--il-safety-space", type=float, default=0.0, help="ORCA demonstrator's extra radius (m)"
    )
    p.add_argument("--il-optimizer", choices=["sgd", "rmsprop", "adam"], default="sgd")
    p.add_argument("--il-learning-rate", type=float, default=0.01)
    p.add_argument("--exploration-episodes", type=int, default=1000)
    p.add_argument("--eps-start", type=float, default=0.5, help="ε at the first RL episode")
    p.add_argument("--eps-end", type=float, default=0.1, help="ε after --exploration-episodes")
    p.add_argument(
        "--reward",
        choices=["paper", "crowdnav"],
        default="crowdnav",
        help="the training env's reward (the lookahead uses the same one); the paper's makes "
        "detours optimal where humans give way (docs/records/sarl_training.md)",
    )
    p.add_argument("--gamma", type=float, default=0.9, help="discount per second at v_pref")
    p.add_argument(
        "--td-transitions",
        choices=["all", "greedy"],
        default="all",
        help="RL steps stored as TD transitions: all (reference) or only the greedy ones",
    )
    p.add_argument(
        "--query-env",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="the lookahead moves the humans at their policies' coming velocities "
        "(SocNavEnv.human_step_velocities; CrowdNav's query_env) instead of their current ones, "
        "in training and in the exported weights",
    )
    p.add_argument(
        "--human-policy",
        default="orca",
        help="the training crowd's model: a name (orca, social_force) or a mixture "
        "'orca:0.5,social_force:0.5' (each human drawn with these probabilities)",
    )
    p.add_argument(
        "--num-humans",
        default="5",
        help="humans per training episode: N, or LOW-HIGH (uniform per episode)",
    )
    p.add_argument(
        "--discomfort-dist",
        type=float,
        default=None,
        help="the training env's comfortable distance d_c (m); the lookahead's reward keeps it "
        "(default: the env's, 0.2)",
    )
    p.add_argument(
        "--eval-scenario",
        default=None,
        help="validate on this benchmark scenario's env (e.g. circle-sf-v0), its seeds from "
        f"{EVAL_SEED} (default: the training env)",
    )
    p.add_argument("--target-update-episodes", type=int, default=50)
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--learning-rate", type=float, default=1e-3)
    p.add_argument("--optimizer", default="rmsprop")
    p.add_argument("--train-freq", type=int, default=1)
    p.add_argument("--gradient-steps", type=int, default=1)
    p.add_argument("--max-wall-s", type=float, default=3300, help="stop RL after this")
    p.add_argument(
        "--inference",
        choices=["numpy", "torch"],
        default="numpy",
        help="the lookahead's forward pass while collecting experience (the shipped weights "
        "were trained with torch, the default then; the two differ by float32 rounding, "
        "which can flip near-tied argmaxes)",
    )
    p.add_argument(
        "--motion-model",
        action="store_true",
        help="the lookahead moves the humans at the velocities of a crowd motion model "
        "(socnav_agents.sarl.motion_model) fitted here on the shipped ETH/UCY recordings and "
        "updated online from each episode's observations; needs --no-query-env",
    )
    p.add_argument(
        "--motion-forgetting",
        type=float,
        default=None,
        help="the motion model's online forgetting factor in [0, 1) (default: the config's)",
    )
    p.add_argument(
        "--motion-margin",
        type=float,
        default=None,
        help="the lookahead's collision margin (m) while a social-force candidate predicts "
        "(default: the config's, 0)",
    )
    p.add_argument(
        "--motion-margin-min-robot-strength",
        type=float,
        default=None,
        help="apply --motion-margin only while the predicting candidate's robot repulsion is at "
        "least this (m/s^2; default: the config's, 0 = under every social-force candidate)",
    )
    p.add_argument(
        "--motion-orca-horizons",
        type=float,
        nargs="+",
        default=None,
        metavar="S",
        help="add ORCA candidates to the motion model, one per time horizon (s) and "
        "--motion-orca-preferred rule (default: none)",
    )
    p.add_argument(
        "--motion-orca-preferred",
        nargs="+",
        default=None,
        metavar="RULE",
        help="the ORCA candidates' preferred-velocity rules: observed, fastest (default: the "
        "config's, observed); needs --motion-orca-horizons",
    )
    p.add_argument(
        "--motion-frozen",
        action="store_true",
        help="freeze the motion model at its ETH/UCY fit (no online update)",
    )
    p.add_argument("--eval-freq", type=int, default=20_000)
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--test-episodes", type=int, default=500)
    p.add_argument("--curve", default="", help="write the validation curve (PNG) here")
    p.add_argument("--log", default=None, help="write the learning curve JSON here")
    args = p.parse_args(argv)

    torch.set_num_threads(1)
    t0 = time.time()
    policy_kwargs: dict = {"inference": args.inference}
    motion_summary = None
    motion_options = {
        k: v
        for k, v in (
            ("forgetting", args.motion_forgetting),
            ("margin_m", args.motion_margin),
            ("margin_min_robot_strength_mps2", args.motion_margin_min_robot_strength),
            ("orca_time_horizons_s", args.motion_orca_horizons),
            ("orca_preferred", args.motion_orca_preferred),
        )
        if v is not None
    }
    if args.motion_model or args.motion_frozen or motion_options:
        if not args.motion_model:
            raise SystemExit(
                "--motion-frozen / --motion-forgetting / --motion-margin(-min-robot-strength) / "
                "--motion-orca-horizons / --motion-orca-preferred need "
                "--motion-model"
            )
        if args.query_env:
            raise SystemExit(
                "--motion-model is the observation-only lookahead's crowd model: add "
                "--no-query-env (--query-env reads the env's own human policies)"
            )
        from socnav_agents.sarl.motion_model import MotionModelConfig, fit_prior

        try:
            base = MotionModelConfig(**motion_options)
        except ValueError as e:
            raise SystemExit(f"--motion-* option: {e}") from None
        motion_config, motion_summary = fit_prior(config=base)
        print(
            f"[motion model] ETH/UCY fit: {motion_summary['pairs']} one-step pairs, offline "
            f"choice {motion_config.candidates()[motion_summary['chosen']]} (None: constant "
            f"velocity), {time.time() - t0:.1f} s",
            flush=True,
        )
        policy_kwargs.update(
            motion_model=motion_config.to_dict(), motion_online=not args.motion_frozen
        )
    env_kwargs = {
        "num_humans": parse_num_humans(args.num_humans),
        "human_policy": parse_human_policy(args.human_policy),
        "robot_visible": True,
    }
    if args.reward != "paper":
        env_kwargs["reward"] = args.reward
    if args.discomfort_dist is not None:
        env_kwargs["discomfort_dist_m"] = args.discomfort_dist
    vec_cls = SubprocVecEnv if args.vec_env == "subproc" else DummyVecEnv
    venv = make_vec_env(
        "CircleCrossing-v0",
        n_envs=args.n_envs,
        seed=args.seed,
        env_kwargs=env_kwargs,
        vec_env_cls=vec_cls,
    )
    model = SARL(
        "SarlPolicy",
        venv,
        seed=args.seed,
        verbose=1,
        il_episodes=0 if args.init_from else args.il_episodes,
        il_epochs=args.il_epochs,
        il_optimizer=args.il_optimizer,
        il_safety_space_m=args.il_safety_space,
        il_learning_rate=args.il_learning_rate,
        exploration_episodes=args.exploration_episodes,
        exploration_initial_eps=args.eps_start,
        exploration_final_eps=args.eps_end,
        gamma=args.gamma,
        td_transitions=args.td_transitions,
        query_env=args.query_env,
        target_update_episodes=args.target_update_episodes,
        batch_size=args.batch_size,
        learning_rate=args.learning_rate,
        optimizer=args.optimizer,
        train_freq=args.train_freq,
        gradient_steps=args.gradient_steps,
        policy_kwargs=policy_kwargs,
    )
    if args.eval_scenario:
        from socnav_agents.benchmark.suite import SCENARIOS

        if args.eval_scenario not in SCENARIOS:
            raise SystemExit(
                f"--eval-scenario {args.eval_scenario!r} is not a benchmark scenario; "
                f"allowed: {', '.join(SCENARIOS)}"
            )
        eval_env = SCENARIOS[args.eval_scenario].make_env()
    else:
        eval_env = gym.make("CircleCrossing-v0", **env_kwargs)
    curve_cb = CurveCallback(eval_env, args.eval_freq, args.eval_episodes, t0, args.max_wall_s)
    if args.init_from:
        from socnav_agents.sarl.pretrained import load_sarl

        init = load_sarl(args.init_from).policy.value_net.state_dict()
        model.policy.value_net.load_state_dict(init)
        model.policy.target_net.load_state_dict(init)
        model.imitation_done = True
    model.learn(args.timesteps, callback=curve_cb, log_interval=200)
    train_s = time.time() - t0
    if curve_cb.best_state is None:  # stopped during the demonstrations: nothing validated
        curve_cb._evaluate()
    model.policy.value_net.load_state_dict(curve_cb.best_state)
    model.policy.target_net.load_state_dict(curve_cb.best_state)

    test = None
    if args.test_episodes > 0:  # 0: screening runs, which must not see the test seeds
        test_env = gym.make("CircleCrossing-v0", **env_kwargs)
        test = evaluate_policy_metrics(model, test_env, args.test_episodes, seed=0)
        print("[test]", json.dumps(test), flush=True)
    record = {
        "command": "python "
        + " ".join(shlex.quote(a) for a in [sys.argv[0], *(argv or sys.argv[1:])]),
        "seed": args.seed,
        "env": "CircleCrossing-v0",
        "env_kwargs": env_kwargs,
        "rl_timesteps": model.num_timesteps,
        "rl_episodes": model._episode_num,
        "train_wall_s": round(train_s, 1),
        "test_500": test,
        "torch": torch.__version__,
        "init_from": args.init_from,
        "eval_scenario": args.eval_scenario,
    }
    if motion_summary is not None:
        record["motion_model_fit"] = {
            k: motion_summary[k] for k in ("recordings", "window_steps", "pairs", "chosen")
        }
    out = save_pretrained(model, args.out, record)
    print(f"wrote {out}", flush=True)
    if args.log:
        Path(args.log).write_text(json.dumps({"curve": curve_cb.curve, "record": record}, indent=1))
    if args.curve:
        plot_curve(curve_cb.curve, Path(args.curve))
    venv.close()


if __name__ == "__main__":
    main()
