"""The robot side of ``sdp serve``: :class:`PolicyClient`, NumPy in and NumPy out, without torch.

``predict_action(obs)`` sends one observation history ``(B, To, ...)`` and returns the chunk ``(B, H, A, 13)``
(world frame, the layout of docs/interfaces.md). ``select_action(obs_step)`` is the control-step API of the local
policy (:meth:`sdp.policies.base.Policy.select_action`: the client keeps the observation and action queues), in one
of two modes:

- synchronous: when the action queue is empty, send the history and wait for the next chunk (the robot waits);
- asynchronous (``asynchronous=True``): when ``threshold`` actions or fewer are left, send the current history and
  go on executing the queue; when the chunk arrives, the actions the robot executed since that observation are
  skipped and the rest of the chunk's executed part (indices ``To-1 .. To-1+n_action_steps-1``, as in synchronous
  mode) replaces the queue. The robot waits only if the queue runs dry first; a chunk that arrives after its
  executed part has passed is not used (a fresh one is requested and waited for).

Why only the executed part: the later actions of a chunk are predictions further from their observation, and
executing them measurably lowers success (docs/deployment.md).

Real-time chunking (``guide="guided"`` or ``"replace"``, either mode): every request after an episode's first carries
the previous chunk re-indexed to the new request's steps and its soft mask (:func:`sdp_client.chunking.aligned_plan`):
the past steps and the actions still queued (which the robot executes while the server samples) frozen, the rest of the
previous chunk's horizon decaying. The server samples the new chunk consistently with it
(:mod:`sdp.policies.guidance`), so the switch to a new chunk continues the motion instead of jumping to another
sample.

Timeline of an asynchronous switch (``To = 2``, ``n_action_steps = 8``, ``threshold = 4``)::

    step s:    4 actions left -> request with observations o[s-1], o[s]; execute the old a[s]
    step s+3:  the chunk c arrives (c[To-1] is the action for step s) -> the queue becomes c[To-1+3 : To-1+8]

Errors: a refused request raises :class:`~sdp_client.protocol.RemoteError` with the server's message (the same
message the local API raises); no reply within ``timeout_s`` raises ``TimeoutError``.
"""

from __future__ import annotations

import concurrent.futures
import itertools
import threading
import time
from collections import deque
from typing import Any

import numpy as np

from .chunking import aligned_plan
from .protocol import (
    DEFAULT_MAX_MESSAGE_BYTES,
    OBS_KEYS,
    ProtocolError,
    RemoteError,
    decode_array,
    encode_array,
    pack,
    unpack,
)

__all__ = ["PolicyClient", "RemoteError"]


class PolicyClient:
    """A client of one policy server at ``tcp://host:port``.

    Args:
        token: the server's shared token, if it has one.
        timeout_s: the longest wait for one reply.
        max_message_bytes: the largest request sent and reply accepted.
        asynchronous: how :meth:`select_action` fetches chunks (see the module docstring).
        threshold: asynchronous mode: request the next chunk when this many actions or fewer are left in the
            queue (default: ``n_action_steps // 2``; about the inference latency in control steps is best).
        guide: real-time chunking by ``"guided"`` (the published guidance, one backward pass per denoising step on
            the server) or ``"replace"`` (inpainting without the backward pass); None: independent chunks.
        guide_max_weight: the guidance clip of ``"guided"``.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 5555, token: str | None = None, timeout_s: float = 30.0,
                 max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES, asynchronous: bool = False,
                 threshold: int | None = None, guide: str | None = None, guide_max_weight: float = 5.0):
        if guide not in (None, "guided", "replace"):
            raise ValueError(f"guide must be None, 'guided' or 'replace', got {guide!r}")
        self.endpoint = f"tcp://{host}:{port}"
        self.token = token
        self.timeout_s = float(timeout_s)
        self.max_message_bytes = int(max_message_bytes)
        self.asynchronous = bool(asynchronous)
        self._threshold = threshold
        self._ids = itertools.count(1)
        self._local = threading.local()
        self._sockets: list[Any] = []
        # one worker thread owns the socket (ZeroMQ sockets are not thread-safe) and runs every request in order
        self._worker = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="sdp-client")
        self._info: dict[str, Any] | None = None
        self.last_timing: dict[str, float] = {}
        self.stats = {"chunks": 0, "waits": 0, "wait_s": 0.0, "stale": 0}
        self._obs: deque[dict[str, np.ndarray]] = deque()
        self._queue: deque[np.ndarray] = deque()
        self._pending: concurrent.futures.Future | None = None
        self._pending_step = 0
        self._step = 0
        self._noise_seed: int | None = None
        self.guide = guide
        self.guide_max_weight = float(guide_max_weight)
        self._chunk: np.ndarray | None = None  # the chunk in use (B, H, A, 13) and the step it was requested at
        self._chunk_step = 0

    # ---- transport (runs in the worker thread) ----------------------------------------------------------------------
    def _socket(self):
        sock = getattr(self._local, "socket", None)
        if sock is None:
            import zmq

            sock = zmq.Context.instance().socket(zmq.DEALER)
            sock.setsockopt(zmq.LINGER, 0)
            sock.setsockopt(zmq.MAXMSGSIZE, self.max_message_bytes)
            sock.connect(self.endpoint)
            self._local.socket = sock
            self._sockets.append(sock)
        return sock

    def _roundtrip(self, message: dict[str, Any]) -> dict[str, Any]:
        request_id = next(self._ids)
        payload = pack({"id": request_id, "token": self.token, **message})
        if len(payload) > self.max_message_bytes:
            raise ProtocolError(f"request of {len(payload)} bytes is over the limit of {self.max_message_bytes}")
        sock = self._socket()
        t0 = time.perf_counter()
        sock.send(payload)
        deadline = t0 + self.timeout_s
        while True:
            left = deadline - time.perf_counter()
            if left <= 0 or not sock.poll(max(1, int(1000 * left))):
                raise TimeoutError(f"no reply from {self.endpoint} within {self.timeout_s:g} s")
            reply = unpack(sock.recv(), self.max_message_bytes)
            if reply.get("id") in (request_id, None):  # other ids: late replies to requests that timed out
                break
        round_trip = time.perf_counter() - t0
        if not reply.get("ok"):
            raise RemoteError(str(reply.get("kind")), str(reply.get("error")))
        self.last_timing = {**reply.get("timing", {}), "round_trip_s": round_trip}
        return reply["result"]

    def _submit(self, message: dict[str, Any]) -> concurrent.futures.Future:
        return self._worker.submit(self._roundtrip, message)

    def request(self, message: dict[str, Any]) -> dict[str, Any]:
        """Send one request map (``op`` and its fields) and return the reply's ``result``."""
        return self._submit(message).result()

    # ---- the API ----------------------------------------------------------------------------------------------------
    def ping(self) -> float:
        """Round-trip time of an empty request, in seconds."""
        self.request({"op": "ping"})
        return self.last_timing["round_trip_s"]

    @property
    def info(self) -> dict[str, Any]:
        """The served policy's name, config (``n_obs_steps``, ``horizon``, ``n_action_steps``, ...) and dtype."""
        if self._info is None:
            self._info = self.request({"op": "info"})
        return self._info

    @property
    def config(self) -> dict[str, Any]:
        return self.info["config"]

    @property
    def threshold(self) -> int:
        n = int(self.config["n_action_steps"])
        return n // 2 if self._threshold is None else int(self._threshold)

    @staticmethod
    def _predict_message(obs: dict[str, Any], initial_noise: Any = None, seed: int | None = None,
                         guide: dict[str, Any] | None = None) -> dict[str, Any]:
        message: dict[str, Any] = {"op": "predict", "obs": {k: encode_array(np.asarray(v)) for k, v in obs.items()}}
        if initial_noise is not None:
            message["initial_noise"] = encode_array(np.asarray(initial_noise))
        if seed is not None:
            message["seed"] = int(seed)
        if guide is not None:
            message["guide"] = {**guide, "actions": encode_array(np.asarray(guide["actions"])),
                                "weights": encode_array(np.asarray(guide["weights"]))}
        return message

    def predict_action(self, obs: dict[str, Any], initial_noise: Any = None, seed: int | None = None,
                       guide: dict[str, Any] | None = None) -> dict[str, np.ndarray]:
        """``{"action": (B, H, A, 13)}`` for observation histories ``obs`` (keys of ``OBS_KEYS``, each ``(B, To,
        ...)``); ``initial_noise`` ``(B, H, A, 13)`` or ``seed`` fix the sampler's noise on the server. ``guide``:
        ``{"actions": (B, H, A, 13), "weights": (H,), "method": ..., "max_weight": ...}``, a previous plan to agree
        with (:class:`sdp.policies.guidance.PrefixGuide`; :func:`sdp_client.chunking.aligned_plan` builds one)."""
        result = self.request(self._predict_message(obs, initial_noise, seed, guide))
        return {"action": decode_array(result["action"], "action")}

    def reset(self, noise_seed: int | None = None) -> None:
        """Clear the observation and action queues (call at the start of every episode). ``noise_seed``: sample
        every chunk of this episode from the same initial noise (the server seeds its generator with it), so that
        consecutive chunks tend to agree on one mode of a multimodal policy."""
        self._noise_seed = noise_seed
        self._obs.clear()
        self._queue.clear()
        self._pending = None  # a chunk still on its way belongs to the old episode: dropped when it arrives
        self._step = 0
        self._chunk = None

    def select_action(self, obs_step: dict[str, Any]) -> np.ndarray:
        """One control step: push ``obs_step`` (keys of ``OBS_KEYS`` without the ``To`` axis), return ``(B, A, 13)``."""
        missing = [k for k in OBS_KEYS if k not in obs_step]
        if missing:
            raise KeyError(f"select_action: observation is missing keys {missing}; expected {list(OBS_KEYS)}")
        to = int(self.config["n_obs_steps"])
        if self._obs.maxlen != to:
            self._obs = deque(self._obs, maxlen=to)
        self._obs.append({k: np.asarray(obs_step[k]) for k in OBS_KEYS})
        while len(self._obs) < to:  # episode start: repeat the first observation
            self._obs.appendleft(self._obs[0])
        if self.asynchronous:
            self._refill_asynchronously()
        elif not self._queue:
            self._wait_for(self._request_chunk())
        self._step += 1
        return self._queue.popleft()

    # ---- the queues -------------------------------------------------------------------------------------------------
    def _request_chunk(self) -> tuple[concurrent.futures.Future, int]:
        history = {k: np.stack([o[k] for o in self._obs], axis=1) for k in OBS_KEYS}
        guide = None
        if self.guide is not None and self._chunk is not None:
            plan, weights = aligned_plan(self._chunk, self._chunk_step, self._step, int(self.config["n_obs_steps"]),
                                         committed=len(self._queue))
            guide = {"actions": plan, "weights": weights, "method": self.guide, "max_weight": self.guide_max_weight}
        message = self._predict_message(history, seed=self._noise_seed, guide=guide)
        return self._submit(message), self._step

    def _use(self, result: dict[str, Any], requested_at: int) -> bool:
        """Replace the queue by the chunk's actions from this step on; False if the chunk is already used up."""
        chunk = decode_array(result["action"], "action")  # (B, H, A, 13)
        self.stats["chunks"] += 1
        start = int(self.config["n_obs_steps"]) - 1
        first, end = start + (self._step - requested_at), start + int(self.config["n_action_steps"])
        if first >= end:
            self.stats["stale"] += 1
            return False
        self._queue = deque(chunk[:, i] for i in range(first, end))
        self._chunk, self._chunk_step = chunk, requested_at
        return True

    def _wait_for(self, pending: tuple[concurrent.futures.Future, int]) -> None:
        """Block until a chunk for this step is in the queue (requesting again if ``pending`` arrives used up)."""
        t0 = time.perf_counter()
        self.stats["waits"] += 1
        while not self._use(pending[0].result(), pending[1]):
            pending = self._request_chunk()
        self.stats["wait_s"] += time.perf_counter() - t0

    def _refill_asynchronously(self) -> None:
        if self._pending is not None and self._pending.done():
            future, self._pending = self._pending, None
            self._use(future.result(), self._pending_step)
        if not self._queue:
            if self._pending is None:
                self._pending, self._pending_step = self._request_chunk()
            pending, self._pending = (self._pending, self._pending_step), None
            self._wait_for(pending)
        if len(self._queue) <= self.threshold and self._pending is None:
            self._pending, self._pending_step = self._request_chunk()

    def close(self) -> None:
        """Close the connection (waits for a request in flight)."""
        self._worker.shutdown(wait=True)
        for sock in self._sockets:
            sock.close(0)
        self._sockets.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
