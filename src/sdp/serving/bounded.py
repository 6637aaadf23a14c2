"""Bounded decoding of msgpack messages: what a request may cost the server is fixed before any of it is built.

msgpack's own decoder builds whatever a message describes: a message of one-byte empty maps becomes one Python dict
per byte, some sixty times the message's size, before any check can run. :class:`BoundedReader` walks a message object
by object instead, peeking at each object's type byte (the msgpack format: <https://github.com/msgpack/msgpack/blob/master/spec.md>)
and checking, before the object is built, the nesting depth, every map's and array's length and every string's and
byte string's length (:class:`Bounds`). A message's decoded size is then a small multiple of its own size.

:func:`read_request` reads a request in two passes, so that the token is checked before anything large is decoded:
pass one decodes the small top-level fields (``v``, ``id``, ``op``, ``token``, ``seed``) and only locates the bodies
(``obs``, ``initial_noise``, ``guide``) by skipping them (a skip builds nothing); pass two (:meth:`Request.body`,
called after the caller's checks) decodes a body. Every violation raises
:class:`~sdp_client.protocol.ProtocolError` naming the field, the bound and what was found; attacker-chosen text
in a message is shortened (:func:`short`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import msgpack

from sdp_client.protocol import MAX_NDIM, VERSION, ProtocolError

__all__ = ["Bounds", "REQUEST_BOUNDS", "REQUEST_KEYS", "MAX_ID", "BoundedReader", "Request",
           "read_request", "short"]

REQUEST_KEYS = ("v", "id", "op", "token", "obs", "initial_noise", "seed", "guide")
"""Every key a request may carry (:mod:`sdp_client.protocol`)."""
_BODIES = ("obs", "initial_noise", "guide")
MAX_ID = 2**63 - 1
"""Request ids are ints in ``[0, MAX_ID]``; anything else is refused and never echoed back."""


@dataclasses.dataclass(frozen=True)
class Bounds:
    """Limits of one decoding.

    Attributes:
        max_depth: nesting of maps and arrays (a top-level map is depth 1).
        max_items: entries of one map or array.
        max_str: characters (UTF-8 bytes) of one string.
        max_bin: bytes of one byte string (array data).
    """

    max_depth: int
    max_items: int
    max_str: int
    max_bin: int


REQUEST_BOUNDS = Bounds(max_depth=4, max_items=max(len(REQUEST_KEYS), MAX_NDIM), max_str=1024, max_bin=2**40)
"""A request: top map -> ``obs`` (or ``guide``) map -> array map -> ``shape`` list is depth 4; a map has at most one
entry per known key; strings (keys, op, dtype, token) are short. ``max_bin`` is the message size limit, applied by
the caller."""

# msgpack type bytes (spec): which first bytes start a map, an array, a string, a byte string or an extension
_MAP = {0xDE, 0xDF} | set(range(0x80, 0x90))
_ARRAY = {0xDC, 0xDD} | set(range(0x90, 0xA0))
_STR = {0xD9, 0xDA, 0xDB} | set(range(0xA0, 0xC0))
_BIN = {0xC4, 0xC5, 0xC6}
_EXT = {0xC7, 0xC8, 0xC9, 0xD4, 0xD5, 0xD6, 0xD7, 0xD8}


def short(value: Any, limit: int = 40) -> str:
    """``repr(value)`` cut to ``limit`` characters (attacker-chosen text in error messages and logs)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def _q(where: str) -> str:
    """A field path for a message: ``'obs.ee_pos'``; the whole message unquoted."""
    return where if where == "the message" else f"'{where}'"


def _a(kind: str) -> str:
    return f"an {kind}" if kind[0] in "aeiou" else f"a {kind}"


def _name(key: str) -> str:
    """A map key as a path element: itself when short and printable, else shortened."""
    return key if len(key) <= 24 and key.isprintable() else short(key, 24)


def kind_of(first_byte: int) -> str:
    """The msgpack type a first byte starts: map, array, str, bin, ext, invalid (0xc1, never used) or scalar."""
    if first_byte == 0xC1:
        return "invalid"
    for name, firsts in (("map", _MAP), ("array", _ARRAY), ("str", _STR), ("bin", _BIN), ("ext", _EXT)):
        if first_byte in firsts:
            return name
    return "scalar"


class BoundedReader:
    """Objects of ``payload`` (bytes or a memoryview) one at a time, each checked against ``bounds`` before it is
    built."""

    def __init__(self, payload: bytes | memoryview, bounds: Bounds):
        self.payload = memoryview(payload)
        self.bounds = bounds
        self._u = msgpack.Unpacker(raw=False, strict_map_key=True, use_list=True,
                                   max_buffer_size=max(1, len(self.payload)), max_str_len=bounds.max_str,
                                   max_bin_len=bounds.max_bin, max_array_len=bounds.max_items,
                                   max_map_len=bounds.max_items, max_ext_len=0)
        self._u.feed(self.payload)

    def tell(self) -> int:
        return self._u.tell()

    def at_end(self) -> bool:
        return self._u.tell() >= len(self.payload)

    def kind(self, where: str) -> str:
        """The type of the next object, without reading it."""
        if self.at_end():
            raise ProtocolError(f"{_q(where)}: the message ends before its value")
        kind = kind_of(self.payload[self._u.tell()])
        if kind == "invalid":
            raise ProtocolError(f"{_q(where)}: not a msgpack message (byte 0xc1 at offset {self._u.tell()})")
        return kind

    def _call(self, where: str, fn):
        try:
            return fn()
        except ProtocolError:
            raise
        except Exception as e:  # msgpack raises ValueError (bounds), ExtraData, FormatError, StackError, OutOfData ...
            raise ProtocolError(f"{_q(where)}: not a msgpack message within the limits ({type(e).__name__}: "
                                f"{short(str(e), 120)})") from None

    def skip(self, where: str) -> None:
        """Pass over the next object (nothing is built; msgpack's own stack bounds its depth)."""
        self._call(where, self._u.skip)

    def header(self, kind: str, where: str) -> int:
        """Read the header of the next object, a ``map`` or an ``array``: its entry count, within the bounds."""
        found = self.kind(where)
        if found != kind:
            raise ProtocolError(f"{_q(where)}: expected {_a(kind)}, found {_a(found)}")
        n = self._call(where, self._u.read_map_header if kind == "map" else self._u.read_array_header)
        if n > self.bounds.max_items:
            raise ProtocolError(f"{_q(where)}: {_a(kind)} of {n} entries; at most {self.bounds.max_items}")
        return n

    def key(self, where: str) -> str:
        """The next map key (a string within the bounds)."""
        if self.kind(where) != "str":
            raise ProtocolError(f"{_q(where)}: map keys must be strings")
        return self._call(where, self._u.unpack)

    def value(self, where: str, depth: int = 0) -> Any:
        """The next object, decoded with every container, string and byte string checked first; ``depth`` is the
        nesting of the container it sits in."""
        kind = self.kind(where)
        if kind in ("map", "array"):
            if depth >= self.bounds.max_depth:
                raise ProtocolError(f"{_q(where)}: nested deeper than {self.bounds.max_depth} levels")
            n = self.header(kind, where)
            if kind == "array":
                return [self.value(f"{where}[{i}]", depth + 1) for i in range(n)]
            out: dict[str, Any] = {}
            for _ in range(n):
                key = self.key(where)
                if key in out:
                    raise ProtocolError(f"{_q(where)}: key {short(key)} appears twice")
                out[key] = self.value(f"{where}.{_name(key)}" if where else _name(key), depth + 1)
            return out
        if kind == "ext":
            raise ProtocolError(f"{_q(where)}: msgpack extension types are not part of the protocol")
        return self._call(where, self._u.unpack)  # a scalar, or a string / byte string within the bounds


@dataclasses.dataclass
class Request:
    """A request after pass one: its small fields decoded and checked for type, its bodies located (not decoded)."""

    id: int | None
    op: Any
    token: Any
    seed: Any
    _payload: memoryview
    _spans: dict[str, tuple[int, int]]

    def body(self, key: str) -> Any:
        """Pass two: body ``key`` (``obs``, ``initial_noise`` or ``guide``) decoded under :data:`REQUEST_BOUNDS`, or
        None."""
        span = self._spans.get(key)
        if span is None:
            return None
        reader = BoundedReader(self._payload[span[0]:span[1]], REQUEST_BOUNDS)
        return reader.value(key, depth=1)


def read_request(payload: bytes, max_bytes: int) -> Request:
    """Pass one over a request (see the module docstring): the size, the map of known keys, the version, the id's
    type and the small fields' types; the bodies are skipped."""
    if len(payload) > max_bytes:
        raise ProtocolError(f"message of {len(payload)} bytes is over the limit of {max_bytes}")
    reader = BoundedReader(payload, REQUEST_BOUNDS)
    kind = reader.kind("the message")
    if kind != "map":
        raise ProtocolError(f"a message must be a map, found {_a(kind)}")
    n = reader.header("map", "the message")
    if n > len(REQUEST_KEYS):
        raise ProtocolError(f"a request has at most {len(REQUEST_KEYS)} keys ({list(REQUEST_KEYS)}), found {n}")
    small: dict[str, Any] = {}
    spans: dict[str, tuple[int, int]] = {}
    for _ in range(n):
        key = reader.key("the message")
        if key not in REQUEST_KEYS:
            raise ProtocolError(f"unknown request key {short(key)}; expected some of {list(REQUEST_KEYS)}")
        if key in small or key in spans:
            raise ProtocolError(f"request key {key!r} appears twice")
        if key in _BODIES:
            start = reader.tell()
            reader.skip(key)
            spans[key] = (start, reader.tell())
        else:
            kind = reader.kind(key)
            if kind in ("map", "array", "bin"):
                raise ProtocolError(f"{key!r} must be a single value, found {_a(kind)}")
            small[key] = reader.value(key, depth=1)
    if not reader.at_end():
        raise ProtocolError(f"not a msgpack message ({len(payload) - reader.tell()} bytes after the message)")
    v = small.get("v")
    if type(v) is not int or v != VERSION:
        raise ProtocolError(f"protocol version must be {VERSION} (an int), found {short(v)}")
    rid = small.get("id")
    if rid is not None and (type(rid) is not int or not 0 <= rid <= MAX_ID):
        raise ProtocolError(f"'id' must be an int in [0, {MAX_ID}] or absent, found {short(rid)}")
    return Request(id=rid, op=small.get("op"), token=small.get("token"), seed=small.get("seed"),
                   _payload=memoryview(payload), _spans=spans)
