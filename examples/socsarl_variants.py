"""SOCSARL-OL variants as ``socnav-bench`` entry points: where the reference code differs.

    socnav-bench -p sarl socsarl-ol ol-binary=examples/socsarl_variants.py:binary_output \\
        -s route40-circle-sf-v0 route68-circle-sf-v0 --reference ol-binary

The built-in ``socsarl-ol`` follows the paper (``../shared/docs/SOCSARL_OL.md``); each factory
here returns it with one option switched to the released code's choice, so that a benchmark
run measures what that choice changes on the same paired episodes.

* ``binary_output``: the social term is λ times S's rounded 0/1 class, as in the reference
  code, instead of λ times S's probability (the paper, the default).
"""

from __future__ import annotations

from typing import Any

from socnav_agents import load_pretrained


def binary_output(env: Any = None) -> Any:
    """SOCSARL-OL with ``output="binary"`` (bundled SARL and S, every other option the spec's)."""
    return load_pretrained("socsarl-ol", env=env, output="binary")
