"""Hostile-input guards shared by every reader and writer of lmnav (issue 23; docs/security.md).

Nothing read from a file or the command line runs as code:

* :func:`parse_number` evaluates the arithmetic that configs may write in number fields
  (``pi - 0.2``, ``180/3.5``, ``-pi``, ``2**-3``) by walking the ``ast`` of the string and
  accepting only numeric literals, the name ``pi``, unary ``+``/``-``, binary ``+ - * /`` and a
  bounded ``**``, with bounds on the length, the depth, the exponent and every intermediate
  magnitude. No ``eval``, no names other than ``pi``, no attributes, calls or subscripts.
* :func:`load_yaml_text` / :func:`load_yaml_file` parse YAML with PyYAML's safe constructors
  (plain data only) plus: no aliases (anchors are fine, ``*ref`` is refused: no alias bombs),
  duplicate keys refused with their key path, a nesting bound, a size bound checked before the
  file is read, and every parser/constructor error turned into one :class:`InputError` line.
* :func:`safe_name` / :func:`out_file` make file names from config-defined names (conditions)
  that cannot leave the output directory.

This module needs only the standard library and PyYAML, so that ``lmnav.config`` can use it.
"""

from __future__ import annotations

import ast
import math
import os
import re
from pathlib import Path

import yaml

__all__ = [
    "InputError",
    "parse_number",
    "load_yaml_text",
    "load_yaml_file",
    "check_file_size",
    "safe_name",
    "out_file",
    "MAX_CONFIG_BYTES",
    "MAX_EXPR_CHARS",
]

MAX_CONFIG_BYTES = 1 << 20  # 1 MiB: the shipped configs are ~3 KB
MAX_EXPR_CHARS = 200  # a number expression in a config (``-pi - 0.2``: 9 characters)
MAX_EXPR_DEPTH = 20  # nesting of the expression tree
MAX_EXPONENT = 64.0  # |b| in a ** b
MAX_MAGNITUDE = 1e300  # every intermediate result
MAX_YAML_DEPTH = 32  # nesting of mappings / lists (the configs use 3-4)


class InputError(ValueError):
    """Refused input; the message names the place (key path or file) and the reason."""


# --------------------------------------------------------------------------------------------
# Whitelisted arithmetic
# --------------------------------------------------------------------------------------------

_NAMES = {"pi": math.pi}
_BINOPS = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b,
           ast.Mult: lambda a, b: a * b, ast.Div: lambda a, b: a / b}


class _Refused(Exception):
    pass


def _eval_node(node, depth: int) -> float:
    if depth > MAX_EXPR_DEPTH:
        raise _Refused(f"nested deeper than {MAX_EXPR_DEPTH} levels")
    if isinstance(node, ast.Expression):
        return _eval_node(node.body, depth + 1)
    if isinstance(node, ast.Constant):
        v = node.value
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise _Refused(f"{type(v).__name__} literal {v!r} is not a real number")
        if isinstance(v, int) and abs(v) > MAX_MAGNITUDE:
            raise _Refused("a literal exceeds 1e300")
        out = float(v)
    elif isinstance(node, ast.Name):
        if node.id not in _NAMES:
            raise _Refused(f"unknown name {node.id!r} (only pi)")
        out = _NAMES[node.id]
    elif isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.UAdd, ast.USub)):
        x = _eval_node(node.operand, depth + 1)
        out = -x if isinstance(node.op, ast.USub) else x
    elif isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        a, b = _eval_node(node.left, depth + 1), _eval_node(node.right, depth + 1)
        if isinstance(node.op, ast.Div) and b == 0.0:
            raise _Refused("division by zero")
        out = _BINOPS[type(node.op)](a, b)
    elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
        a, b = _eval_node(node.left, depth + 1), _eval_node(node.right, depth + 1)
        if abs(b) > MAX_EXPONENT:
            raise _Refused(f"exponent {b:g} is beyond +-{MAX_EXPONENT:g}")
        if a == 0.0 and b < 0:
            raise _Refused("zero to a negative power")
        if a < 0 and not float(b).is_integer():
            raise _Refused("a negative number to a fractional power is not real")
        try:
            out = math.pow(a, b)
        except (OverflowError, ValueError):
            raise _Refused("the power overflows") from None
    else:
        raise _Refused(f"{type(node).__name__} is not allowed (numbers, pi, + - * / ** and parentheses only)")
    if not math.isfinite(out) or abs(out) > MAX_MAGNITUDE:
        raise _Refused("an intermediate result exceeds 1e300")
    return out


def parse_number(text: str, where: str = "value") -> float:
    """The value of a number expression such as ``-pi - 0.2`` or ``180/3.5`` (see the module doc).

    Case and spaces are ignored (``PI``). Raises :class:`InputError` naming ``where``."""
    if not isinstance(text, str):
        raise InputError(f"{where}: expected a number expression, got {type(text).__name__}")
    s = text.strip().lower()
    if len(s) > MAX_EXPR_CHARS:
        raise InputError(f"{where}: number expression longer than {MAX_EXPR_CHARS} characters")
    if not s:
        raise InputError(f"{where}: expected a number, got {text!r}")
    if not re.fullmatch(r"[0-9a-z_.+\-*/() \t]*", s):
        raise InputError(f"{where}: expected a number, got {text!r} (allowed: numbers, pi, + - * / ** ( ))")
    try:
        tree = ast.parse(s, mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        raise InputError(f"{where}: expected a number, got {text!r}") from None
    try:
        return _eval_node(tree, 0)
    except _Refused as e:
        raise InputError(f"{where}: expected a number, got {text!r} ({e})") from None


# --------------------------------------------------------------------------------------------
# YAML
# --------------------------------------------------------------------------------------------


def _mark(node_or_event) -> str:
    m = getattr(node_or_event, "start_mark", None)
    return f" (line {m.line + 1})" if m is not None else ""


class SafeLoader(yaml.SafeLoader):
    """yaml.SafeLoader without aliases, with a nesting bound and with duplicate keys refused."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            ev = self.peek_event()
            raise InputError(f"alias *{ev.anchor}{_mark(ev)}: YAML aliases are not allowed (write the value out)")
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise InputError(f"nesting deeper than {MAX_YAML_DEPTH} levels{_mark(self.peek_event())}")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            self.flatten_mapping(node)  # '<<' merge keys (need aliases, so in practice refused above)
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    hash(key)
                except TypeError:
                    raise InputError(f"unhashable mapping key{_mark(key_node)}") from None
                if key in seen:
                    raise InputError(f"{self._key_path(node, key)}: duplicate key{_mark(key_node)}")
                seen.add(key)
        return super().construct_mapping(node, deep=deep)

    def _key_path(self, node, key) -> str:
        """Dotted path of ``key`` in the mapping ``node`` (found from the document root)."""
        path = _find_path(getattr(self, "_root", None), node)
        return ".".join([*path, str(key)]) if path is not None else str(key)

    def compose_document(self):
        node = super().compose_document()
        self._root = node
        return node


def _find_path(root, target, prefix=()):
    if root is target:
        return list(prefix)
    if isinstance(root, yaml.MappingNode):
        for k, v in root.value:
            got = _find_path(v, target, (*prefix, str(getattr(k, "value", "?"))))
            if got is not None:
                return got
    elif isinstance(root, yaml.SequenceNode):
        for i, v in enumerate(root.value):
            got = _find_path(v, target, (*prefix[:-1], f"{prefix[-1]}[{i}]") if prefix else (f"[{i}]",))
            if got is not None:
                return got
    return None


def load_yaml_text(text: str, source: str = "input"):
    """Plain data (dicts, lists, str, int, float, bool, None) from YAML text; :class:`InputError`
    naming ``source`` on anything refused or malformed."""
    if len(text) > MAX_CONFIG_BYTES:
        raise InputError(f"{source}: larger than {MAX_CONFIG_BYTES} bytes")
    loader = None
    try:
        loader = SafeLoader(text)  # the reader already refuses control characters here
        return loader.get_single_data()
    except InputError as e:
        raise InputError(f"{source}: {e}") from None
    except yaml.YAMLError as e:
        raise InputError(f"{source} is not valid YAML: {' '.join(str(e).split())}") from None
    except (ValueError, TypeError, OverflowError, RecursionError, MemoryError) as e:
        # e.g. an integer literal beyond Python's digit limit, a timestamp out of range
        raise InputError(f"{source}: cannot read a value: {type(e).__name__}: {' '.join(str(e).split())[:200]}") from None
    finally:
        if loader is not None:
            loader.dispose()


def check_file_size(path: Path, limit: int, what: str = "file") -> int:
    """The size of ``path``; :class:`InputError` if it is not a regular file or exceeds ``limit``."""
    try:
        st = os.stat(path)
    except OSError as e:
        raise InputError(f"{what}: cannot read {str(path)!r}: {e.strerror}") from None
    import stat

    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"{what}: {str(path)!r} is a directory, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{what}: {str(path)!r} is not a regular file")
    if st.st_size > limit:
        raise InputError(f"{what}: {str(path)!r} is {st.st_size} bytes, more than the limit of {limit}")
    return st.st_size


def load_yaml_file(path, what: str = "config", limit: int = MAX_CONFIG_BYTES):
    """:func:`load_yaml_text` of a file whose size is checked before it is read."""
    path = Path(path)
    check_file_size(path, limit, what)
    try:
        with open(path, "rb") as f:
            raw = f.read(limit + 1)
    except OSError as e:
        raise InputError(f"{what}: cannot read {str(path)!r}: {e.strerror}") from None
    if len(raw) > limit:
        raise InputError(f"{what}: {str(path)!r} is larger than the limit of {limit} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"{what}: {path.name} is not UTF-8 text (byte {e.start})") from None
    return load_yaml_text(text, f"{what}: {path.name}")


# --------------------------------------------------------------------------------------------
# Output names
# --------------------------------------------------------------------------------------------


def safe_name(name) -> str:
    """A file-name component from a config-defined name (a condition): letters, digits, '.', '_'
    and '-' only, no leading dot, at most 100 characters, so that no config can make lmnav write
    outside the output directory given on the command line."""
    out = re.sub(r"[^A-Za-z0-9_.-]", "_", str(name)).lstrip(".")[:100]
    return out or "_"


def out_file(directory, name: str) -> Path:
    """``directory / safe_name(name)``: THE way every CLI names a file built from config-defined
    text (conditions, keys); asserts the result stays inside ``directory``."""
    d = Path(directory)
    p = d / safe_name(name)
    if p.resolve().parent != d.resolve():  # cannot happen with safe_name; kept as the invariant
        raise InputError(f"output name {name!r} leaves {d}")
    return p
