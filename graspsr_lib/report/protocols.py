"""Protocols stated once: one notebook's common protocol, and what each output changes in it.

A protocol is the nested ``protocol`` mapping of a manifest entry. It is flattened to dotted keys
(``training.epochs``); a notebook's common protocol holds each key's most frequent value among the outputs
that state it, when at least half of the outputs with a protocol state that key with that value. What an
output changes is every flattened item of its own protocol that the common one lacks or has otherwise.
"""
from __future__ import annotations

import json
from collections import Counter
from collections.abc import Mapping
from typing import Any


def flatten(protocol: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"training.epochs": 4, ...}`` from a nested protocol mapping (lists stay values)."""
    flat: dict[str, Any] = {}
    for key, value in protocol.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def _token(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=str)


def common_protocol(protocols: list[Mapping[str, Any]]) -> dict[str, Any]:
    """The flattened items shared by at least half of the non-empty ``protocols`` (see the module doc)."""
    flats = [flatten(p) for p in protocols if p]
    if not flats:
        return {}
    counts: Counter[tuple[str, str]] = Counter((k, _token(v)) for flat in flats for k, v in flat.items())
    common: dict[str, Any] = {}
    for (key, token), n in counts.most_common():
        if key not in common and 2 * n >= len(flats):
            common[key] = json.loads(token)
    order: dict[str, int] = {}
    for flat in flats:
        for key in flat:
            order.setdefault(key, len(order))
    return dict(sorted(common.items(), key=lambda item: order[item[0]]))


def protocol_changes(protocol: Mapping[str, Any], common: Mapping[str, Any]) -> dict[str, Any]:
    """The flattened items of ``protocol`` that ``common`` lacks or holds with another value."""
    return {k: v for k, v in flatten(protocol).items() if k not in common or _token(common[k]) != _token(v)}


def value_text(value: Any) -> str:
    """A protocol value as report text: strings as they are, everything else as compact JSON."""
    return value if isinstance(value, str) else json.dumps(value, default=str)


#: A grouped protocol line longer than this is cut, pointing to the provenance files that hold it whole.
MAX_LINE = 180
CUT_NOTE = " ... (whole in each output's `.provenance.json`)"


def _cut(line: str) -> str:
    return line if len(line) <= MAX_LINE else line[:MAX_LINE].rsplit(", ", 1)[0] + CUT_NOTE


def protocol_lines(items: Mapping[str, Any]) -> list[str]:
    """Markdown bullet lines, one per top-level key: ``- `key`: value`` for a plain item, and
    ``- `training`: `epochs` = 4, `loss.assignment` = best_anchor, ...`` for the items under a mapping
    (cut after :data:`MAX_LINE` characters, with :data:`CUT_NOTE`)."""
    groups: dict[str, list[tuple[str, Any]]] = {}
    for key, value in items.items():
        head, _, rest = key.partition(".")
        groups.setdefault(head, []).append((rest, value))
    lines = []
    for head, members in groups.items():
        if len(members) == 1 and not members[0][0]:
            lines.append(f"- `{head}`: {value_text(members[0][1])}")
        else:
            lines.append(_cut(f"- `{head}`: " + ", ".join(f"`{k}` = {value_text(v)}" for k, v in members)))
    return lines
