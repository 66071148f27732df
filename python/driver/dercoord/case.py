"""Cases: the JSON document of docs/case_format.md, loaded, checked and saved.

The C++ reader is the one validator of the format: ``Case`` hands the document's text to
``_core.case_problems``, which reads it as ``dercoord_cli`` and ``_core.CaseHandle.from_json`` do
and lists every problem with its JSON path (``households[12].ev.s_kva: must be finite and > 0``),
not only the first. This module keeps loading, saving (atomic) and the error message.

``case_schema.json`` (JSON Schema draft 2020-12) is the published description of the format for
editors and study files; it is not consulted when a case is loaded (tests/python/
test_case_schema.py checks that it accepts every case the reader accepts).

Topology problems (loops, islands) are ``TopologyError`` and raised by ``Case.handle``, which
builds the network; every other problem is an ``InputError`` raised when the case is made.

Examples
--------
>>> case = Case.from_dict({"format": "dercoord-case", "version": 1,
...                        "nodes": [{"id": 0, "vn_kv": 0.4}], "slack": {"node": 0}})
>>> case.data["slack"]
{'node': 0}
>>> try:
...     validate_case_dict({"format": "dercoord-case", "version": 1,
...                         "nodes": [{"id": 0, "vn_kv": "0.4"}], "slack": {"node": 0}})
... except InputError as e:
...     print(e.path, "|", e)
nodes[0].vn_kv | nodes[0].vn_kv: expected a number, got string
"""
from __future__ import annotations

import copy
import functools
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator, List, Tuple, Union

from dercoord import _core
from dercoord.errors import InputError

__all__ = ["CASE_FORMAT", "CASE_VERSION", "Case", "FrozenDict", "FrozenList", "case_problems",
           "case_schema", "parse_case_text", "validate_case_dict"]

CASE_FORMAT = "dercoord-case"
CASE_VERSION = 1

Problem = Tuple[str, str]  # (JSON path, reason)

_MAX_LISTED = 5  # problems quoted in one message after the first


def _input_error(problems: List[Problem]) -> InputError:
    """One InputError for the first problem; the rest are listed and kept in ``.problems``."""
    path, reason = problems[0]
    message = f"{path}: {reason}"
    rest = problems[1:]
    if rest:
        listed = "; ".join(f"{p}: {r}" for p, r in rest[:_MAX_LISTED])
        more = "; ..." if len(rest) > _MAX_LISTED else ""
        message += f" (and {len(rest)} more: {listed}{more})"
    err = InputError(message)
    err.path = path
    err.reason = reason
    err.problems = list(problems)
    return err


@functools.lru_cache(maxsize=1)
def _schema_text() -> str:
    return Path(__file__).with_name("case_schema.json").read_text(encoding="utf-8")


def case_schema() -> dict:
    """The case format as JSON Schema (draft 2020-12); a fresh copy each call."""
    return json.loads(_schema_text())


def _path_text(parts: List[Union[str, int]]) -> str:
    """``["households", 12, "ev"]`` -> ``"households[12].ev"``, as the C++ reader writes it."""
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out = f"{out}.{p}" if out else str(p)
    return out or "<root>"


def _non_finite(value: Any, parts: List[Union[str, int]]) -> Iterator[Problem]:
    """NaN / inf in a dict: JSON text cannot carry them to the reader, so they are named here."""
    if isinstance(value, float) and not math.isfinite(value):
        yield _path_text(parts), "must be a finite number"
    elif isinstance(value, dict):
        for k, v in value.items():
            yield from _non_finite(v, parts + [k])
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _non_finite(v, parts + [i])


def _document_text(d: Any) -> str:
    """`d` as JSON text for the reader; InputError when it cannot be written as JSON."""
    try:
        return json.dumps(d, allow_nan=False)
    except (TypeError, ValueError) as e:
        problems = list(_non_finite(d, []))
        raise _input_error(problems or [("<root>", f"not a JSON document: {e}")]) from None


def _text_problems(text: Union[str, bytes], source: str = "<input>") -> List[Problem]:
    """The reader's input problems; topology problems are left to ``Case.handle``."""
    return [(path, reason) for path, reason, kind in _core.case_problems(text, source)
            if kind == "input"]


def case_problems(d: Any) -> List[Problem]:
    """Every input problem of a case document (a dict) as (JSON path, reason); empty when valid."""
    try:
        return _text_problems(_document_text(d))
    except InputError as e:
        return e.problems


def validate_case_dict(d: Any) -> None:
    """Raise ``InputError`` naming the first problem's path (``.path``) when `d` is not a valid case.

    All problems found are in the error's ``.problems`` list and quoted in its message.
    """
    problems = case_problems(d)
    if problems:
        raise _input_error(problems)


def _checked_text(text: Union[str, bytes], source: str) -> dict:
    """The document of a checked case text (raises ``InputError`` listing every problem)."""
    problems = _text_problems(text, source)
    if problems:
        raise _input_error(problems)
    return json.loads(text)  # the reader accepted it: no NaN, no duplicate keys, valid UTF-8


def parse_case_text(text: str, source: str = "<input>") -> "Case":
    """A case from JSON text; syntax errors name `source` with line and column."""
    return Case._of_checked(_checked_text(text, source))


_READ_ONLY = ("Case.data is read-only (the case's C++ network and its results are built from "
              "it): make a changed case with case.with_changes(key=value, ...) or "
              "Case.from_dict(d) of a copy (copy.deepcopy(case.data) is a plain, mutable dict)")


def _refuse(self, *args, **kwargs):
    raise TypeError(_READ_ONLY)


class _Frozen:
    """Copies of a frozen container: ``copy.copy`` a plain top level, ``copy.deepcopy`` and
    pickling plain (mutable) containers all the way down."""

    __slots__ = ()
    _plain: type = object

    def __copy__(self):
        return self._plain(self)

    def __deepcopy__(self, memo):
        return _thawed(self)

    def __reduce__(self):
        return (self._plain, (_thawed(self),))


class FrozenDict(_Frozen, dict):
    """A ``dict`` that refuses every change (``TypeError``); ``Case.data`` and its objects.

    Reading works as for a dict (it is one: ``json.dumps``, ``dict(...)``, ``==``, jsonschema);
    ``copy.deepcopy`` gives plain, mutable dicts and lists, ``copy.copy`` / ``dict(...)`` a
    plain top level with read-only values.
    """

    __slots__ = ()
    _plain = dict
    __setitem__ = __delitem__ = __ior__ = _refuse
    clear = pop = popitem = setdefault = update = _refuse


class FrozenList(_Frozen, list):
    """A ``list`` that refuses every change (``TypeError``); the arrays of ``Case.data``."""

    __slots__ = ()
    _plain = list
    __setitem__ = __delitem__ = __iadd__ = __imul__ = _refuse
    append = extend = insert = pop = remove = clear = sort = reverse = _refuse


def _frozen(value: Any) -> Any:
    """A deep, read-only copy of a JSON document (objects and arrays; scalars are immutable)."""
    if isinstance(value, dict):
        return FrozenDict((k, _frozen(v)) for k, v in value.items())
    if isinstance(value, (list, tuple)):
        return FrozenList(_frozen(v) for v in value)
    return value


def _thawed(value: Any) -> Any:
    """A deep, plain (mutable) copy of a document."""
    if isinstance(value, dict):
        return {k: _thawed(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_thawed(v) for v in value]
    return value


class Case:
    """A validated case document (docs/case_format.md).

    Build it with ``Case.from_dict(d)`` (validates and copies `d`), ``Case.load(path)`` or
    ``parse_case_text(text)``. ``data`` is the document itself, as written (defaults are not
    filled in), and read-only in fact (``FrozenDict`` / ``FrozenList``: a change raises
    ``TypeError``): ``handle`` and every result built from the case use it, so a changed
    document must be a new ``Case``: ``case.with_changes(limits={...})`` or
    ``Case.from_dict(d)`` of an edited ``copy.deepcopy(case.data)``.
    """

    __slots__ = ("_data", "_handle")

    def __init__(self, data: dict):
        validate_case_dict(data)
        self._data = _frozen(data)
        self._handle = None

    @classmethod
    def _of_checked(cls, data: dict) -> "Case":
        case = cls.__new__(cls)
        case._data, case._handle = _frozen(data), None
        return case

    def with_changes(self, **top_level) -> "Case":
        """A new, validated case: this document with the given top-level keys replaced (a value
        of None removes the key), e.g. ``case.with_changes(limits={"v_max_pu": 1.08})``."""
        d = _thawed(self._data)
        for key, value in top_level.items():
            if value is None:
                d.pop(key, None)
            else:
                d[key] = _thawed(value)
        return Case.from_dict(d)

    @classmethod
    def from_dict(cls, d: dict) -> "Case":
        """Validate `d` (``InputError`` naming the field path) and keep a copy of it."""
        return cls(d)

    @classmethod
    def load(cls, path: Union[str, os.PathLike]) -> "Case":
        """Read a case file; errors name the file (open, syntax) or the field path."""
        source = os.fspath(path)
        try:
            # The C++ reader's file read: the input size cap, and /dev/zero refused at once.
            raw = _core.read_input_file(source)
        except InputError as e:
            text, prefix = str(e), f"{e.path}: "
            raise _input_error([(e.path, text[len(prefix):] if text.startswith(prefix) else text)]) from None
        return cls._of_checked(_checked_text(raw, source))

    @property
    def data(self) -> dict:
        """The case document: a read-only dict (``FrozenDict``; see the class docstring)."""
        return self._data

    def to_json(self) -> str:
        """The document as JSON text (2-space indent, trailing newline)."""
        return json.dumps(self._data, indent=2, allow_nan=False) + "\n"

    def save(self, path: Union[str, os.PathLike]) -> None:
        """Write the case to `path` atomically: a temporary file in the same directory is
        renamed over `path`, so readers see the old file or the complete new one."""
        target = Path(os.fspath(path))
        text = self.to_json()
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            # mkstemp creates the file 0600; give it the mode a plain open() would.
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)
            os.replace(tmp, target)
        except BaseException:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            raise

    @property
    def handle(self):
        """The C++ case (``dercoord._core.CaseHandle``), built on first use.

        Building the network also checks the topology (``TopologyError``).
        """
        if self._handle is None:
            self._handle = _core.CaseHandle.from_json(json.dumps(self._data, allow_nan=False))
        return self._handle

    def __repr__(self) -> str:
        d = self._data
        return (f"Case(name={d.get('name', '')!r}, nodes={len(d['nodes'])}, "
                f"lines={len(d.get('lines', []))}, transformers={len(d.get('transformers', []))}, "
                f"households={len(d.get('households', []))})")
