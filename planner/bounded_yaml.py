"""A YAML reader for untrusted files, in bounded time and memory.

:func:`load_yaml` builds plain Python values (dicts, lists, str, int, float, bool, None) from
the parser's event stream (libyaml when available), without PyYAML's recursive composer and
constructor, so that:

- nesting deeper than ``limits.MAX_NESTING`` is refused (no ``RecursionError``);
- at most ``limits.MAX_VALUES`` values are built, a value reached through an alias counting
  again each time, and at most ``limits.MAX_ALIASES`` aliases are followed (no "billion
  laughs"); recursive aliases are refused;
- a duplicate key in a mapping is refused (YAML loaders silently keep the last one), and so
  are keys that are not plain scalars, several documents in one file, and tags other than the
  YAML core schema's (``!!str``, ``!!int``, ``!!float``, ``!!bool``, ``!!null``, ``!!seq``,
  ``!!map``).

Scalars are resolved as by ``yaml.safe_load`` (YAML 1.1: ``yes`` is true, ``.inf`` is a float),
except that timestamps stay strings and ``1e3`` is a float (as in YAML 1.2). Every error is a :class:`~skymason.planner.errors.StructureError`
with ``rule="format"`` naming the line.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Callable
from typing import Any

import yaml
from yaml import events as ev
from yaml.constructor import ConstructorError, SafeConstructor
from yaml.nodes import ScalarNode
from yaml.resolver import Resolver

from skymason.planner import limits
from skymason.planner.errors import StructureError

__all__ = ["load_yaml"]

_Loader = getattr(yaml, "CSafeLoader", None) or yaml.SafeLoader
class _Resolver(Resolver):
    """YAML 1.1's resolver, plus YAML 1.2's floats without a dot (``1e3``, ``-2E-4``), which
    YAML 1.1 reads as strings."""


_Resolver.add_implicit_resolver(_T_FLOAT := "tag:yaml.org,2002:float",
                                re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
                                list("-+0123456789"))
_resolver = _Resolver()
# (typed here: the resolver's methods have no annotations in types-PyYAML)
_resolve_tag: Callable[[type[ScalarNode], str, tuple[bool, bool]], str] = _resolver.resolve
_scalars = SafeConstructor()
_T = "tag:yaml.org,2002:"
_CONVERT = {
    _T + "null": _scalars.construct_yaml_null,
    _T + "bool": _scalars.construct_yaml_bool,
    _T + "int": _scalars.construct_yaml_int,
    _T + "float": _scalars.construct_yaml_float,
}
_STRINGS = {_T + "str", _T + "timestamp"}
_SEQ, _MAP = _T + "seq", _T + "map"


def _fail(message: str, event: Any, source: str | None, rule: str = "format") -> StructureError:
    mark = getattr(event, "start_mark", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    return StructureError(f"{where}{message}", rule=rule, source=source)


_PLAIN: dict[str, Any] = {}
"""Plain scalars already resolved (short ones: ``red``, ``0``, ``1.2``), as a parse is mostly repeats."""


def _scalar(e: ev.ScalarEvent, source: str | None) -> Any:
    value = e.value
    if e.tag is None:
        if e.implicit[0]:
            v = _PLAIN.get(value, _PLAIN)
            if v is not _PLAIN:
                return v
            v = _resolve(e, source)
            if len(value) <= 24 and len(_PLAIN) < 100_000:
                _PLAIN[value] = v
            return v
        return sys.intern(value) if len(value) <= 32 else value  # quoted: a string
    return _resolve(e, source)


def _resolve(e: ev.ScalarEvent, source: str | None) -> Any:
    if e.tag is None or e.tag == "!":
        tag = _resolve_tag(ScalarNode, e.value, e.implicit)
    else:
        tag = e.tag
    if tag in _STRINGS:
        return sys.intern(e.value) if len(e.value) <= 32 else e.value
    convert = _CONVERT.get(tag)
    if convert is None:
        raise _fail(f"unsupported YAML tag {limits.short(tag)} (plain values, lists and mappings only)", e, source)
    try:
        return convert(ScalarNode(tag, e.value))
    except (ValueError, ConstructorError, OverflowError):
        raise _fail(f"bad {tag.rsplit(':', 1)[-1]} value {limits.short(e.value)}", e, source) from None


def load_yaml(text: str, source: str | None = None) -> Any:
    """The value of the one YAML document in ``text`` (``None`` if empty), within the limits
    of :mod:`skymason.planner.limits` (see the module docstring). ``source`` names the file in errors."""
    loader = _Loader(text)
    # stack frames: [container, key, has_key, first_budget_index, anchor, start_event]
    stack: list[list[Any]] = []
    anchors: dict[str, tuple[Any, int]] = {}
    open_anchors: set[str] = set()
    budget = 0
    aliases = 0
    root: Any = None
    have_root = False
    documents = 0

    def add(value: Any, e: Any) -> None:
        nonlocal root, have_root
        if not stack:
            root, have_root = value, True
            return
        top = stack[-1]
        c = top[0]
        if isinstance(c, list):
            c.append(value)
        elif not top[2]:
            if isinstance(value, (dict, list)):
                raise _fail("a mapping key must be a plain value, not a list or mapping", e, source)
            if value in c:
                raise _fail(f"duplicate key {limits.short(value)} (each key may appear once in a mapping)", e, source)
            top[1], top[2] = value, True
        else:
            c[top[1]] = value
            top[2] = False

    scalar_t, alias_t = ev.ScalarEvent, ev.AliasEvent
    seq_t, map_t, seq_end_t, map_end_t = ev.SequenceStartEvent, ev.MappingStartEvent, ev.SequenceEndEvent, ev.MappingEndEvent
    most = limits.MAX_VALUES
    try:
        while loader.check_event():
            e = loader.get_event()
            t = type(e)
            if t is scalar_t:
                budget += 1
                if budget > most:
                    raise _fail(f"more than {most:,} values", e, source, "limit")
                v = _scalar(e, source)
                if e.anchor is not None:
                    anchors[e.anchor] = (v, 1)
                if stack:
                    top = stack[-1]
                    if top[0].__class__ is list:
                        top[0].append(v)
                        continue
                add(v, e)
            elif t is seq_t or t is map_t:
                budget += 1
                if budget > most:
                    raise _fail(f"more than {most:,} values", e, source, "limit")
                if len(stack) >= limits.MAX_NESTING:
                    raise _fail(f"lists and mappings nest more than {limits.MAX_NESTING} deep", e, source, "limit")
                is_seq = t is seq_t
                if e.tag not in (None, "!", _SEQ if is_seq else _MAP):
                    raise _fail(f"unsupported YAML tag {limits.short(e.tag)} (plain values, lists and mappings only)",
                                e, source)
                if e.anchor is not None:
                    open_anchors.add(e.anchor)
                stack.append([[] if is_seq else {}, None, False, budget, e.anchor, e])
            elif t is seq_end_t or t is map_end_t:
                c, _, _, first, anchor, _ = stack.pop()
                if anchor is not None:
                    open_anchors.discard(anchor)
                    anchors[anchor] = (c, budget - first + 1)
                add(c, e)
            elif t is alias_t:
                aliases += 1
                if aliases > limits.MAX_ALIASES:
                    raise _fail(f"more than {limits.MAX_ALIASES} YAML aliases (*name)", e, source, "limit")
                if e.anchor in open_anchors:
                    raise _fail(f"recursive alias *{limits.short(e.anchor)} (a value cannot contain itself)", e, source)
                if e.anchor not in anchors:
                    raise _fail(f"alias *{limits.short(e.anchor)} names no anchor", e, source)
                v, size = anchors[e.anchor]
                budget += size
                if budget > most:
                    raise _fail(f"more than {most:,} values (aliases count again each time they are used)", e, source,
                                "limit")
                add(v, e)
            elif t is ev.DocumentStartEvent:
                documents += 1
                if documents > 1:
                    raise _fail("more than one YAML document ('---') in the file", e, source)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or getattr(exc, "context", None) or str(exc)
        raise StructureError(f"not valid YAML: {where}{' '.join(str(problem).split())}", rule="format",
                             source=source) from None
    finally:
        loader.dispose()
    return root if have_root else None
