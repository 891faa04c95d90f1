"""``calibpipe config show --doc``: every resolved value of a config with its help and where it came from.

One line per field, in declaration order, as ``key.path: value  # [source] help``: ``source`` is ``default``,
``base NAME``, ``file PATH`` or ``--set`` (:meth:`~pipeline.config.files.ConfigSources.source_of`); the items of a
list of sections (``stages``, ``train.pretrain``) get one line per field each, ``stages.0.name`` and so on.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

from pipeline.config.files import ConfigSources
from pipeline.config.schema import Config, to_plain


def field_lines(value: Any, path: str = "") -> list[tuple[str, Any, str]]:
    """``(key path, plain value, help)`` of every leaf field under ``value`` (a config or a section of one)."""
    out = []
    for f in dataclasses.fields(value):
        key = f"{path}.{f.name}" if path else f.name
        child = getattr(value, f.name)
        if dataclasses.is_dataclass(child):
            out += field_lines(child, key)
        elif isinstance(child, tuple) and child and dataclasses.is_dataclass(child[0]):
            for i, item in enumerate(child):
                out += field_lines(item, f"{key}.{i}")
        else:
            out.append((key, to_plain(child), f.metadata.get("help", "")))
    return out


def render_doc(config: Config, sources: ConfigSources) -> str:
    """The text of ``config show --doc``."""
    rows = [(key, json.dumps(value), sources.source_of(key), text) for key, value, text in field_lines(config)]
    width = min(48, max(len(f"{key}: {value}") for key, value, _, _ in rows))
    return "".join(f"{f'{key}: {value}':<{width}}  # [{source}] {text}\n" for key, value, source, text in rows)
