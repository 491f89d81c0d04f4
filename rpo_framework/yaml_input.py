"""Users' YAML input: a text file read with bounds, a YAML loader that refuses what could
exhaust memory (deep nesting, alias bombs, self-referring aliases, duplicate keys) and
dotted-key overrides (``--set key=value`` strings or a mapping).

The task loader (:mod:`rpo_framework.task`) reads task files with these; plan files
(``rpo replay``), ablation files and ``--oracle-set`` use them too.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
import yaml

from ._checks import _check_regular_file, _os_reason, _short
from .errors import RpoError

#: Task files larger than this are refused before parsing (mesh files: MAX_MESH_BYTES).
MAX_TASK_BYTES = 1 << 20
#: YAML nesting depth and number of values (after expanding anchors/aliases).
MAX_YAML_DEPTH = 50
MAX_YAML_NODES = 100_000


def _non_finite(v: Any, where: str = "", depth: int = 0) -> str | None:
    """Where, in a tree of plain values, a float is nan or inf (``None`` when nowhere)."""
    if isinstance(v, float):
        return None if np.isfinite(v) else f"{where or 'value'}: not a finite number ({v})"
    if depth > MAX_YAML_DEPTH:
        return f"{where}: nested too deeply"
    items = v.items() if isinstance(v, dict) else enumerate(v) if isinstance(v, list) else ()
    for k, x in items:
        found = _non_finite(x, f"{where}.{k}" if where else str(k), depth + 1)
        if found:
            return found
    return None


class _BoundedLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses documents nested deeper than
    :data:`MAX_YAML_DEPTH` or holding more than :data:`MAX_YAML_NODES` values once
    anchors/aliases are expanded ("billion laughs"), aliases that refer to themselves and
    a key given twice in one mapping."""

    def __init__(self, stream: Any):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise yaml.composer.ComposerError(None, None, f"nested deeper than {MAX_YAML_DEPTH} levels",
                                                  self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key, _ in node.value:
                if isinstance(key, yaml.ScalarNode) and key.tag != "tag:yaml.org,2002:merge":
                    if (key.tag, key.value) in seen:
                        raise yaml.constructor.ConstructorError(None, None, f"duplicate key {_short(key.value)}",
                                                                key.start_mark)
                    seen.add((key.tag, key.value))
        return super().construct_mapping(node, deep)

    def get_single_node(self) -> Any:
        node = super().get_single_node()
        if node is not None:
            _check_node_graph(node)
        return node


def _check_node_graph(root: Any) -> None:
    """Size and depth of a composed YAML document as the tree its aliases expand to."""
    def kids(node: Any) -> list:
        if isinstance(node, yaml.SequenceNode):
            return list(node.value)
        if isinstance(node, yaml.MappingNode):
            return [x for pair in node.value for x in pair]
        return []

    def fail(problem: str, node: Any) -> None:
        raise yaml.composer.ComposerError(None, None, problem, node.start_mark)

    done: dict[int, tuple[int, int]] = {}
    active: set[int] = set()
    stack = [(root, False)]
    while stack:
        node, finished = stack.pop()
        nid = id(node)
        if finished:
            children = kids(node)
            size = 1 + sum(done[id(k)][0] for k in children)
            depth = 1 + max((done[id(k)][1] for k in children), default=0)
            active.discard(nid)
            done[nid] = (size, depth)
            if size > MAX_YAML_NODES:
                fail(f"more than {MAX_YAML_NODES} values once anchors and aliases are expanded", node)
            if depth > MAX_YAML_DEPTH:
                fail(f"nested deeper than {MAX_YAML_DEPTH} levels once aliases are expanded", node)
            continue
        if nid in done:
            continue
        active.add(nid)
        stack.append((node, True))
        for k in kids(node):
            if id(k) in active:
                fail("an alias refers to a value that contains it", k)
            if id(k) not in done:
                stack.append((k, False))


def safe_load_yaml(text: str) -> Any:
    """``yaml.safe_load`` with bounded nesting and alias expansion (see :class:`_BoundedLoader`)."""
    loader = _BoundedLoader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def read_text_file(path: Path, what: str = "task file", max_bytes: int = MAX_TASK_BYTES) -> str:
    """The text of a user's file (``what`` names it in messages): a regular UTF-8 file of
    at most ``max_bytes``; anything else is one :class:`RpoError` (binary data, not UTF-8,
    a directory, unreadable, too large)."""
    path = Path(path)
    _check_regular_file(path, max_bytes, what, missing=f"{what} not found: {path}")
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise RpoError(f"{what} {path}: cannot be read ({_os_reason(exc)})") from None
    if len(data) > max_bytes:
        raise RpoError(f"{what} {path} is too large (at most {max_bytes / 2**20:g} MiB)")
    if b"\x00" in data:
        raise RpoError(f"{path}: not a {what} (binary data; expected YAML text)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RpoError(f"{path}: not a {what} (not UTF-8 text: byte 0x{data[exc.start]:02x} at offset "
                       f"{exc.start}; expected YAML text)") from None


def _yaml_problem(exc: yaml.YAMLError) -> str:
    problem = str(getattr(exc, "problem", None) or exc)
    return problem if len(problem) <= 200 else problem[:197] + "..."


def apply_overrides(raw: dict, overrides: Iterable[str] | Mapping[str, Any]) -> dict:
    """Apply overrides to a raw task dict: ``dotted.key=value`` strings (values parsed as
    YAML, as ``--set`` gives them) or a mapping of dotted keys to values (used as they are).
    List items are addressed by index (``skeleton.0``). Every bad override is reported in
    one :class:`RpoError`."""
    data = copy.deepcopy(raw)
    problems = []
    label = "override" if isinstance(overrides, Mapping) else "--set"
    items = overrides.items() if isinstance(overrides, Mapping) else (overrides or ())
    for item in items:
        if label == "override":
            key, value = str(item[0]), copy.deepcopy(item[1])
        else:
            if "=" not in item:
                problems.append(f"--set {item!r}: expected dotted.key=value")
                continue
            key, _, text = item.partition("=")
            try:
                value = safe_load_yaml(text) if text.strip() else ""
            except yaml.YAMLError as exc:
                problems.append(f"--set {key}: value is not valid YAML ({_yaml_problem(exc)})")
                continue
        found = _non_finite(value, key.strip())
        if found:
            problems.append(f"{label} {found}")
            continue
        parts = key.strip().split(".")
        node: Any = data
        try:
            for p in parts[:-1]:
                if isinstance(node, list):
                    node = node[int(p)]
                else:
                    node = node.setdefault(p, {})
                    if not isinstance(node, (dict, list)):
                        raise KeyError(p)
            last = parts[-1]
            if isinstance(node, list):
                node[int(last)] = value
            else:
                node[last] = value
        except (KeyError, IndexError, ValueError, TypeError):
            problems.append(f"{label} {key}: no such place in the task")
    if problems:
        raise RpoError(f"invalid {label} override", problems)
    return data
