"""Griffe extension of the docs build: the docstrings' Sphinx roles become cross-references.

The docstrings write references the Sphinx way (:class:`EnvConfig`,
:func:`~socnav_envs.observations.joint_state`), which Markdown would show as literal text.
Once a package is loaded, each role is replaced by an optional autorefs link: a link where the
target is rendered on the site, plain code where it is not (a private helper, another
library), so an unresolved name never fails the strict build. ``~`` keeps the last component as
the label, as in Sphinx. Names are resolved in the docstring's own scope (its class, module and
their imports), as Python would.

Used by ``mkdocs.yml`` (``extensions``); not part of the packages.
"""

from __future__ import annotations

import html
import re
from typing import Any

import griffe

ROLE_RE = re.compile(r":(?:py:)?(?:class|func|meth|data|mod|attr|exc|obj|const):`([^`]+)`")


class SphinxRoles(griffe.Extension):
    """Rewrite ``:role:`target``` in every docstring of a loaded package."""

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        for obj in _walk(pkg):
            if obj.docstring is not None and ":" in obj.docstring.value:
                obj.docstring.value = ROLE_RE.sub(
                    lambda m, o=obj: _link(o, m[1], loader.modules_collection),
                    obj.docstring.value,
                )


def _walk(obj: griffe.Object):
    yield obj
    for member in obj.members.values():
        if not member.is_alias:
            yield from _walk(member)


def _link(obj: griffe.Object, target: str, collection: griffe.ModulesCollection) -> str:
    target = target.strip()
    short = target.startswith("~")
    target = target.lstrip("~").removesuffix("()")
    label = target.rsplit(".", 1)[-1] if short else target
    identifier = _resolve(obj, target, collection)
    return (
        f'<autoref identifier="{html.escape(identifier)}" optional>'
        f"<code>{html.escape(label)}</code></autoref>"
    )


def _resolve(obj: griffe.Object, target: str, collection: griffe.ModulesCollection) -> str:
    """The canonical path of ``target`` as seen from ``obj`` (the literal text if unknown)."""
    head, _, rest = target.partition(".")
    try:
        path = obj.resolve(head)
    except (griffe.NameResolutionError, griffe.AliasResolutionError, AttributeError):
        path = head
    if rest:
        path = f"{path}.{rest}"
    try:
        found = collection[path]
    except (KeyError, ValueError, griffe.AliasResolutionError, griffe.CyclicAliasError):
        return path
    try:
        return found.target_path if found.is_alias else found.path
    except (griffe.AliasResolutionError, griffe.CyclicAliasError):
        return path
