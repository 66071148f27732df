"""Cases: the JSON document of docs/case_format.md, checked in Python before C++ sees it.

The C++ reader (``dercoord_cli``, ``_core.CaseHandle.from_json``) is the authority and checks
everything. This module is the friendly early check for cases built in Python (importers,
scenarios): it reports the same JSON paths (``households[12].ev.s_kva: must be finite and > 0``)
and the same reasons where it can, without a round trip through C++.

What is checked where here:

- ``case_schema.json`` (JSON Schema draft 2020-12): presence, JSON types, unknown keys (a key
  named ``meta`` is allowed in every object), single-field ranges, defaults (``default``);
- this module: ``format``/``version`` first, non-finite floats, duplicate keys and syntax when
  reading text, unique ids, node references, and the cross-field rules the schema cannot say
  (p <= s, p^2 + q^2 <= s^2, vkr <= vk, r and x not both 0, v_min < v_max, t <= t_max);
- C++ only: the topology (loops, islands), raised as ``TopologyError`` by ``Case.handle``.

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
import re
import tempfile
from pathlib import Path
from typing import Any, Iterator, List, Optional, Sequence, Tuple, Union

import jsonschema

from dercoord.errors import InputError

__all__ = ["CASE_FORMAT", "CASE_VERSION", "Case", "case_problems", "case_schema", "parse_case_text",
           "validate_case_dict"]

CASE_FORMAT = "dercoord-case"
CASE_VERSION = 1

PathParts = Sequence[Union[str, int]]
Problem = Tuple[str, str]  # (JSON path, reason)

_INT_LIMITS = {-(2**63), 2**63 - 1, -(2**31), 2**31 - 1}
_MAX_LISTED = 5  # problems quoted in one message after the first


# ----------------------------------------------------------------------------------------------
# Paths and errors


def _format_path(parts: PathParts) -> str:
    """``["households", 12, "ev", "s_kva"]`` -> ``"households[12].ev.s_kva"``, as C++ writes it."""
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out = f"{out}.{p}" if out else str(p)
    return out or "<root>"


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


def _json_type(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):  # before int: bool is an int in Python, not in JSON
        return "boolean"
    if isinstance(value, (int, float)):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)):
        return "array"
    if isinstance(value, dict):
        return "object"
    return type(value).__name__


def _number_text(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e16 else repr(float(x))


# ----------------------------------------------------------------------------------------------
# The schema


@functools.lru_cache(maxsize=1)
def _schema_text() -> str:
    return Path(__file__).with_name("case_schema.json").read_text(encoding="utf-8")


def case_schema() -> dict:
    """The case format as JSON Schema (draft 2020-12); a fresh copy each call."""
    return json.loads(_schema_text())


@functools.lru_cache(maxsize=1)
def _validator() -> jsonschema.Draft202012Validator:
    schema = case_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def _defaults(definition: str) -> dict:
    """Default field values of one object of the schema (``$defs`` name or top-level key)."""
    schema = _validator().schema
    node = schema["$defs"].get(definition) or schema["properties"][definition]
    return {k: v["default"] for k, v in node["properties"].items() if "default" in v}


def _range_reason(error: jsonschema.ValidationError) -> str:
    """The reason C++ gives for a value outside its range."""
    schema, value = error.schema, error.instance
    if error.validator_value in _INT_LIMITS:
        return "integer out of range"
    lo_open = schema.get("exclusiveMinimum")
    lo = schema.get("minimum") if lo_open is None else lo_open
    hi = schema.get("maximum")
    if lo in _INT_LIMITS:
        lo = None
    if hi in _INT_LIMITS:
        hi = None
    if lo is not None and hi is not None:
        if lo_open is not None:
            return f"must be in ({_number_text(lo)}, {_number_text(hi)}]"
        return f"must be within [{_number_text(lo)}, {_number_text(hi)}], got {_number_text(value)}"
    finite = "" if schema.get("type") == "integer" else "finite and "
    if lo is not None:
        return f"must be {finite}{'>' if lo_open is not None else '>='} {_number_text(lo)}"
    return error.message


def _type_reason(error: jsonschema.ValidationError) -> str:
    wanted = error.validator_value
    article = "an" if wanted in ("integer", "object", "array") else "a"
    got = error.instance
    if wanted == "integer" and _json_type(got) == "number":
        return f"expected an integer, got {json.dumps(got)}"
    return f"expected {article} {wanted}, got {_json_type(got)}"


def _schema_problems(d: dict) -> Iterator[Problem]:
    """Translate jsonschema's errors into (path, reason) in the C++ reader's words."""
    for error in _validator().iter_errors(d):
        parts = list(error.absolute_path)
        kind = error.validator
        if kind == "required":
            for key in error.validator_value:
                if key not in error.instance:
                    yield _format_path(parts + [key]), "required field missing"
        elif kind == "additionalProperties":
            known = error.schema.get("properties", {})
            for key in error.instance:
                if key not in known:
                    yield _format_path(parts + [key]), "unknown field"
        elif kind == "type":
            yield _format_path(parts), _type_reason(error)
        elif kind == "minItems" and parts == ["nodes"]:
            yield "nodes", "the network has no nodes"
        elif kind in ("minimum", "exclusiveMinimum", "maximum", "exclusiveMaximum"):
            yield _format_path(parts), _range_reason(error)
        else:
            yield _format_path(parts), error.message


# ----------------------------------------------------------------------------------------------
# Checks outside the schema


def _format_and_version_problem(d: Any) -> Optional[Problem]:
    """Checked first, as in C++: another kind of document would otherwise show as many errors."""
    if not isinstance(d, dict):
        return "<root>", f"expected an object, got {_json_type(d)}"
    if "format" not in d:
        return "format", "required field missing"
    if not isinstance(d["format"], str):
        return "format", f"expected a string, got {_json_type(d['format'])}"
    if d["format"] != CASE_FORMAT:
        return "format", f'must be "{CASE_FORMAT}", got {json.dumps(d["format"])}'
    if "version" not in d:
        return "version", "required field missing"
    v = d["version"]
    if _json_type(v) != "number":
        return "version", f"expected an integer, got {_json_type(v)}"
    if not float(v).is_integer():
        return "version", f"expected an integer, got {json.dumps(v)}"
    if v != CASE_VERSION:
        return "version", f"unsupported version {int(v)} (this reader supports {CASE_VERSION})"
    return None


def _non_finite(value: Any, parts: List[Union[str, int]]) -> Iterator[Problem]:
    """Python floats can be NaN/inf; JSON numbers cannot."""
    if isinstance(value, float) and not math.isfinite(value):
        yield _format_path(parts), "must be a finite number"
    elif isinstance(value, dict):
        for k, v in value.items():
            yield from _non_finite(v, parts + [k])
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _non_finite(v, parts + [i])


def _unique_ids(rows: list, table: str) -> Iterator[Problem]:
    seen: dict = {}
    for i, row in enumerate(rows):
        first = seen.setdefault(row["id"], i)
        if first != i:
            yield f"{table}[{i}].id", f"duplicate id {int(row['id'])} (also {table}[{first}])"


def _node_ref(nodes: dict, node_id: Any, path: str) -> Iterator[Problem]:
    if node_id not in nodes:
        yield path, f"unknown node id {int(node_id)}"


def _line_problems(i: int, line: dict, nodes: dict) -> Iterator[Problem]:
    path = f"lines[{i}]"
    refs = list(_node_ref(nodes, line["from_node"], f"{path}.from_node"))
    refs += _node_ref(nodes, line["to_node"], f"{path}.to_node")
    yield from refs
    if line["r_ohm"] == 0 and line["x_ohm"] == 0:
        yield f"{path}.r_ohm", ("r_ohm and x_ohm are both 0 (a zero-impedance branch): fuse the "
                                "two nodes instead")
    if line["from_node"] == line["to_node"]:
        yield f"{path}.to_node", "equals from_node (a self-loop)"
    elif not refs and nodes[line["from_node"]] != nodes[line["to_node"]]:
        a, b = nodes[line["from_node"]], nodes[line["to_node"]]
        yield path, f"connects nodes of different nominal voltage ({a} and {b} kV)"


def _transformer_problems(i: int, t: dict, nodes: dict) -> Iterator[Problem]:
    path = f"transformers[{i}]"
    yield from _node_ref(nodes, t["hv_node"], f"{path}.hv_node")
    yield from _node_ref(nodes, t["lv_node"], f"{path}.lv_node")
    if t["vkr_percent"] > t["vk_percent"]:
        yield f"{path}.vkr_percent", "must be <= vk_percent"
    if t["hv_node"] == t["lv_node"]:
        yield f"{path}.lv_node", "equals hv_node (a self-loop)"


def _rating_problems(dev: dict, path: str, p_key: str, s_key: str, q_key: Optional[str],
                     defaults: dict, what: str) -> Iterator[Problem]:
    """0 <= p <= s and, with a reactive set-point, p^2 + q^2 <= s^2 (the C++ tolerance)."""
    s = dev.get(s_key, defaults.get(s_key))
    p = dev.get(p_key, defaults.get(p_key, 0.0))
    if s is None:
        return
    if p > s:
        yield f"{path}.{p_key}", f"must be within [0, {_number_text(s)}] ({what}), got {_number_text(p)}"
    elif q_key is not None and math.hypot(p, dev.get(q_key, 0.0)) > s * (1.0 + 1e-9):
        yield f"{path}.{q_key}", f"{p_key} and {q_key} exceed the rating {s_key}"


def _household_problems(i: int, h: dict, nodes: dict) -> Iterator[Problem]:
    path = f"households[{i}]"
    yield from _node_ref(nodes, h["node"], f"{path}.node")
    if "pv" in h:
        yield from _rating_problems(h["pv"], f"{path}.pv", "p_fore_kw", "s_kva", "q_sched_kvar",
                                    _defaults("pv"), "0 to the inverter rating s_kva")
    if "ev" in h:
        yield from _rating_problems(h["ev"], f"{path}.ev", "p_sched_kw", "s_kva", "q_sched_kvar",
                                    _defaults("ev"), "0 to the charger rating s_kva")
    if "hp" in h:
        yield from _rating_problems(h["hp"], f"{path}.hp", "p_set_kw", "p_max_kw", None,
                                    _defaults("hp"), "0 to the capacity p_max_kw")


def _section_problems(d: dict) -> Iterator[Problem]:
    limits = {**_defaults("limits"), **d.get("limits", {})}
    if limits["v_min_pu"] >= limits["v_max_pu"]:
        yield "limits.v_min_pu", (f"must be < v_max_pu ({_number_text(limits['v_min_pu'])} >= "
                                  f"{_number_text(limits['v_max_pu'])})")
    step = {**_defaults("step"), **d.get("step", {})}
    if not 1 <= step["t"] <= step["t_max"]:
        yield "step.t", f"must be within 1..t_max ({int(step['t_max'])}), got {int(step['t'])}"


def _cross_field_problems(d: dict) -> Iterator[Problem]:
    """Rules between fields; `d` has passed the schema, so every field has its type."""
    yield from _unique_ids(d["nodes"], "nodes")
    nodes = {n["id"]: n["vn_kv"] for n in d["nodes"]}
    yield from _node_ref(nodes, d["slack"]["node"], "slack.node")
    lines, transformers = d.get("lines", []), d.get("transformers", [])
    households = d.get("households", [])
    yield from _unique_ids(lines, "lines")  # lines and transformers: separate id spaces
    for i, line in enumerate(lines):
        yield from _line_problems(i, line, nodes)
    yield from _unique_ids(transformers, "transformers")
    for i, t in enumerate(transformers):
        yield from _transformer_problems(i, t, nodes)
    yield from _unique_ids(households, "households")
    for i, h in enumerate(households):
        yield from _household_problems(i, h, nodes)
    yield from _section_problems(d)


def _unique(problems: Iterator[Problem]) -> List[Problem]:
    return list(dict.fromkeys(problems))


def case_problems(d: Any) -> List[Problem]:
    """Every problem of a case document as (JSON path, reason); empty when it is valid.

    Stops early where later checks would only repeat an earlier problem: a bad ``format`` or
    ``version``, non-finite numbers, then schema problems each hide the checks after them.
    """
    first = _format_and_version_problem(d)
    if first is not None:
        return [first]
    for stage in (_non_finite(d, []), _schema_problems(d), _cross_field_problems(d)):
        problems = _unique(stage)
        if problems:
            return problems
    return []


def validate_case_dict(d: Any) -> None:
    """Raise ``InputError`` naming the first problem's path (``.path``) when `d` is not a valid case.

    All problems found are in the error's ``.problems`` list and quoted in its message.
    """
    problems = case_problems(d)
    if problems:
        raise _input_error(problems)


# ----------------------------------------------------------------------------------------------
# Reading JSON text. Python's json accepts NaN/Infinity, turns 1e999 into inf and keeps the last
# of duplicate keys; the C++ reader rejects all three, so this reader does too.


class _NotJson(Exception):
    """A literal JSON does not allow; `token` is its text."""

    def __init__(self, token: str, reason: str):
        super().__init__(reason)
        self.token, self.reason = token, reason


class _ObjectWithDuplicates(dict):
    """A parsed object that had repeated keys (listed in `duplicates`)."""

    duplicates: List[str]


def _object_hook(pairs: List[Tuple[str, Any]]) -> dict:
    d: dict = {}
    duplicates = []
    for key, value in pairs:
        if key in d:
            duplicates.append(key)
        d[key] = value
    if not duplicates:
        return d
    out = _ObjectWithDuplicates(d)
    out.duplicates = duplicates
    return out


def _reject_constant(name: str) -> Any:
    raise _NotJson(name, f"{name} is not valid JSON (numbers must be finite)")


def _finite_float(text: str) -> float:
    x = float(text)
    if math.isinf(x):
        raise _NotJson(text, f"number overflow parsing '{text}' (numbers must be finite)")
    return x


# Strings (skipped whole) and bare tokens outside strings.
_TOKEN = re.compile(r'"(?:[^"\\]|\\.)*"|[^\s"{}\[\],:]+')


def _position(text: str, token: str) -> Tuple[int, int]:
    """Line and column (1-based) of the first bare `token` of `text`."""
    for m in _TOKEN.finditer(text):
        if m.group() == token:
            start = m.start()
            return text.count("\n", 0, start) + 1, start - (text.rfind("\n", 0, start) + 1) + 1
    return 0, 0


def _first_duplicate_key(value: Any, parts: List[Union[str, int]]) -> Optional[str]:
    if isinstance(value, _ObjectWithDuplicates):
        return _format_path(parts + [value.duplicates[0]])
    children = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for k, v in children:
        found = _first_duplicate_key(v, parts + [k])
        if found:
            return found
    return None


#: Deepest nesting of arrays and objects a case document may have (as the C++ reader).
MAX_JSON_NESTING = 64


def _nesting_depth(value: Any) -> int:
    """Depth of nested lists/dicts, without recursion (a hostile document may be deep)."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            children = item.values()
        elif isinstance(item, list):
            children = item
        else:
            continue
        deepest = max(deepest, depth + 1)
        if deepest > MAX_JSON_NESTING:
            return deepest
        stack.extend((child, depth + 1) for child in children)
    return deepest


def _parse_json(text: str, source: str) -> Any:
    too_deep = f"nested deeper than {MAX_JSON_NESTING} levels (a case needs at most 5)"
    try:
        value = json.loads(text, object_pairs_hook=_object_hook, parse_constant=_reject_constant,
                           parse_float=_finite_float)
    except RecursionError:
        raise _input_error([(source, too_deep)]) from None
    except json.JSONDecodeError as e:
        raise _input_error([(source, f"parse error at line {e.lineno}, column {e.colno}: {e.msg}")]) from None
    except _NotJson as e:
        line, column = _position(text, e.token)
        raise _input_error([(source, f"parse error at line {line}, column {column}: {e.reason}")]) from None
    if _nesting_depth(value) > MAX_JSON_NESTING:
        raise _input_error([(source, too_deep)])
    duplicate = _first_duplicate_key(value, [])
    if duplicate:
        raise _input_error([(duplicate, "duplicate key")])
    return value


def parse_case_text(text: str, source: str = "<input>") -> "Case":
    """A case from JSON text; syntax errors name `source` with line and column."""
    return Case(_parse_json(text, source))


# ----------------------------------------------------------------------------------------------
# The case


class Case:
    """A validated case document (docs/case_format.md).

    Build it with ``Case.from_dict(d)`` (validates and copies `d`), ``Case.load(path)`` or
    ``parse_case_text(text)``. ``data`` is the document itself, as written (defaults are not
    filled in); treat it as read-only: ``handle`` is built from it once. To change a case, copy
    ``data``, edit the copy and make a new ``Case``.
    """

    __slots__ = ("_data", "_handle")

    def __init__(self, data: dict):
        validate_case_dict(data)
        self._data = copy.deepcopy(data)
        self._handle = None

    @classmethod
    def from_dict(cls, d: dict) -> "Case":
        """Validate `d` (``InputError`` naming the field path) and keep a copy of it."""
        return cls(d)

    @classmethod
    def load(cls, path: Union[str, os.PathLike]) -> "Case":
        """Read a case file; errors name the file (open, syntax) or the field path."""
        source = os.fspath(path)
        try:
            raw = Path(source).read_bytes()
        except OSError as e:
            raise _input_error([(source, f"cannot open file: {e.strerror or e}")]) from None
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise _input_error([(source, f"parse error: not UTF-8 text ({e.reason} at byte {e.start})")]) from None
        return cls(_parse_json(text, source))

    @property
    def data(self) -> dict:
        """The case document (a dict)."""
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

        C++ validates again, and also checks the topology (``TopologyError``).
        """
        if self._handle is None:
            from dercoord import _core

            self._handle = _core.CaseHandle.from_json(json.dumps(self._data, allow_nan=False))
        return self._handle

    def __repr__(self) -> str:
        d = self._data
        return (f"Case(name={d.get('name', '')!r}, nodes={len(d['nodes'])}, "
                f"lines={len(d.get('lines', []))}, transformers={len(d.get('transformers', []))}, "
                f"households={len(d.get('households', []))})")
