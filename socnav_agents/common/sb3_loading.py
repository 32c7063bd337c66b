"""Load Stable-Baselines3 zips without executing pickled objects.

An SB3 zip holds ``data`` (JSON; every value JSON cannot hold — the policy class, the spaces,
the schedules, runtime buffers — is a base64 cloudpickle, which runs arbitrary code when loaded)
and ``.pth`` files (torch pickles of the weights). :func:`pickle_free_objects` reads the JSON
itself and builds a replacement for every pickled entry, which SB3's own ``load`` then uses
through ``custom_objects`` instead of unpickling; every ``.pth`` is first read with
``torch.load(..., weights_only=True)``, which refuses anything but tensors and containers.

Replacements, from what the JSON records beside each pickle:

===========================================  =====================================================
entry                                        replaced by
===========================================  =====================================================
``policy_class``                             the algorithm's own policy of that module and name
                                             (``policy_aliases``: ``MlpPolicy``, ...)
``observation_space``, ``action_space``      rebuilt from the recorded shape, dtype and bounds
                                             (``Box``, ``Discrete``, ``MultiBinary``,
                                             ``MultiDiscrete``; a ``Dict`` of them from its repr);
                                             the given env's space where the record is not enough
``lr_schedule``, ``clip_range``, ...         a constant: the recorded ``ConstantSchedule`` value,
                                             or a ``LinearSchedule`` at the saved progress
``policy_kwargs``                            the recorded dict; classes (activation, optimizer,
                                             features extractor) only from torch.nn, torch.optim
                                             and SB3's torch layers
``rollout_buffer_class``, ...                SB3's buffer of that name
``_last_obs``, ``ep_info_buffer``, ...       ``None`` (runtime state, rebuilt by ``learn``)
===========================================  =====================================================

Anything else raises :class:`PickledObjectError` naming the entry: pass it in
``custom_objects``, or (for a file you trust) ``allow_pickle=True``, which hands over to SB3's
own loader with a warning.
"""

from __future__ import annotations

import ast
import importlib
import io
import json
import os
import re
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

PICKLE_WARNING = (
    "{path}: loading with Stable-Baselines3's own loader (allow_pickle=True), which unpickles "
    "the objects stored in the zip and so runs any code they carry; use it only for files "
    "you trust"
)
#: Modules whose classes a pickle-free ``policy_kwargs`` may name.
ALLOWED_CLASS_MODULES = (
    "torch.nn.modules.activation",
    "torch.optim.",
    "stable_baselines3.common.torch_layers",
    "stable_baselines3.common.sb2_compat.rmsprop_tf_like",
)
#: Runtime state that ``learn`` rebuilds: replaced by ``None``.
RUNTIME_STATE = (
    "_last_obs",
    "_last_original_obs",
    "_last_episode_starts",
    "ep_info_buffer",
    "ep_success_buffer",
    "action_noise",
)
_SCHEDULE_RE = re.compile(r"(\w+)\(([^()]*)\)")
_CLASS_RE = re.compile(r"^<class '([\w.]+)'>$")
_INIT_RE = re.compile(r"^<function ([\w.]+)\.__init__ at 0x[0-9a-f]+>$")


class PickledObjectError(ValueError):
    """An SB3 zip holds an object that only unpickling could rebuild (or is not an SB3 zip)."""


def warn_pickle(path: str | os.PathLike) -> None:
    warnings.warn(PICKLE_WARNING.format(path=path), UserWarning, stacklevel=3)


def load_sb3(
    algo: type,
    path: str | os.PathLike,
    *,
    env: Any = None,
    allow_pickle: bool = False,
    custom_objects: dict[str, Any] | None = None,
    **kwargs: Any,
) -> Any:
    """``algo.load(path, env=env, **kwargs)`` without unpickling (see the module docstring).

    Args:
        algo: an SB3 algorithm class (``PPO``, ``DQN``, ...).
        path: the ``.zip``.
        env: optional env (also the source of spaces the zip's record cannot rebuild).
        allow_pickle: use SB3's own loader (unpickles; warns).
        custom_objects: replacements of your own, used as given.
        **kwargs: passed to ``algo.load`` (``device``, ...).

    Raises:
        PickledObjectError: an entry that cannot be rebuilt without unpickling, a ``.pth`` with
            more than tensors, or a file that is not an SB3 zip.
    """
    if allow_pickle:
        warn_pickle(path)
        objects = custom_objects
    else:
        objects = pickle_free_objects(algo, path, env=env, custom_objects=custom_objects)
    return algo.load(path, env=env, custom_objects=objects, **kwargs)


def pickle_free_objects(
    algo: type,
    path: str | os.PathLike,
    env: Any = None,
    custom_objects: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """``custom_objects`` for SB3's ``load`` that replace every pickled entry of the zip.

    Also reads every ``.pth`` of the zip with ``torch.load(weights_only=True)`` first, so that
    SB3's own reading of them can only see tensors.
    """
    path = Path(path)
    given = dict(custom_objects or {})
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
            if "data" not in names:
                raise PickledObjectError(f"{path}: no 'data' entry, not a Stable-Baselines3 zip")
            text = archive.read("data").decode("utf-8")
            for name in names:
                if name.endswith(".pth"):
                    _check_weights_only(path, name, archive.read(name))
    except (zipfile.BadZipFile, OSError, UnicodeDecodeError) as e:
        raise PickledObjectError(f"{path}: not a readable Stable-Baselines3 zip: {e}") from e
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise PickledObjectError(f"{path}: its 'data' entry is not valid JSON: {e}") from e
    if not isinstance(data, dict):
        raise PickledObjectError(f"{path}: its 'data' entry is not a JSON object")
    objects: dict[str, Any] = {}
    for key, item in data.items():
        if key in given or not (isinstance(item, dict) and ":serialized:" in item):
            continue
        record = {k: v for k, v in item.items() if k != ":serialized:"}
        try:
            objects[key] = _replacement(key, record, data, algo, env)
        except (ValueError, TypeError, SyntaxError) as e:
            raise PickledObjectError(
                f"{path}: entry {key!r} ({record.get(':type:')}) is pickled and cannot be rebuilt "
                f"without unpickling: {e}. Pass custom_objects={{{key!r}: ...}}, or "
                "allow_pickle=True (socnav-bench --allow-pickle) for a file you trust"
            ) from e
    return {**objects, **given}


def _check_weights_only(path: Path, name: str, payload: bytes) -> None:
    try:
        torch.load(io.BytesIO(payload), map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises several types; all mean "refused"
        raise PickledObjectError(
            f"{path}: {name} holds more than tensors (torch's weights-only loader refused it: "
            f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); "
            "use allow_pickle=True only for a file you trust"
        ) from e


def _replacement(key: str, record: dict, data: dict, algo: type, env: Any) -> Any:
    if key in RUNTIME_STATE:
        return None
    if key == "policy_class":
        return _policy_class(record, algo)
    if key in ("observation_space", "action_space"):
        return _space_or_env(key, record, env)
    if key == "policy_kwargs":
        return _policy_kwargs(record)
    if key.endswith("_buffer_class"):
        return _buffer_class(record)
    kind = str(record.get(":type:", ""))
    if "Schedule" in kind or "function" in kind or key.endswith(("_schedule", "learning_rate")):
        return _constant_schedule(record, data)
    raise ValueError("no pickle-free replacement is known for it")


def _policy_class(record: dict, algo: type) -> type:
    module = record.get("__module__")
    match = _INIT_RE.match(str(record.get("__init__", "")))
    for candidate in dict.fromkeys(getattr(algo, "policy_aliases", {}).values()):
        if candidate.__module__ != module:
            continue
        if match is not None and "__init__" in vars(candidate):
            if match.group(1) == candidate.__qualname__:
                return candidate
        elif match is None and "__init__" not in vars(candidate):
            if candidate.__doc__ == record.get("__doc__"):
                return candidate
    names = sorted(getattr(algo, "policy_aliases", {}))
    raise ValueError(
        f"the policy class ({module}, {match.group(1) if match else 'unnamed'}) is not one of "
        f"{algo.__name__}'s own policies {names}"
    )


def _literal(value: Any) -> Any:
    """A recorded value: JSON as is, or a Python literal that was stored as its ``str``."""
    if isinstance(value, str):
        return ast.literal_eval(value)
    return value


def _numbers(text: Any, shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    """A numpy array from its ``str`` (as SB3 records it), exactly or not at all."""
    if not isinstance(text, str):
        return np.asarray(text, dtype=dtype).reshape(shape)
    tokens = text.replace("[", " ").replace("]", " ").split()
    if "..." in tokens:
        raise ValueError("the recorded bounds are elided ('...')")
    values = np.array([float(t) for t in tokens], dtype=np.float64)
    # numpy prints floats with the shortest repr that reads back to the same value of their
    # dtype, so the cast is exact; integers must read back as themselves.
    out = values.astype(dtype)
    if dtype.kind != "f" and not np.array_equal(out.astype(np.float64), values):
        raise ValueError(f"the recorded values do not fit {dtype}")
    if out.size != int(np.prod(shape)):
        raise ValueError(f"the record has {out.size} values for shape {shape}")
    return out.reshape(shape)


def _space(record: dict) -> spaces.Space:
    kind = str(record.get(":type:", ""))
    if kind.endswith(".Box'>"):
        dtype = np.dtype(record["dtype"])
        shape = tuple(_literal(record["_shape"]))
        low = _numbers(record["low"], shape, dtype)
        high = _numbers(record["high"], shape, dtype)
        return spaces.Box(low, high, shape, dtype)
    if kind.endswith(".Discrete'>"):
        return spaces.Discrete(int(_literal(record["n"])), start=int(_literal(record["start"])))
    if kind.endswith(".MultiBinary'>"):
        return spaces.MultiBinary(_literal(record["n"]))
    if kind.endswith(".MultiDiscrete'>"):
        dtype = np.dtype(record["dtype"])
        shape = tuple(_literal(record["_shape"]))
        nvec = _numbers(record["nvec"], shape, dtype)
        start = _numbers(record["start"], shape, dtype)
        return spaces.MultiDiscrete(nvec, dtype=dtype, start=start)
    if kind.endswith(".Dict'>"):
        return _dict_space_from_repr(str(record["spaces"]))
    raise ValueError(f"spaces of type {kind} are not rebuilt from the record")


def _space_or_env(key: str, record: dict, env: Any) -> spaces.Space:
    try:
        return _space(record)
    except (ValueError, TypeError, KeyError, SyntaxError) as e:
        own = getattr(env, key, None) if env is not None else None
        kind = str(record.get(":type:", ""))
        if own is not None and kind.endswith(f".{type(own).__name__}'>"):
            shape = record.get("_shape")
            if shape in (None, "None") or tuple(_literal(shape)) == own.shape:
                return own
        raise ValueError(f"{e} (and no env with a matching {key} was given)") from e


#: Space constructors the repr of a ``Dict`` space may call (nothing else is evaluated).
_REPR_CALLS: dict[str, Callable[..., spaces.Space]] = {
    "Box": lambda low, high, shape, dtype: spaces.Box(low, high, tuple(shape), dtype),
    "Discrete": lambda n, start=0: spaces.Discrete(n, start=start),
    "MultiBinary": lambda n: spaces.MultiBinary(n),
}
_REPR_NAMES = {"inf": np.inf, "nan": np.nan}


def _dict_space_from_repr(text: str) -> spaces.Dict:
    """A ``Dict`` space from the ``str`` of its ``spaces`` mapping, through a tiny evaluator
    that knows literals, ``inf``, dtype names and the calls of :data:`_REPR_CALLS` only (so a
    ``Box`` with per-element bounds, whose repr prints numpy arrays, is refused, not misread)."""
    tree = ast.parse(text, mode="eval").body
    if not isinstance(tree, ast.Dict):
        raise ValueError("the recorded Dict space is not a mapping")

    def value(node: ast.AST) -> Any:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, str)):
            return node.value
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return -value(node.operand)
        if isinstance(node, ast.Tuple):
            return tuple(value(e) for e in node.elts)
        if isinstance(node, ast.Name):
            if node.id in _REPR_NAMES:
                return _REPR_NAMES[node.id]
            return np.dtype(node.id)  # float32, int64, ...: a TypeError for anything else
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id in _REPR_CALLS
        ):
            args = [value(a) for a in node.args]
            kwargs = {k.arg: value(k.value) for k in node.keywords}
            return _REPR_CALLS[node.func.id](*args, **kwargs)
        raise ValueError(f"cannot rebuild {ast.unparse(node)!r} from the record")

    entries = {}
    for k, v in zip(tree.keys, tree.values):
        name = value(k)
        if not isinstance(name, str):
            raise ValueError("Dict space keys must be strings")
        entries[name] = value(v)
    return spaces.Dict(entries)


def _allowed_class(dotted: str) -> type:
    module, _, name = dotted.rpartition(".")
    allowed = any(
        module == m or (m.endswith(".") and module.startswith(m)) for m in (ALLOWED_CLASS_MODULES)
    )
    if not allowed:
        raise ValueError(f"class {dotted} is not from {', '.join(ALLOWED_CLASS_MODULES)}")
    obj = getattr(importlib.import_module(module), name, None)
    if not isinstance(obj, type):
        raise ValueError(f"{dotted} is not a class")
    return obj


def _policy_kwargs(record: dict) -> dict[str, Any]:
    out = {}
    for name, item in record.items():
        if name == ":type:":
            continue
        if isinstance(item, str):
            match = _CLASS_RE.match(item)
            if match is not None:
                item = _allowed_class(match.group(1))
            elif "<" in item and ">" in item:
                raise ValueError(f"policy_kwargs[{name!r}] was recorded only as {item!r}")
        out[name] = item
    return out


def _buffer_class(record: dict) -> type:
    from stable_baselines3.common import buffers

    match = _INIT_RE.match(str(record.get("__init__", "")))
    name = match.group(1) if match else None
    cls = getattr(buffers, name, None) if name else None
    if record.get("__module__") != buffers.__name__ or not isinstance(cls, type):
        raise ValueError(f"{record.get('__module__')}.{name} is not one of SB3's buffers")
    return cls


def _schedule_value(text: str, progress_remaining: float) -> float:
    match = _SCHEDULE_RE.search(text)
    if match is None:
        raise ValueError(f"schedule {text!r} has no recorded value")
    kind, args = match.group(1), match.group(2)
    values = {}
    for part in args.split(","):
        name, _, number = part.partition("=")
        values[name.strip()] = float(number)
    if kind == "ConstantSchedule":
        return values["val"]
    if kind == "LinearSchedule":
        done = 1.0 - progress_remaining
        start, end, fraction = values["start"], values["end"], values["end_fraction"]
        return end if done > fraction else start + done * (end - start) / fraction
    raise ValueError(f"schedule {text!r} is not a ConstantSchedule or LinearSchedule")


def _constant_schedule(record: dict, data: dict) -> float:
    progress = float(data.get("_current_progress_remaining", 1.0))
    kind = str(record.get(":type:", ""))
    if "value_schedule" in record:  # FloatSchedule(ConstantSchedule(val=...))
        return _schedule_value(str(record["value_schedule"]), progress)
    fields = {k: v for k, v in record.items() if not k.startswith((":", "_"))}
    name = kind.rsplit(".", 1)[-1].rstrip("'>")
    inner = ", ".join(f"{k}={v}" for k, v in fields.items())
    return _schedule_value(f"{name}({inner})", progress)


__all__ = [
    "PickledObjectError",
    "load_sb3",
    "pickle_free_objects",
    "warn_pickle",
]
