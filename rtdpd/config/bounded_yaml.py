"""The bounded YAML reader: PyYAML's safe loader with limits on what a file may make us build.

Only the plain YAML types a config uses are constructed; anchors, aliases and other tags are
refused by name, nesting, the number of values, each scalar's length and each number's digits
are bounded (:mod:`rtdpd.config.limits`), duplicate keys are errors. Any problem is a
:class:`ConfigError` at a line, so whatever a file holds the outcome comes in bounded time and
memory. libyaml's parser is used when PyYAML was built with it, PyYAML's own otherwise.
"""

from __future__ import annotations

import re
import typing
from collections.abc import Callable, Hashable
from pathlib import Path
from typing import Any, Protocol

import yaml
from yaml.composer import Composer
from yaml.constructor import SafeConstructor
from yaml.events import AliasEvent, Event, NodeEvent, ScalarEvent
from yaml.nodes import MappingNode, Node, ScalarNode
from yaml.resolver import BaseResolver, Resolver

from rtdpd import files
from rtdpd.config.limits import MAX_DEPTH, MAX_FILE_BYTES, MAX_NODES, MAX_NUMBER_DIGITS, MAX_STRING_CHARS, SHOW_CHARS
from rtdpd.config.limits import show as _show
from rtdpd.config.limits import show_key as _show_key
from rtdpd.config.validation import with_source
from rtdpd.errors import ConfigError, FileRefused

_TAG = "tag:yaml.org,2002:"
#: The only YAML types a config uses. Everything else (!!binary, !!timestamp, !!set, !!omap,
#: !!python/..., local tags) is refused by name rather than turned into an object.
_ALLOWED_TAGS = frozenset(_TAG + t for t in ("null", "bool", "int", "float", "str", "seq", "map"))


def _tag_name(tag: str) -> str:
    return "!!" + tag[len(_TAG) :] if tag.startswith(_TAG) else tag


class _Mark(Protocol):
    """Where in the text an event starts (PyYAML's and libyaml's marks alike)."""

    @property
    def line(self) -> int: ...


def _at(mark: _Mark | None, problem: str) -> ConfigError:
    """A ConfigError located at a YAML mark (``line N``)."""
    return ConfigError(f"line {mark.line + 1}" if mark is not None else "(file)", problem)


class _BoundedResolver(BaseResolver):
    """YAML 1.1's implicit types without timestamps, ``=`` and ``<<``: a plain ``2024-05-01``
    stays a string (an airframe name may look like a date) and merge keys are just keys."""

    # PyYAML's own class-level table, by first character (None: any)
    yaml_implicit_resolvers: dict[str | None, list[tuple[str, re.Pattern[str]]]] = {  # noqa: RUF012
        first: [(tag, rx) for tag, rx in resolvers if tag in _ALLOWED_TAGS]
        for first, resolvers in Resolver.yaml_implicit_resolvers.items()
    }


class _BoundedComposer(Composer, SafeConstructor, _BoundedResolver):
    """PyYAML's composer and safe constructor with limits on what a file may make us build.

    Anchors and aliases are refused outright (a config has no use for them, and a few
    hundred bytes of nested aliases expand to gigabytes); nesting, the number of values and
    each scalar's length are bounded; numbers are refused before ``int()``/``float()`` when
    written with too many digits; duplicate keys are errors rather than silently last-wins
    (two ``link:`` sections would otherwise drop the first one's settings).
    """

    def __init__(self) -> None:
        Composer.__init__(self)
        SafeConstructor.__init__(self)
        _BoundedResolver.__init__(self)
        self._depth = 0
        self._nodes = 0

    # supplied by the parser the loaders below mix in (PyYAML's or libyaml's)
    peek_event: typing.Callable[[], Event]

    def compose_node(self, parent: Node | None, index: int) -> Node:
        event = self.peek_event()
        mark = event.start_mark
        if isinstance(event, AliasEvent) or (isinstance(event, NodeEvent) and event.anchor is not None):
            raise _at(mark, "YAML anchors and aliases (&name, *name) are not allowed in an rtdpd config")
        self._nodes += 1
        if self._nodes > MAX_NODES:
            raise _at(mark, f"more than {MAX_NODES} YAML values; a config has a few hundred")
        if self._depth >= MAX_DEPTH:
            raise _at(mark, f"nested deeper than {MAX_DEPTH} levels")
        if isinstance(event, ScalarEvent) and len(event.value) > MAX_STRING_CHARS:
            raise _at(mark, f"a value of {len(event.value)} characters; at most {MAX_STRING_CHARS} are allowed")
        self._depth += 1
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        if node is None:  # PyYAML composes a node for every event it peeked; None would be its bug
            raise _at(mark, "the YAML parser returned no value here")
        if node.tag not in _ALLOWED_TAGS:
            raise _at(mark, f"the YAML tag {_show(_tag_name(node.tag))} is not allowed in an rtdpd config")
        return node

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Hashable, object]:
        mapping: dict[Hashable, object] = super().construct_mapping(node, deep=deep)
        if len(mapping) != len(node.value):
            first: dict[Hashable, int] = {}
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                if isinstance(key, Hashable) and key in first:
                    raise _at(key_node.start_mark, f"duplicate key {_show_key(key)} (first on line {first[key]})")
                first[key] = key_node.start_mark.line + 1
        return mapping

    def _number_text(self, node: ScalarNode) -> str:
        text = str(self.construct_scalar(node))
        if sum(c.isalnum() for c in text) > MAX_NUMBER_DIGITS:
            raise _at(node.start_mark, f"a number written with more than {MAX_NUMBER_DIGITS} digits: {_show(text)}")
        return text

    def construct_bounded_int(self, node: ScalarNode) -> int:
        text = self._number_text(node)
        try:
            return int(SafeConstructor.construct_yaml_int(self, node))
        except ValueError as exc:  # "0x_" matches YAML 1.1's int pattern; an explicit !!int may hold anything
            raise _at(node.start_mark, f"{_show(text)} is not an integer") from exc

    def construct_bounded_float(self, node: ScalarNode) -> float:
        text = self._number_text(node)
        try:
            return float(SafeConstructor.construct_yaml_float(self, node))
        except ValueError as exc:
            raise _at(node.start_mark, f"{_show(text)} is not a number") from exc

    def construct_bounded_bool(self, node: ScalarNode) -> bool:
        try:
            return bool(SafeConstructor.construct_yaml_bool(self, node))
        except KeyError as exc:  # an explicit !!bool on something that is not yes/no/true/false/on/off
            raise _at(node.start_mark, f"{_show(node.value)} is not true or false") from exc


# typed loosely: types-PyYAML binds a constructor's first argument to PyYAML's own loader classes
_BOUNDED_CONSTRUCTORS: dict[str, typing.Callable[[Any, Any], Any]] = {
    "int": _BoundedComposer.construct_bounded_int,
    "float": _BoundedComposer.construct_bounded_float,
    "bool": _BoundedComposer.construct_bounded_bool,
}
for _kind, _construct in _BOUNDED_CONSTRUCTORS.items():
    _BoundedComposer.add_constructor(_TAG + _kind, _construct)


class _PythonLoader(_BoundedComposer, yaml.reader.Reader, yaml.scanner.Scanner, yaml.parser.Parser):
    """The bounded loader on PyYAML's pure-Python scanner and parser."""

    def __init__(self, text: str) -> None:
        yaml.reader.Reader.__init__(self, text)
        yaml.scanner.Scanner.__init__(self)
        yaml.parser.Parser.__init__(self)
        _BoundedComposer.__init__(self)


class _Parser(Protocol):
    def get_single_data(self) -> object: ...
    def dispose(self) -> None: ...


try:
    from yaml._yaml import CParser
except ImportError:  # pragma: no cover - PyYAML built without libyaml
    _Loader: Callable[[str], _Parser] = _PythonLoader
else:

    class _CLoader(_BoundedComposer, CParser):
        """The bounded loader on libyaml's scanner and parser (events from C, nodes in Python)."""

        def __init__(self, text: str) -> None:
            CParser.__init__(self, text)
            _BoundedComposer.__init__(self)

    _Loader = _CLoader


def parse_yaml(text: str, *, loader: Callable[[str], _Parser] | None = None) -> object:
    """Parse config text with the bounded loader; any problem is a :class:`ConfigError` at a line.

    Control characters are looked for first, so their error has a line like every other one.
    """
    bad = yaml.reader.Reader.NON_PRINTABLE.search(text)
    if bad is not None:
        line = text.count("\n", 0, bad.start()) + 1
        raise ConfigError(f"line {line}", f"control character U+{ord(bad.group()):04X} is not allowed in YAML")
    parser = (loader or _Loader)(text)
    try:
        return parser.get_single_data()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        parts = [str(part) for part in (exc.context, exc.problem) if part]
        problem = " ".join(", ".join(parts or ["syntax error"]).split())
        if len(problem) > 2 * SHOW_CHARS:
            problem = problem[: 2 * SHOW_CHARS - 3] + "..."
        raise _at(mark, f"not valid YAML: {problem}") from exc
    except yaml.YAMLError as exc:  # ReaderError and friends: no mark, and a multi-line str()
        raise ConfigError("(file)", f"not valid YAML: {_show(' '.join(str(exc).split()))}") from exc
    finally:
        parser.dispose()


def _read_bytes(path: Path) -> bytes:
    """At most :data:`MAX_FILE_BYTES` of a regular file, without ever blocking (the shared
    guards of :mod:`rtdpd.files`: a FIFO, a device or a directory is refused by name)."""
    try:
        return files.read_bytes(path, MAX_FILE_BYTES, "a config file")
    except FileRefused as exc:
        raise ConfigError(exc.where, exc.problem) from exc


def _decode(data: bytes) -> str:
    """Strict UTF-8, or an error naming the byte (a UTF-16 file says so)."""
    try:
        return files.decode(data, "")
    except FileRefused as exc:
        raise ConfigError(exc.where, exc.problem) from exc


def read_yaml_file(path: str | Path) -> object:
    """Parsed YAML of a file, through the bounded reader; errors name the file."""
    try:
        return parse_yaml(_decode(_read_bytes(Path(path))))
    except ConfigError as exc:
        if (named := with_source(exc, str(path))) is exc:
            raise
        raise named from exc
