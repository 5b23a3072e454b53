"""YAML for files users write: refuses duplicate keys, bounds alias expansion (a "billion
laughs" file is refused before anything walks it), reads ``1e-4`` as a number (YAML 1.2)
and turns integers too long for Python into a value every check refuses. Errors are
ConfigError, one line naming the file (and the line, or the key, where known).

:func:`show` is the short repr every one-line error uses for a value.
"""

from __future__ import annotations

import functools
import math
import reprlib
from pathlib import Path
from typing import Any

from mission.errors import ConfigError

# Integers beyond this cannot be floats exactly; no key of a site file needs more.
MAX_INT = 2 ** 53
_REPR = reprlib.Repr()
_REPR.maxstring, _REPR.maxother, _REPR.maxlist, _REPR.maxdict, _REPR.maxlevel = 60, 60, 6, 4, 3


def show(value: Any) -> str:
    """A short repr for error lines: long strings, lists and integers are cut."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 128:
        return f"<an integer of {int(value.bit_length() * math.log10(2)) + 1} digits>"
    try:
        return _REPR.repr(value)
    except (ValueError, RecursionError):  # ints past Python's str limit, cycles
        return f"<a {type(value).__name__}>"


# A site file has a few hundred nodes, a long inline polygon some tens of thousands.
MAX_YAML_NODES = 200_000


@functools.lru_cache(maxsize=1)
def _yaml_loader():
    """A SafeLoader class: duplicate keys refused, 1e-4 a number, alias expansion bounded."""
    import re

    import yaml

    class SiteLoader(yaml.SafeLoader):
        def get_single_data(self):
            node = self.get_single_node()
            if node is None:
                return None
            _check_expansion(node)
            return self.construct_document(node)

        def construct_mapping(self, node, deep=False):
            if isinstance(node, yaml.MappingNode):
                seen = {}
                for key_node, _ in node.value:
                    if key_node.tag == "tag:yaml.org,2002:merge":
                        continue
                    key = self.construct_object(key_node, deep=True)
                    try:
                        first = seen.get(key)
                    except TypeError:
                        raise yaml.constructor.ConstructorError(
                            None, None, f"a key must be a plain value, not {show(key)}",
                            key_node.start_mark) from None
                    if first is not None:
                        raise yaml.constructor.ConstructorError(
                            None, None, f"duplicate key {show(key)} (first at line {first})",
                            key_node.start_mark)
                    seen[key] = key_node.start_mark.line + 1
            return super().construct_mapping(node, deep)

        def construct_yaml_int(self, node):
            try:
                return super().construct_yaml_int(node)
            except ValueError:  # past Python's 4300-digit limit on int(str): no number
                return TooLongInteger(sum(ch.isdigit() for ch in node.value))

    SiteLoader.add_constructor("tag:yaml.org,2002:int", SiteLoader.construct_yaml_int)
    SiteLoader.add_constructor("tag:yaml.org,2002:map", SiteLoader.construct_yaml_map)
    # YAML 1.2 floats: 1e-4 and 1E5 without a dot or a signed exponent.
    SiteLoader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
        list("-+0123456789"))
    return SiteLoader


class TooLongInteger:
    """An integer of a YAML file too long for Python to read; every check refuses it."""

    def __init__(self, digits: int):
        self.digits = digits

    def __repr__(self) -> str:
        return f"<an integer of {self.digits} digits>"


class AliasBomb(ValueError):
    """YAML whose aliases expand past MAX_YAML_NODES; ``key`` is where."""

    def __init__(self, key: str):
        super().__init__(key)
        self.key = key


def _check_expansion(root) -> None:
    """Refuse a document whose aliases expand to more than MAX_YAML_NODES nodes, naming
    the key (two levels deep) under which the expansion happens. The walk stops at the
    limit, so a "billion laughs" costs no more than a large honest file."""
    import yaml

    count, stack = 0, [(root, "", 0)]
    while stack:
        node, key, depth = stack.pop()
        count += 1
        if count > MAX_YAML_NODES:
            raise AliasBomb(key or "(top level)")
        if isinstance(node, yaml.SequenceNode):
            stack.extend((v, key, depth + 1) for v in node.value)
        elif isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                name = key
                if depth < 2 and isinstance(k, yaml.ScalarNode):
                    name = f"{key}.{k.value}" if key else str(k.value)
                stack.extend(((k, key, depth + 1), (v, name, depth + 1)))


def load_yaml(text: str, path: Path) -> Any:
    """Parse YAML ``text`` with the site loader; ConfigError naming ``path`` otherwise."""
    import yaml

    try:
        return yaml.load(text, Loader=_yaml_loader())  # noqa: S506 (a SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{path}: malformed YAML{where}: {problem}") from None
    except AliasBomb as exc:
        raise ConfigError(f"{path}: {exc.key}: its aliases (*name) expand to more than "
                          f"{MAX_YAML_NODES} values; write the values out") from None
    except RecursionError:
        raise ConfigError(f"{path}: malformed YAML: nested too deeply") from None
