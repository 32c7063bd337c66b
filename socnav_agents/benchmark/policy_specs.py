"""Policy specs: built-in names, Python entry points and saved SB3 models.

A policy spec is a string, optionally prefixed by a label (``LABEL=SPEC``):

* a built-in name (:data:`BUILTIN_POLICIES`): ``orca``, ``social-force``, ``goal-seeking``,
  ``sarl``, ``socsarl``, ``socsarl-ol`` (the trust-region combination, the default) and
  ``socsarl-paper``, ``socsarl-ol-paper`` (the spec's literal ``Q + λ·S``), ``sarl-obs`` and
  ``socsarl-ol-obs`` (the observation-only SARL and SOCSARL-OL over it), ``sarl-mm`` (the
  observation-only SARL with a crowd motion model learned online), ``ppo`` (the PPO
  baseline) — the baselines of :mod:`socnav_agents.baselines` and the bundled weights of
  :func:`socnav_agents.load_pretrained`, imported only when used (a loader registered with
  :func:`socnav_agents.register_pretrained` gets the scenario's env when its signature has an
  ``env`` parameter without a default, ``def loader(env, **kwargs)``; the bundled ones take it
  optionally and are called without);
* a Python entry point ``package.module:factory`` or ``path/to/file.py:factory``: the factory is
  called with ``env=`` (the scenario's env) if it takes an ``env`` argument, else with no
  arguments, and returns an object with ``predict(obs, deterministic=True) -> (action, state)``
  or a plain callable ``obs -> action``; a policy file's own folder is put first on
  ``sys.path`` when it is imported (in every worker), so it imports the modules beside it, as
  ``python path/to/file.py`` would;
* a saved Stable-Baselines3 model ``sb3:ALGO:path/to/model.zip`` (e.g. ``sb3:PPO:ppo.zip``).

A saved SB3 model gets the observation in its own layout (the ``Dict`` or the flat vector)
and with its own number of human slots, whatever the scenario's maximum crowd: a model trained
on an env's defaults (e.g. ``CircleCrossing-v0``, 5 humans) runs in the 5-10-human scenarios
(:func:`socnav_envs.observations.fit_crowd_slots`: real humans in order, zero padding; beyond
its slots only the nearest humans are kept). Another policy whose ``observation_space`` is a
``Box`` of the scenario's flat size gets the flat vector; every other policy gets the env's
``Dict`` observation.
A policy declares what it acts on with an ``information`` attribute: ``"observations"`` (the
default when it has none: a third-party policy is observation-only unless it says otherwise) or
``"privileged"`` (the simulator's human model or future states; the bundled SARL's ``query_env``
lookahead and SOCSARL(-OL) over it); the results record it per policy and the tables mark
privileged ones with :data:`PRIVILEGED_MARK`.
A policy with a ``reset()`` method has it called at every episode start (policies that adapt
online, e.g. SOCSARL-OL, start each episode afresh, so an episode is a pure function of the
policy spec, the scenario and the seed). Every action is checked against the env's action space.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces


class PolicyError(ValueError):
    """A policy spec that cannot be resolved, built or run."""


#: The bundled checkpoints (``socnav_agents.PRETRAINED`` names) that are built-in policies
#: under their own names, in the order they are listed.
PRETRAINED_POLICIES = (
    "sarl",
    "sarl-obs",
    "sarl-mm",
    "socsarl",
    "socsarl-ol",
    "socsarl-paper",
    "socsarl-ol-paper",
    "socsarl-ol-obs",
    "ppo",
)
#: Built-in policy names -> how to build them (see :func:`build_policy_object`).
BUILTIN_POLICIES: dict[str, tuple[str, str]] = {
    "orca": ("baseline", "ORCAPolicy"),
    "social-force": ("baseline", "SocialForceRobotPolicy"),
    "goal-seeking": ("baseline", "GoalSeekingPolicy"),
    **{name: ("pretrained", name) for name in PRETRAINED_POLICIES},
}
#: Names in tables and plots.
DISPLAY_NAMES = {
    "orca": "ORCA",
    "social-force": "social force",
    "goal-seeking": "goal-seeking",
    "sarl": "SARL",
    "sarl-obs": "SARL (observations)",
    "sarl-mm": "SARL (observations, motion model)",
    "socsarl": "SOCSARL",
    "socsarl-ol": "SOCSARL-OL",
    "socsarl-paper": "SOCSARL (literal rule)",
    "socsarl-ol-paper": "SOCSARL-OL (literal rule)",
    "socsarl-ol-obs": "SOCSARL-OL (observations)",
    "ppo": "PPO",
}
#: The policies of a bare ``socnav-bench``; the ones that cannot be built are skipped with a
#: warning (an explicit ``--policies`` fails instead).
DEFAULT_POLICIES = ("socsarl-ol", "sarl", "orca")
#: Added to the defaults when some of them are missing, so that there is still a comparison.
FALLBACK_POLICY = "goal-seeking"
#: The reference of the paired tests.
REFERENCE_POLICY = "socsarl-ol"
#: What a policy acts on, as it declares with an ``information`` attribute: ``"observations"``
#: (the env's observation, and the static map of its config), or ``"privileged"`` (the
#: simulator's human model or future states, e.g. SARL's ``query_env`` lookahead). A policy
#: without the attribute counts as observation-only.
INFORMATION = ("observations", "privileged")
#: The mark of a privileged policy in every table.
PRIVILEGED_MARK = "†"

_LABEL_RE = re.compile(r"^([A-Za-z0-9_.+-]+)=(.+)$")
_SB3_HINT = "expected sb3:ALGO:path/to/model.zip, e.g. sb3:PPO:ppo_flat.zip"


@dataclass(frozen=True)
class PolicySpec:
    """A parsed policy spec.

    Attributes:
        spec: the spec without its label (``"sarl"``, ``"pkg.mod:make"``, ``"sb3:PPO:/abs.zip"``);
            file paths are made absolute so that any worker can resolve them.
        label: the name in results (``LABEL=`` prefix, else the spec as given).
        kind: ``"builtin"``, ``"entry_point"`` or ``"sb3"``.
        information: what the built policy acts on (:data:`INFORMATION`); ``None`` until the
            policy was built once (:func:`socnav_agents.benchmark.bench.check_policy`).
        allow_pickle: an ``sb3:`` model is loaded with SB3's own loader, which unpickles (for
            files you trust; ``run_benchmark(allow_pickle=True)``, ``--allow-pickle``); it
            travels with the spec to the workers.
    """

    spec: str
    label: str
    kind: str
    information: str | None = None
    allow_pickle: bool = False

    @property
    def display(self) -> str:
        return DISPLAY_NAMES.get(self.label, self.label)


def parse_policy_spec(text: str) -> PolicySpec:
    """Parse ``[LABEL=]SPEC`` (see the module docstring).

    Raises:
        PolicyError: an empty spec, an unknown built-in name, a malformed entry point or SB3 spec,
            or a missing file.
    """
    text = str(text).strip()
    label = None
    m = _LABEL_RE.match(text)
    if m and not text.startswith("sb3:"):
        label, text = m.group(1), m.group(2)
    if not text:
        raise PolicyError("empty policy spec")
    if text.startswith("sb3:"):
        parts = text.split(":", 2)
        if len(parts) != 3 or not parts[1] or not parts[2]:
            raise PolicyError(f"bad SB3 policy spec {text!r}: {_SB3_HINT}")
        path = Path(parts[2]).expanduser()
        if not path.exists() and path.with_suffix(".zip").exists():
            path = path.with_suffix(".zip")
        if not path.is_file():
            raise PolicyError(f"SB3 model file not found: {parts[2]!r} (spec {text!r})")
        return PolicySpec(f"sb3:{parts[1]}:{path.resolve()}", label or text, "sb3")
    if ":" in text:
        target, _, attr = text.rpartition(":")
        if not target or not attr or not all(p.isidentifier() for p in attr.split(".")):
            raise PolicyError(
                f"bad entry point {text!r}: expected package.module:factory or "
                "path/to/file.py:factory"
            )
        if target.endswith(".py"):
            path = Path(target).expanduser()
            if not path.is_file():
                raise PolicyError(f"policy file not found: {target!r} (spec {text!r})")
            return PolicySpec(f"{path.resolve()}:{attr}", label or text, "entry_point")
        return PolicySpec(text, label or text, "entry_point")
    if text not in BUILTIN_POLICIES and text in _project_pretrained():
        return PolicySpec(text, label or text, "builtin")
    if text not in BUILTIN_POLICIES:
        names = [
            *BUILTIN_POLICIES,
            *(n for n in _project_pretrained() if n not in BUILTIN_POLICIES),
        ]
        raise PolicyError(
            f"unknown policy {text!r}; built-in policies: {', '.join(names)}; or an "
            "entry point package.module:factory / file.py:factory, or sb3:ALGO:model.zip"
        )
    return PolicySpec(text, label or text, "builtin")


def _project_pretrained() -> tuple[str, ...]:
    """Names of ``socnav_agents.PRETRAINED`` (models the project registers beyond the built-ins)."""
    try:
        return tuple(importlib.import_module("socnav_agents").PRETRAINED)
    except (ImportError, AttributeError):
        return ()


def _accepts(fn: Callable, name: str) -> bool:
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    return name in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


def _requires(fn: Callable, name: str) -> bool:
    """``fn``'s signature has a parameter ``name`` without a default (a pretrained loader that
    needs the env says so: ``def loader(env, **kwargs)``)."""
    try:
        param = inspect.signature(fn).parameters.get(name)
    except (TypeError, ValueError):
        return False
    named = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return param is not None and param.kind in named and param.default is param.empty


def _import_target(target: str):
    if target.endswith(".py"):
        digest = hashlib.sha1(target.encode()).hexdigest()[:8]
        mod_name = f"_socnav_bench_{Path(target).stem}_{digest}"
        if mod_name in sys.modules:
            return sys.modules[mod_name]
        spec = importlib.util.spec_from_file_location(mod_name, target)
        if spec is None or spec.loader is None:
            raise PolicyError(f"cannot import {target!r}")
        module = importlib.util.module_from_spec(spec)
        sys.modules[mod_name] = module
        folder = str(Path(target).parent)
        if folder not in sys.path:  # its own modules import, as in `python file.py`
            sys.path.insert(0, folder)
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[mod_name]
            raise
        return module
    return importlib.import_module(target)


def _build_builtin(name: str, env: Any) -> Any:
    source, key = BUILTIN_POLICIES.get(name, ("pretrained", name))
    if source == "baseline":
        try:
            baselines = importlib.import_module("socnav_agents.baselines")
            cls = getattr(baselines, key)
        except (ImportError, AttributeError) as e:
            raise PolicyError(
                f"policy {name!r} needs socnav_agents.baselines.{key}, not available: {e}"
            ) from e
        return cls(env=env)
    try:
        agents = importlib.import_module("socnav_agents")
        load_pretrained = agents.load_pretrained
    except (ImportError, AttributeError) as e:
        raise PolicyError(
            f"policy {name!r} needs socnav_agents.load_pretrained, not available: {e}"
        ) from e
    loader = getattr(agents, "PRETRAINED", {}).get(key)
    kwargs = {"env": env} if loader is not None and _requires(loader, "env") else {}
    try:
        return load_pretrained(key, **kwargs)
    except Exception as e:  # reported with the policy's name
        raise PolicyError(
            f"policy {name!r}: socnav_agents.load_pretrained({key!r}) failed: "
            f"{type(e).__name__}: {e}"
        ) from e


def _build_sb3(spec: str, allow_pickle: bool = False) -> Any:
    _, algo, path = spec.split(":", 2)
    cls = None
    for mod_name in ("stable_baselines3", "sb3_contrib"):
        try:
            cls = getattr(importlib.import_module(mod_name), algo, None)
        except ImportError:
            continue
        if cls is not None:
            break
    if cls is None or not hasattr(cls, "load"):
        raise PolicyError(
            f"unknown SB3 algorithm {algo!r} in {spec!r}: expected one of stable_baselines3's "
            "(A2C, DDPG, DQN, PPO, SAC, TD3) or sb3_contrib's classes"
        )
    # Pickle-free unless the spec allows it (socnav-bench --allow-pickle; common.sb3_loading).
    from socnav_agents.common.sb3_loading import load_sb3

    try:
        return load_sb3(cls, path, allow_pickle=allow_pickle, device="cpu")
    except Exception as e:  # reported with the spec
        raise PolicyError(f"cannot load SB3 model {spec!r}: {type(e).__name__}: {e}") from e


def build_policy_object(spec: PolicySpec, env: Any) -> Any:
    """The raw policy object of ``spec`` for ``env`` (a fresh instance)."""
    if spec.kind == "builtin":
        return _build_builtin(spec.spec, env)
    if spec.kind == "sb3":
        return _build_sb3(spec.spec, spec.allow_pickle)
    target, _, attr = spec.spec.rpartition(":")
    try:
        obj: Any = _import_target(target)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as e:
        raise PolicyError(f"cannot resolve entry point {spec.spec!r}: {e}") from e
    if hasattr(obj, "predict") and not inspect.isclass(obj):
        return obj
    if not callable(obj):
        raise PolicyError(f"entry point {spec.spec!r} is not callable (got {type(obj).__name__})")
    return obj(env=env) if _accepts(obj, "env") else obj()


def policy_information(obj: Any, label: str = "") -> str:
    """What ``obj`` acts on: its ``information`` attribute (:data:`INFORMATION`), by default
    ``"observations"``.

    Raises:
        PolicyError: a declared value that is not one of :data:`INFORMATION`.
    """
    value = getattr(obj, "information", "observations")
    if value not in INFORMATION:
        raise PolicyError(
            f"policy {label!r} declares information={value!r}; allowed: "
            f"{', '.join(map(repr, INFORMATION))} (or no attribute: observations)"
        )
    return value


def _space_hint(space: spaces.Space) -> str:
    if isinstance(space, spaces.Discrete):
        return f"an integer in [{space.start}, {space.start + space.n})"
    if isinstance(space, spaces.Box):
        return (
            f"a float array of shape {space.shape} within [{space.low.tolist()}, "
            f"{space.high.tolist()}]"
        )
    return f"an element of {space}"


class BenchPolicy:
    """A policy object adapted to one scenario's env: ``reset()`` and ``act(obs) -> action``.

    Args:
        spec: the parsed spec (for messages).
        obj: the object of :func:`build_policy_object`.
        env: the env the policy acts in.
        scenario: the scenario's name (for messages).
    """

    def __init__(self, spec: PolicySpec, obj: Any, env: Any, scenario: str = "") -> None:
        self.spec = spec
        self.obj = obj
        self.env = env
        self.scenario = scenario
        self.action_space = env.action_space
        #: What the policy acts on (:data:`INFORMATION`).
        self.information = policy_information(obj, spec.label)
        predict = getattr(obj, "predict", None)
        if callable(predict):
            extra = {"env": env} if _accepts(predict, "env") else {}
            self._fn = lambda obs: predict(obs, deterministic=True, **extra)[0]
        elif callable(obj):
            self._fn = obj
        else:
            raise PolicyError(
                f"policy {spec.label!r} built a {type(obj).__name__}, which has no "
                "predict(obs, deterministic=True) and is not callable"
            )
        reset = getattr(obj, "reset", None)
        self._reset = reset if callable(reset) and not isinstance(obj, type) else None
        from socnav_envs.observations import crowd_slots, flat_size

        self.flat = False
        #: Human slots the policy's observations are re-laid on (``None``: the env's own).
        self.slots: int | None = None
        own = getattr(obj, "observation_space", None)
        if not isinstance(env.observation_space, spaces.Dict):
            return  # an env that already gives the flat vector: the policy gets it as it is
        n = env.observation_space["mask"].shape[0]
        layout = crowd_slots(own) if own is not None else None
        if spec.kind == "sb3":
            if layout is None:
                raise PolicyError(
                    f"policy {spec.label!r} has the observation space {own}, which is neither "
                    f"the env's Dict nor its flat vector (9 + 6 x N): train it on a socnav env"
                )
            self.flat = layout[0] == "flat"
            self.slots = layout[1] if layout[1] != n else None
        elif isinstance(own, spaces.Box) and own.shape == (flat_size(n),):
            self.flat = True
        # else: a size-agnostic policy (SARL trained on flat vectors) gets the Dict

    def reset(self) -> None:
        """Start a new episode (calls the policy's own ``reset()`` if it has one)."""
        if self._reset is not None:
            self._reset()

    def act(self, obs: Any) -> Any:
        """The policy's action for ``obs``, checked against the env's action space."""
        if self.slots is not None:
            from socnav_envs.observations import fit_crowd_slots

            obs = fit_crowd_slots(obs, self.slots)
        if self.flat:
            from socnav_envs.observations import flatten

            obs = flatten(obs)
        return self.check_action(self._fn(obs))

    def check_action(self, action: Any) -> Any:
        """``action`` as the env wants it, or a :class:`PolicyError` naming the expected space."""
        space = self.action_space
        a = np.asarray(action)
        ok = False
        if isinstance(space, spaces.Discrete):
            if a.size == 1 and np.issubdtype(a.dtype, np.integer):
                value = int(a.reshape(()))
                ok = space.start <= value < space.start + space.n
                if ok:
                    return value
        elif isinstance(space, spaces.Box):
            if a.shape == space.shape and np.issubdtype(a.dtype, np.number):
                a = a.astype(space.dtype)
                ok = bool(np.all(np.isfinite(a))) and space.contains(a)
                if ok:
                    return a
        elif space.contains(action):
            return action
        raise PolicyError(
            f"policy {self.spec.label!r} returned the action {action!r} "
            f"({type(action).__name__}, dtype {a.dtype}, shape {a.shape}) in scenario "
            f"{self.scenario!r}, which does not fit the env's action space {space}: expected "
            f"{_space_hint(space)}"
        )


def build_policy(spec: PolicySpec, env: Any, scenario: str = "") -> BenchPolicy:
    """A fresh :class:`BenchPolicy` of ``spec`` acting in ``env``."""
    return BenchPolicy(spec, build_policy_object(spec, env), env, scenario)
