"""Strict JSON reading for what arrives from outside: any bytes → a value or problems.

The plan codec (:mod:`planner.plan`) and the message codec (:mod:`drivers.messages`) read
untrusted payloads through :func:`parse`, which never raises and never does unbounded work
before it has checked the bounds:

1. **size** first (``max_bytes``): nothing longer is even decoded as text;
2. **UTF-8**;
3. **nesting depth** (``max_depth``), counted on the text with the strings taken out, so
   a 1,000-deep ``[[[[…`` is refused before a recursive parser sees it;
4. the parse itself (the standard library's C scanner) with **duplicate keys refused**
   (``{"cmd": "stop", "cmd": "start"}`` is not "the last one wins"), the non-JSON
   constants ``NaN``/``Infinity`` (and ``1e999``) read as non-finite floats, so that the
   caller's field rules refuse them naming the field, and **integers longer than 30
   digits** refused (they are no physical value here, and Python's own limit would raise).

Every refusal is a :class:`~gaits.errors.Problem` (field ``$``: the whole payload).
"""

from __future__ import annotations

import json
import re
from typing import Any

from gaits.errors import Problem, json_value

#: digits an integer may have (a 64-bit integer has at most 20)
MAX_INT_DIGITS = 30
_SPECIAL = re.compile(rb'[\[\]{}"\\]')


class _Refused(Exception):
    def __init__(self, problem: Problem) -> None:
        self.problem = problem


def _pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _Refused(Problem("$", k, f"key {k!r} appears more than once in one "
                                           "object (duplicate keys are refused)"))
        out[k] = v
    return out


def _int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise _Refused(Problem("$", f"an integer of {len(text.lstrip('-'))} digits",
                               f"integers may have at most {MAX_INT_DIGITS} digits"))
    return int(text)


_DECODER = json.JSONDecoder(object_pairs_hook=_pairs, parse_constant=float, parse_int=_int)


def depth(data: bytes) -> int:
    """The deepest nesting of arrays and objects in the JSON text ``data`` (brackets inside
    strings do not count). One pass over the special characters only (brackets, quotes,
    backslashes): linear in the length whatever the text, never recursive."""
    depth_now = deepest = 0
    in_string = False
    skip_to = -1  # the character after a backslash inside a string is escaped
    for m in _SPECIAL.finditer(data):
        i = m.start()
        if i < skip_to:
            continue
        c = data[i]
        if in_string:
            if c == 0x5C:  # backslash
                skip_to = i + 2
            elif c == 0x22:  # closing quote
                in_string = False
        elif c == 0x22:
            in_string = True
        elif c in (0x5B, 0x7B):  # [ {
            depth_now += 1
            deepest = max(deepest, depth_now)
        elif c in (0x5D, 0x7D):  # ] }
            depth_now -= 1
    return deepest


def parse(data: bytes | bytearray | memoryview | str, *, max_bytes: int,
          max_depth: int) -> tuple[Any, list[Problem]]:
    """``(value, [])`` for a JSON text within the bounds, else ``(None, problems)``.

    Never raises (an unexpected failure of the parser is itself a problem).
    """
    n = len(data) if not isinstance(data, memoryview) else data.nbytes
    if n > max_bytes:  # before any copy or decoding (a str has at least len() bytes)
        return None, [Problem("$", f"{n} {'characters' if isinstance(data, str) else 'bytes'}",
                              f"must be at most {max_bytes} bytes")]
    try:
        raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    except UnicodeEncodeError as exc:
        return None, [Problem("$", None, f"not UTF-8 ({exc.reason})")]
    if len(raw) > max_bytes:
        return None, [Problem("$", f"{len(raw)} bytes", f"must be at most {max_bytes} bytes")]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        return None, [Problem("$", json_value(raw[max(exc.start - 20, 0):exc.start + 20]),
                              f"not UTF-8 at byte {exc.start} ({exc.reason})")]
    d = depth(raw)
    if d > max_depth:
        return None, [Problem("$", f"nesting depth {d}",
                              f"arrays and objects may nest at most {max_depth} deep")]
    try:
        return _DECODER.decode(text), []
    except _Refused as exc:
        return None, [exc.problem]
    except json.JSONDecodeError as exc:
        return None, [Problem("$", json_value(text[max(exc.pos - 20, 0):exc.pos + 20]),
                              f"not valid JSON: {exc.msg} at line {exc.lineno} column "
                              f"{exc.colno}")]
    except (ValueError, RecursionError, MemoryError) as exc:  # any parser limit
        return None, [Problem("$", None, f"not valid JSON: {type(exc).__name__}: {exc}")]
