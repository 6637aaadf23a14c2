"""A trained policy served over the network: ``sdp serve --run RUN_DIR`` or ``PolicyServer(policy).serve()``.

One ZeroMQ ROUTER socket (messages: :mod:`sdp.serving.protocol`) serves any number of clients, one request at a
time, in arrival order. The server holds no per-client state: a request carries the whole observation history
``(B, To, ...)`` and gets the whole chunk ``(B, H, A, 13)`` back; the observation and action queues live in the client.

Safe by default: it binds to 127.0.0.1 unless told otherwise; with a token, every request must carry it; a message
over ``max_message_bytes`` is dropped by ZeroMQ before it is read (the connection is closed); a request that is not
valid gets an error reply with the same message the local API raises (the policy's own input checks run on it),
and the server goes on serving. Nothing is ever unpickled.
"""

from __future__ import annotations

import hmac
import logging
import threading
import time
from typing import Any

import numpy as np

from .protocol import (
    DEFAULT_MAX_MESSAGE_BYTES,
    OBS_KEYS,
    OPS,
    ProtocolError,
    decode_array,
    encode_array,
    error_reply,
    pack,
    unpack,
)

__all__ = ["PolicyServer"]

log = logging.getLogger(__name__)


class PolicyServer:
    """Serve ``policy`` (a :class:`~sdp.policies.base.Policy`) on ``tcp://host:port`` (``port`` 0: a free port).

    ``token``: a shared secret every request must carry (compared in constant time); ``max_message_bytes``: the
    largest request accepted. :attr:`endpoint` is the bound address (``tcp://127.0.0.1:PORT``).
    """

    def __init__(self, policy, host: str = "127.0.0.1", port: int = 0, token: str | None = None,
                 max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES):
        import zmq

        self.policy = policy.eval()
        self.token = token
        self.max_message_bytes = int(max_message_bytes)
        self.requests = 0
        self.errors = 0
        self._context = zmq.Context()
        self._socket = self._context.socket(zmq.ROUTER)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.setsockopt(zmq.MAXMSGSIZE, self.max_message_bytes)
        self._socket.bind(f"tcp://{host}:{port}" if port else f"tcp://{host}:*")
        self.endpoint: str = self._socket.getsockopt_string(zmq.LAST_ENDPOINT)

    @property
    def port(self) -> int:
        return int(self.endpoint.rsplit(":", 1)[1])

    def info(self) -> dict[str, Any]:
        """What a client needs to drive the policy: its name, config (``n_obs_steps``, ``horizon``, ...), dtype."""
        p = self.policy
        return {"policy": p.name, "config": p.config.to_dict(), "obs_keys": list(OBS_KEYS),
                "dtype": str(p.dtype).removeprefix("torch."), "device": str(p.device)}

    # ---- one request ------------------------------------------------------------------------------------------------
    def _check_token(self, message: dict[str, Any]) -> None:
        if self.token is None:
            return
        given = message.get("token")
        if not isinstance(given, str) or not hmac.compare_digest(given.encode(), self.token.encode()):
            raise PermissionError("the request's 'token' is missing or wrong")

    def _predict(self, message: dict[str, Any]) -> tuple[dict[str, Any], float]:
        import torch

        obs_map = message.get("obs")
        if not isinstance(obs_map, dict):
            raise ProtocolError(f"'obs': expected a map of arrays with keys {list(OBS_KEYS)}, found "
                                f"{type(obs_map).__name__}")
        unknown = sorted(set(obs_map) - set(OBS_KEYS))
        if unknown:
            raise ProtocolError(f"'obs': unknown keys {unknown}; expected {list(OBS_KEYS)}")
        device = self.policy.device
        obs = {k: torch.from_numpy(decode_array(v, f"obs.{k}")).to(device) for k, v in obs_map.items()}
        noise = message.get("initial_noise")
        if noise is not None:
            noise = torch.from_numpy(decode_array(noise, "initial_noise")).to(device)
        seed, generator = message.get("seed"), None
        if seed is not None:
            if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
                raise ProtocolError(f"'seed': expected a non-negative int, found {seed!r}")
            generator = torch.Generator(device=device).manual_seed(seed)
        t0 = time.perf_counter()
        with torch.no_grad():
            action = self.policy.predict_action(obs, initial_noise=noise, generator=generator)["action"]
        action = action.detach().to("cpu").numpy()
        return {"action": encode_array(np.asarray(action))}, time.perf_counter() - t0

    def handle(self, payload: bytes) -> bytes:
        """The reply to one request (an error reply for anything that fails; never raises)."""
        t0 = time.perf_counter()
        request_id = None
        self.requests += 1
        try:
            message = unpack(payload, self.max_message_bytes)
            request_id = message.get("id")
            self._check_token(message)
            op = message.get("op")
            if op not in OPS:
                raise ProtocolError(f"'op' must be one of {list(OPS)}, found {op!r}")
            infer_s = 0.0
            if op == "ping":
                result: dict[str, Any] = {}
            elif op == "info":
                result = self.info()
            else:
                result, infer_s = self._predict(message)
            return pack({"id": request_id, "ok": True, "result": result,
                         "timing": {"infer_s": infer_s, "server_s": time.perf_counter() - t0}})
        except Exception as e:  # every failure becomes an error reply; the server keeps serving
            self.errors += 1
            log.info("request %s refused: %s: %s", request_id, type(e).__name__, e)
            return error_reply(request_id, e)

    # ---- the loop ---------------------------------------------------------------------------------------------------
    def serve(self, stop: threading.Event | None = None, max_requests: int | None = None,
              poll_ms: int = 100) -> None:
        """Answer requests until ``stop`` is set or ``max_requests`` were answered (both None: until interrupted)."""
        import zmq

        poller = zmq.Poller()
        poller.register(self._socket, zmq.POLLIN)
        answered = 0
        while (stop is None or not stop.is_set()) and (max_requests is None or answered < max_requests):
            if not poller.poll(poll_ms):
                continue
            frames = self._socket.recv_multipart()
            if len(frames) != 2:  # a DEALER client sends [payload]; ROUTER prepends the peer's identity
                reply = error_reply(None, ProtocolError(f"a request is one frame, found {len(frames) - 1}"))
            else:
                reply = self.handle(frames[1])
            self._socket.send_multipart([frames[0], reply])
            answered += 1

    def close(self) -> None:
        self._socket.close(0)
        self._context.term()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
