"""
Read a small YAML configuration file with bounded time and memory, whatever the file says.

``yaml.safe_load`` expands aliases into copies (a 2.8 KB alias bomb becomes gigabytes), lets a
later duplicate key silently win, accepts any hashable key and converts integers of any length.
This reader builds the values itself from the parser's event stream: it counts every value,
aliases counted at their expanded size, against a budget; rejects duplicate and non-string keys,
collections nested too deeply, over-long scalars and tags other than the plain JSON-like ones;
and reports each problem as one line naming the key path, without the value's repr.
"""

from typing import Any, Optional

import yaml
from yaml.constructor import SafeConstructor
from yaml.nodes import MappingNode, ScalarNode, SequenceNode

MAX_FILE_BYTES = 1 << 20
MAX_VALUES = 10_000          # every scalar and collection, aliases at their expanded size
MAX_DEPTH = 32
MAX_SCALAR_CHARS = 200
MAX_INT_CHARS = 40           # |n| < 1e40: converts to a float without overflow

_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
_CONSTRUCTOR = SafeConstructor()
_TAG = 'tag:yaml.org,2002:'
_SCALARS = {_TAG + 'str': None, _TAG + 'int': SafeConstructor.construct_yaml_int,
            _TAG + 'float': SafeConstructor.construct_yaml_float,
            _TAG + 'bool': SafeConstructor.construct_yaml_bool,
            _TAG + 'null': SafeConstructor.construct_yaml_null}


class YamlLimitError(ValueError):
    """The document is not valid YAML or breaks a bound; the message is one line."""


class _Merge:
    """The ``<<`` merge key."""


def short(text: Any, limit: int = 40) -> str:
    """Return ``text`` printable on one line, cut to ``limit`` characters."""
    text = str(text)
    if not text.isprintable():
        text = repr(text)[1:-1]
    return text if len(text) <= limit else text[:limit] + '...'


def describe(value: Any) -> str:
    """Name a value for an error message without its whole repr (bounded length)."""
    if isinstance(value, dict):
        return f'a mapping of {len(value)} key(s)'
    if isinstance(value, (list, tuple)):
        return f'a list of {len(value)} item(s)'
    if isinstance(value, str):
        return f"the string '{short(value)}'"
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10 ** 30:
        return f'an integer of {len(str(abs(value)))} digits' if abs(value) < 10 ** 4000 \
            else 'an integer of more than 4000 digits'
    return short(repr(value))


class _Frame:
    __slots__ = ('is_map', 'value', 'path', 'anchor', 'size', 'key', 'merged', 'line')

    def __init__(self, is_map, path, anchor, line):
        self.is_map, self.path, self.anchor, self.line = is_map, path, anchor, line
        self.value = {} if is_map else []
        self.size, self.key, self.merged = 1, None, {}


def _line(event) -> int:
    mark = getattr(event, 'start_mark', None)
    return mark.line + 1 if mark is not None else 0


def load_bounded_yaml(text: str, where: str = 'document') -> Any:
    """
    Return the value of one YAML document, or raise YamlLimitError (one line).

    ``where`` names the document in messages (e.g. the file's path). Mappings become dicts
    with string keys, sequences lists, scalars str / int / float / bool / None; merge keys
    (``<<``) work; aliases share the anchored value.
    """
    loader = _LOADER(text)
    try:
        return _compose(loader, where)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        at = f' (line {mark.line + 1}, column {mark.column + 1})' if mark else ''
        problem = short(exc.problem or exc.context or 'syntax error', 120)
        raise YamlLimitError(f'{where}: not valid YAML: {problem}{at}') from None
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise YamlLimitError(f'{where}: not valid YAML: {short(first, 120)}') from None
    except RecursionError:
        # The pure-Python parser (no libyaml) recurses on nesting.
        raise YamlLimitError(f'{where}: nested too deeply') from None
    finally:
        loader.dispose()


def _compose(loader, where):
    anchors, open_anchors, stack = {}, set(), []
    state = {'count': 0, 'documents': 0, 'root': None}

    def path_of_next():
        if not stack:
            return ''
        top = stack[-1]
        if top.is_map:
            return _join(top.path, top.key) if isinstance(top.key, str) else top.path
        return f'{top.path}[{len(top.value)}]'

    def fail(message, path=None):
        path = path_of_next() if path is None else path
        if len(path) > 80:
            path = path[:80] + '...'
        raise YamlLimitError(f'{path or where}: {message}')

    def charge(size, event):
        state['count'] += size
        if state['count'] > MAX_VALUES:
            fail(f'more than {MAX_VALUES} values (aliases counted expanded; line '
                 f'{_line(event)}): an alias bomb?')

    def add(value, size, event):
        if not stack:
            state['root'] = value
            return
        top = stack[-1]
        top.size += size
        if not top.is_map:
            top.value.append(value)
            return
        if top.key is None:                      # this value is a key
            if value is _Merge:
                top.key = _Merge
            elif isinstance(value, str):
                if value in top.value:
                    fail(f"duplicate key '{short(value)}' (line {_line(event)})",
                         _join(top.path, value))
                top.key = value
            else:
                fail(f'non-string key {describe(value)} (line {_line(event)}); keys are names',
                     top.path)
            return
        key, top.key = top.key, None
        if key is _Merge:
            sources = value if isinstance(value, list) else [value]
            if not all(isinstance(s, dict) for s in sources):
                fail(f'a merge key (<<) takes a mapping or a list of mappings (line '
                     f'{_line(event)})', top.path)
            for s in sources:
                for k, v in s.items():
                    top.merged.setdefault(k, v)
        else:
            top.value[key] = value

    while True:
        event = loader.get_event()
        if isinstance(event, yaml.StreamEndEvent):
            break
        if isinstance(event, yaml.DocumentStartEvent):
            state['documents'] += 1
            if state['documents'] > 1:
                raise YamlLimitError(f'{where}: more than one YAML document (line '
                                     f'{_line(event)})')
            continue
        if isinstance(event, (yaml.StreamStartEvent, yaml.DocumentEndEvent)):
            continue
        if isinstance(event, yaml.AliasEvent):
            if event.anchor in open_anchors:
                fail(f'recursive alias *{short(event.anchor)} (line {_line(event)})')
            if event.anchor not in anchors:
                fail(f'undefined alias *{short(event.anchor)} (line {_line(event)})')
            value, size = anchors[event.anchor]
            charge(size, event)
            add(value, size, event)
        elif isinstance(event, yaml.ScalarEvent):
            charge(1, event)
            value = _scalar(loader, event, fail)
            if event.anchor is not None:
                anchors[event.anchor] = (value, 1)
            add(value, 1, event)
        elif isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
            is_map = isinstance(event, yaml.MappingStartEvent)
            charge(1, event)
            kind = MappingNode if is_map else SequenceNode
            tag = event.tag
            if tag in (None, '!'):
                tag = loader.resolve(kind, None, event.implicit)
            if tag != _TAG + ('map' if is_map else 'seq'):
                fail(f'unsupported YAML tag {_tag_name(tag)} (line {_line(event)})')
            if stack and stack[-1].is_map and stack[-1].key is None:
                fail(f'non-string key (a {"mapping" if is_map else "list"}, line '
                     f'{_line(event)}); keys are names', stack[-1].path)
            if len(stack) >= MAX_DEPTH:
                fail(f'nested more than {MAX_DEPTH} levels deep (line {_line(event)})')
            frame = _Frame(is_map, path_of_next(), event.anchor, _line(event))
            if event.anchor is not None:
                open_anchors.add(event.anchor)
            stack.append(frame)
        elif isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
            frame = stack.pop()
            value = frame.value
            if frame.is_map and frame.merged:
                value = {**frame.merged, **frame.value}   # explicit keys win over merged ones
            if frame.anchor is not None:
                open_anchors.discard(frame.anchor)
                anchors[frame.anchor] = (value, frame.size)
            add(value, frame.size, event)
    return state['root']


def _tag_name(tag):
    return short('!!' + tag[len(_TAG):] if tag.startswith(_TAG) else tag)


def _join(path, key):
    return f'{path}.{short(key)}' if path else short(key)


def _scalar(loader, event, fail) -> Optional[Any]:
    text = event.value
    if len(text) > MAX_SCALAR_CHARS:
        fail(f'a value of {len(text)} characters (at most {MAX_SCALAR_CHARS}; line '
             f'{_line(event)})')
    tag = event.tag
    if tag in (None, '!'):
        tag = loader.resolve(ScalarNode, text, event.implicit)
    if tag == _TAG + 'merge':
        return _Merge
    if tag not in _SCALARS:
        fail(f'unsupported YAML tag {_tag_name(tag)} (line {_line(event)})')
    construct = _SCALARS[tag]
    if construct is None:
        return text
    if tag == _TAG + 'int' and len(text) > MAX_INT_CHARS:
        fail(f'an integer of {len(text)} characters (at most {MAX_INT_CHARS}; line '
             f'{_line(event)})')
    try:
        return construct(_CONSTRUCTOR, ScalarNode(tag, text))
    except (ValueError, TypeError, OverflowError):
        fail(f"'{short(text)}' is not a valid {tag[len(_TAG):]} (line {_line(event)})")


__all__ = ['load_bounded_yaml', 'YamlLimitError', 'describe', 'short', 'MAX_FILE_BYTES',
           'MAX_VALUES', 'MAX_DEPTH']
