"""YAML that users give (config files, ``--set`` values, ``--initial``, ``--intrinsics`` and trusted extrinsic files),
and short previews of the values read from it for error messages.

:class:`GuardedLoader` is PyYAML's ``SafeLoader`` (no Python objects, ever) that also refuses, while it composes the
document and before anything is built or expanded:

- aliases that expand the document by more than :data:`MAX_ALIAS_NODES` nodes (the "billion laughs": a few hundred
  bytes of nested aliases that stand for a billion strings once a message, ``json.dumps`` or numpy expands them); each
  alias counts the nodes of what it stands for, so the check costs one addition per node;
- an alias inside the node it names (``&a [*a]``, a structure that contains itself);
- lists and mappings nested more than :data:`MAX_DEPTH` levels deep (which would otherwise exhaust Python's
  recursion limit, here or in whatever walks the value);
- a key given twice in one mapping (PyYAML keeps the last one silently); keys a merge (``<<: *base``) brings in are
  not given twice, the mapping's own win as YAML says.

Each refusal is a :class:`YamlRefused` whose message the caller prefixes with the file or ``--set`` key.
"""

from __future__ import annotations

import json
from typing import Any

import yaml

MAX_ALIAS_NODES = 100_000
MAX_DEPTH = 100  # nesting levels; a config needs 5, and Python's recursion limit is reached near 300
PREVIEW_CHARS = 80
_MERGE_TAG = "tag:yaml.org,2002:merge"


class YamlRefused(yaml.YAMLError):
    """YAML that parses but that calibpipe refuses to load (an alias bomb, a recursive alias, a key given twice)."""


class GuardedLoader(yaml.SafeLoader):
    """A ``SafeLoader`` that refuses alias bombs, recursive aliases and keys given twice (see the module docstring)."""

    def __init__(self, stream: Any) -> None:
        super().__init__(stream)
        self._sizes: dict[int, int] = {}  # id(node) -> its node count with every alias inside it expanded
        self._expanded = 0  # nodes the aliases add, all together
        self._depth = 0  # lists and mappings open around the node being composed

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node:
        alias = self.check_event(yaml.AliasEvent)
        line = self.peek_event().start_mark.line + 1
        if self._depth >= MAX_DEPTH:
            raise YamlRefused(f"refused: nested more than {MAX_DEPTH} levels deep at line {line}")
        self._depth += 1
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        if alias:
            self._count_alias(node, line)
        else:
            self._sizes[id(node)] = 1 + sum(self._sizes[id(child)] for child in _children(node))
        return node

    def _count_alias(self, node: yaml.Node, line: int) -> None:
        size = self._sizes.get(id(node))
        if size is None:  # the node it names is still being composed: the alias is inside it
            raise YamlRefused(f"an alias at line {line} refers to the node that holds it (a recursive structure); "
                              "refused")
        self._expanded += size
        if self._expanded > MAX_ALIAS_NODES:
            raise YamlRefused(f"refused: its YAML aliases expand beyond {MAX_ALIAS_NODES:,} nodes")

    def compose_mapping_node(self, anchor: str | None) -> yaml.MappingNode:
        node = super().compose_mapping_node(anchor)
        _refuse_keys_given_twice(node)
        return node


def _children(node: yaml.Node) -> list[yaml.Node]:
    """The nodes directly inside ``node`` (a mapping's keys and values)."""
    if isinstance(node, yaml.SequenceNode):
        return node.value
    if isinstance(node, yaml.MappingNode):
        return [part for pair in node.value for part in pair]
    return []


def _refuse_keys_given_twice(node: yaml.MappingNode) -> None:
    """:class:`YamlRefused` when two of the mapping's own scalar keys are the same (same tag and text)."""
    first_line: dict[tuple[str, str], int] = {}
    for key, _ in node.value:
        if not isinstance(key, yaml.ScalarNode) or key.tag == _MERGE_TAG:
            continue
        line = key.start_mark.line + 1
        if (key.tag, key.value) in first_line:
            raise YamlRefused(f"the key {preview(key.value)} is given twice (lines {first_line[key.tag, key.value]} "
                              f"and {line})")
        first_line[key.tag, key.value] = line


def load_yaml(text: str, loader: type[GuardedLoader] = GuardedLoader) -> Any:
    """Parse YAML text with ``loader`` (a :class:`GuardedLoader`); :class:`YamlRefused` or another
    ``yaml.YAMLError``."""
    return yaml.load(text, Loader=loader)  # noqa: S506 - a SafeLoader subclass


def preview(value: Any, limit: int = PREVIEW_CHARS) -> str:
    """``value`` as an error message shows it: JSON where it can be (``repr`` otherwise), cut to ``limit`` characters
    and ``...``, so that no message prints a whole file."""
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):  # not JSON-able (a date, bytes), or a structure that contains itself
        text = repr(value)
    return shorten(text, limit)


def shorten(text: str, limit: int = PREVIEW_CHARS) -> str:
    """``text`` cut to ``limit`` characters and ``...`` when it is longer."""
    return text if len(text) <= limit else text[:limit] + "..."
