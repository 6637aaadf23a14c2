"""The wire format between :class:`~sdp_client.client.PolicyClient` and :class:`~sdp.serving.server.PolicyServer`.

One message is one ZeroMQ frame holding one msgpack map; arrays travel as maps with an explicit header, never pickled::

    request   {"v": 1, "id": 7, "op": "predict", "token": "..." | None,
               "obs": {"point_cloud": ARRAY, "ee_pos": ARRAY, "ee_rot": ARRAY, "gripper": ARRAY},
               "initial_noise": ARRAY | None, "seed": int | None}
              {"v": 1, "id": 8, "op": "info" | "ping", "token": ...}
    reply     {"v": 1, "id": 7, "ok": True, "result": {"action": ARRAY}, "timing": {"infer_s": ..., "server_s": ...}}
              {"v": 1, "id": 7 | None, "ok": False, "kind": "ValueError", "error": "message"}
    ARRAY     {"nd": True, "dtype": "float32", "shape": [B, To, N, 6], "data": <little-endian C-order bytes>}

Decoding checks everything before it builds an array: the map's keys, a known dtype, a shape of at most
:data:`MAX_NDIM` non-negative ints, and a data length that matches the shape. A violation raises
:class:`ProtocolError` naming the key, what was expected and what was found. This module needs NumPy and msgpack only
(no torch), so that a robot computer can import the client alone.
"""

from __future__ import annotations

import math
from typing import Any

import msgpack
import numpy as np

from .keys import OBS_KEYS

__all__ = ["VERSION", "OPS", "OBS_KEYS", "DTYPES", "MAX_NDIM", "DEFAULT_MAX_MESSAGE_BYTES", "MAX_ERROR_CHARS",
           "ProtocolError", "RemoteError", "encode_array", "decode_array", "pack", "unpack", "error_text",
           "error_reply"]

VERSION = 1
OPS = ("info", "ping", "predict")
DTYPES = ("float16", "float32", "float64", "int32", "int64", "uint8", "bool")
MAX_NDIM = 8
DEFAULT_MAX_MESSAGE_BYTES = 64 * 2**20  # far above a batch of 32 histories of two 1024-point clouds
MAX_ERROR_CHARS = 1000  # an error reply's text, at most
MAX_REPLY_ITEMS = 4096  # entries of one map or list in a reply (info carries the policy's config)


class ProtocolError(ValueError):
    """A message that does not follow the wire format (the server answers it with an error reply)."""


class RemoteError(RuntimeError):
    """The server answered with an error: ``kind`` is the exception's type there, the message is the server's."""

    def __init__(self, kind: str, message: str):
        super().__init__(f"{kind}: {message}")
        self.kind = kind
        self.message = message


def encode_array(a: np.ndarray) -> dict[str, Any]:
    """An array as a header map (dtype, shape) and its little-endian C-order bytes."""
    a = np.asarray(a)
    if a.dtype.name not in DTYPES:
        raise ProtocolError(f"array dtype must be one of {DTYPES}, got {a.dtype.name}")
    a = np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<"))
    return {"nd": True, "dtype": a.dtype.name, "shape": list(a.shape), "data": a.tobytes()}


def decode_array(obj: Any, key: str) -> np.ndarray:
    """The array of a header map from :func:`encode_array`; ``key`` names it in errors. The result is writeable."""
    if not isinstance(obj, dict) or obj.get("nd") is not True:
        raise ProtocolError(f"{key!r}: expected an array map {{'nd', 'dtype', 'shape', 'data'}}, found "
                            f"{type(obj).__name__}")
    extra = sorted(set(obj) - {"nd", "dtype", "shape", "data"})
    if extra:
        raise ProtocolError(f"{key!r}: unknown array fields {extra}")
    dtype, shape, data = obj.get("dtype"), obj.get("shape"), obj.get("data")
    if dtype not in DTYPES:
        raise ProtocolError(f"{key!r}: dtype must be one of {DTYPES}, found {dtype!r}")
    if not isinstance(shape, list) or len(shape) > MAX_NDIM or \
            not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in shape):
        raise ProtocolError(f"{key!r}: shape must be a list of at most {MAX_NDIM} non-negative ints, found {shape!r}")
    if not isinstance(data, bytes):
        raise ProtocolError(f"{key!r}: data must be bytes, found {type(data).__name__}")
    itemsize = np.dtype(dtype).itemsize
    expected = math.prod(shape) * itemsize
    if len(data) != expected:
        raise ProtocolError(f"{key!r}: shape {tuple(shape)} of {dtype} needs {expected} bytes, found {len(data)}")
    return np.frombuffer(data, dtype=np.dtype(dtype).newbyteorder("<")).reshape(shape).astype(dtype, copy=True)


def pack(message: dict[str, Any]) -> bytes:
    """One message as msgpack bytes (arrays must already be encoded)."""
    return msgpack.packb({"v": VERSION, **message}, use_bin_type=True)


def unpack(payload: bytes, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES) -> dict[str, Any]:
    """A message map from msgpack bytes; raises :class:`ProtocolError` for anything else (garbage, a wrong version,
    trailing bytes, a message over ``max_bytes``). The client reads replies with it; the server reads requests with
    the stricter :func:`sdp.serving.bounded.read_request` (depth and lengths bounded, the token checked first)."""
    if len(payload) > max_bytes:
        raise ProtocolError(f"message of {len(payload)} bytes is over the limit of {max_bytes}")
    try:
        message = msgpack.unpackb(payload, raw=False, strict_map_key=True, use_list=True, max_str_len=max_bytes,
                                  max_bin_len=max_bytes, max_array_len=MAX_REPLY_ITEMS, max_map_len=MAX_REPLY_ITEMS,
                                  max_ext_len=0)
    except Exception as e:  # msgpack raises several types for malformed input (ExtraData, ValueError, ...)
        raise ProtocolError(f"not a msgpack message ({type(e).__name__}: {e})") from None
    if not isinstance(message, dict):
        raise ProtocolError(f"a message must be a map, found {type(message).__name__}")
    v = message.get("v")
    if type(v) is not int or v != VERSION:
        raise ProtocolError(f"protocol version must be {VERSION} (an int), found {str(v)[:40]!r}")
    return message


def error_text(error: BaseException, limit: int = MAX_ERROR_CHARS) -> str:
    """``error``'s message, cut to ``limit`` characters (messages can quote a request)."""
    message = str(error.args[0]) if isinstance(error, KeyError) and error.args else str(error)
    return message if len(message) <= limit else f"{message[:limit]}... ({len(message) - limit} more characters)"


def error_reply(request_id: Any, error: BaseException) -> bytes:
    """The error reply for ``error``: its type name and message (at most :data:`MAX_ERROR_CHARS` characters); the
    request's id is echoed only where it is an int."""
    rid = request_id if type(request_id) is int else None
    return pack({"id": rid, "ok": False, "kind": type(error).__name__, "error": error_text(error)})
