"""A trained policy served over the network: ``sdp serve --run RUN_DIR`` or ``PolicyServer(policy).serve()``.

One ZeroMQ ROUTER socket (messages: :mod:`sdp_client.protocol`) serves any number of clients, one request at a
time, each connection getting an equal share of the requests answered (:mod:`sdp.serving.fair`: the waiting request
of the connection with the fewest answered so far goes first, so a connection that pipelines many requests delays the
others by one at a time). The server keeps no episode state: a request carries the
whole observation history ``(B, To, ...)`` and gets the whole chunk ``(B, H, A, 13)`` back; the observation and
action queues live in the client.

Safe by default, and bounded on every axis a client controls (:class:`Limits`), each checked before the work it
bounds:

- it binds to 127.0.0.1 unless told otherwise, and warns when it listens elsewhere without a token;
- message size: ZeroMQ drops a frame over the limit before it is read (closing that connection); the frames of one
  message are counted and their sizes summed before any of it is decoded, and only the payload frame is kept (ZeroMQ
  itself has already buffered a whole multipart message; at most :data:`QUEUE_PER_PEER` messages per peer are
  queued);
- decoding: :func:`sdp.serving.bounded.read_request` (nesting depth, map and list lengths, string lengths), with the
  token checked before the observation is decoded;
- work: the batch size and the point count of a request (``max_batch``, ``max_points``; fewer points than the
  policy's are refused unless ``fewer_points``: each such count would run eagerly, several chunks' time), and no
  request can make the server trace a new inference graph: the policy's own shape (batch 1, its point count) is
  traced at start and the trace cache is then frozen (:meth:`~sdp.policies.base.Policy.freeze_traces`): other
  shapes run eagerly, with the same numbers, so that a stream of new shapes cannot grow memory;
- replies: the echoed ``id`` is an int (else refused and not echoed), error texts are cut to
  :data:`~sdp_client.protocol.MAX_ERROR_CHARS` characters;
- every refusal is logged with the peer's address and the reason, rate-limited (:class:`RefusalLog`).

A valid request that the policy refuses gets an error reply with the same message the local API raises (the
policy's own input checks run on it), and the server goes on serving. Nothing is ever unpickled. Measured limits and
the soak test: docs/deployment.md, "Limits".
"""

from __future__ import annotations

import dataclasses
import hmac
import ipaddress
import logging
import threading
import time
from typing import Any

import numpy as np

from sdp_client.protocol import (
    DEFAULT_MAX_MESSAGE_BYTES,
    OBS_KEYS,
    OPS,
    ProtocolError,
    decode_array,
    encode_array,
    error_reply,
    error_text,
    pack,
)

from .bounded import Request, read_request, short
from .fair import FairQueue

__all__ = ["PolicyServer", "Limits", "RefusalLog", "QUEUE_PER_PEER", "synthetic_observation", "is_loopback"]

log = logging.getLogger(__name__)

QUEUE_PER_PEER = 8
"""Messages ZeroMQ queues per connected peer, in and out (its high-water marks); beyond, a peer's messages wait in
its own socket."""
FLOAT_DTYPES = ("float32", "float64")


@dataclasses.dataclass(frozen=True)
class Limits:
    """What one request may ask of the server.

    Attributes:
        max_message_bytes: the whole message, all frames together.
        max_batch: observations per request (each costs a full sampling of the policy).
        max_points: points per cloud (clouds above the policy's point count are resampled to it, at a cost that
            grows with the count).
        fewer_points: serve clouds with fewer points than the policy's point count. Off by default: each such
            count is a shape the server has not traced and runs eagerly, several chunks' time during which every
            other client waits, so a stream of them is the cheapest way to slow a server down (docs/deployment.md,
            "Limits"); a client sends the policy's count, as the benchmark's environments do.
    """

    max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES
    max_batch: int = 8
    max_points: int = 8192
    fewer_points: bool = False

    def __post_init__(self) -> None:
        for name, low in (("max_message_bytes", 64), ("max_batch", 1), ("max_points", 1)):
            value = getattr(self, name)
            if type(value) is not int or value < low:
                raise ValueError(f"Limits.{name} must be an int >= {low}, got {value!r}")
        if type(self.fewer_points) is not bool:
            raise ValueError(f"Limits.fewer_points must be a bool, got {self.fewer_points!r}")


class RefusalLog:
    """Log refused requests (peer and reason) at WARNING, at most ``burst`` lines at once and then one per
    ``interval_s``; the lines left out are counted and reported with the next line that is written."""

    def __init__(self, logger: logging.Logger = log, burst: int = 50, interval_s: float = 1.0):
        self.logger, self.burst, self.interval_s = logger, burst, interval_s
        self._tokens = float(burst)
        self._last = time.monotonic()
        self.suppressed = 0
        self.logged = 0

    def __call__(self, peer: str, request_id: Any, error: BaseException) -> None:
        now = time.monotonic()
        self._tokens = min(self.burst, self._tokens + (now - self._last) / self.interval_s)
        self._last = now
        if self._tokens < 1:
            self.suppressed += 1
            return
        self._tokens -= 1
        self.logged += 1
        more = f" ({self.suppressed} more refused since the last line)" if self.suppressed else ""
        self.suppressed = 0
        self.logger.warning("refused request %s from %s: %s: %s%s", request_id, peer, type(error).__name__,
                            error_text(error, 200), more)


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) is only reachable from this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a name or an interface ("*", "eth0"): assume reachable from outside
        return False


def synthetic_observation(config: dict[str, Any], batch: int = 1, seed: int = 0) -> dict[str, np.ndarray]:
    """A valid observation history ``(batch, To, ...)`` for a policy config (random cloud, upright grippers)."""
    rng = np.random.default_rng(seed)
    to, a, n = int(config["n_obs_steps"]), int(config["n_arms"]), int(config["n_points"])
    cloud = np.concatenate([rng.uniform(-0.3, 0.3, (batch, to, n, 3)), rng.uniform(0, 1, (batch, to, n, 3))], -1)
    rot = np.broadcast_to(np.diag([1.0, -1.0, -1.0]), (batch, to, a, 3, 3))
    return {"point_cloud": cloud.astype(np.float32),
            "ee_pos": rng.uniform(-0.1, 0.1, (batch, to, a, 3)).astype(np.float32),
            "ee_rot": np.ascontiguousarray(rot, dtype=np.float32), "gripper": np.zeros((batch, to, a, 1), np.float32)}


class PolicyServer:
    """Serve ``policy`` (a :class:`~sdp.policies.base.Policy`) on ``tcp://host:port`` (``port`` 0: a free port).

    ``token``: a shared secret every request must carry (compared in constant time); ``limits``: what one request
    may ask (:class:`Limits`; ``max_message_bytes`` is a shortcut for its field); ``trace_batches``: the batch sizes
    traced now, at the policy's point count, before its traces are frozen (see the module docstring; ``()``: trace
    nothing, freeze nothing). :attr:`endpoint` is the bound address
    (``tcp://127.0.0.1:PORT``).
    """

    def __init__(self, policy, host: str = "127.0.0.1", port: int = 0, token: str | None = None,
                 max_message_bytes: int | None = None, limits: Limits | None = None,
                 trace_batches: tuple[int, ...] = (1,)):
        import zmq

        limits = limits or Limits()
        if max_message_bytes is not None:
            limits = dataclasses.replace(limits, max_message_bytes=int(max_message_bytes))
        if token is not None and (not isinstance(token, str) or not token):
            raise ValueError("token must be a non-empty string or None")
        self.policy = policy.eval()
        self.token = token
        self.limits = limits
        self.max_message_bytes = limits.max_message_bytes
        self.requests = 0
        self.errors = 0
        self.refusals = RefusalLog()
        self._fair = FairQueue(per_peer=QUEUE_PER_PEER)
        if trace_batches:
            self._warm_up(trace_batches)
        self._context = zmq.Context()
        self._socket = self._context.socket(zmq.ROUTER)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.setsockopt(zmq.MAXMSGSIZE, self.max_message_bytes)
        self._socket.setsockopt(zmq.RCVHWM, QUEUE_PER_PEER)
        self._socket.setsockopt(zmq.SNDHWM, QUEUE_PER_PEER)
        self._socket.bind(f"tcp://{host}:{port}" if port else f"tcp://{host}:*")
        self.endpoint: str = self._socket.getsockopt_string(zmq.LAST_ENDPOINT)
        if token is None and not is_loopback(host):
            log.warning("serving on %s WITHOUT A TOKEN: anyone who can reach this address can drive the policy "
                        "(set a token: sdp serve --token, or $SDP_SERVE_TOKEN)", self.endpoint)

    @property
    def port(self) -> int:
        return int(self.endpoint.rsplit(":", 1)[1])

    def _warm_up(self, batches: tuple[int, ...]) -> None:
        """Trace the policy's own shapes (``batches``, its point count), then freeze its trace cache."""
        config = self.policy.config
        if hasattr(config, "n_points"):
            import torch

            try:
                for b in batches:
                    obs = {k: torch.from_numpy(v).to(self.policy.device, self.policy.dtype)
                           for k, v in synthetic_observation(config.to_dict(), b).items()}
                    with torch.no_grad():
                        self.policy.predict_action(obs)
            except Exception as e:  # noqa: BLE001 - an untrained (unfitted) policy: served eagerly
                log.warning("warm-up inference failed (%s: %s); serving without traced inference",
                            type(e).__name__, error_text(e, 200))
        if hasattr(self.policy, "freeze_traces"):
            self.policy.freeze_traces()

    def info(self) -> dict[str, Any]:
        """What a client needs to drive the policy: its name, config (``n_obs_steps``, ``horizon``, ...), dtype, and
        the server's limits."""
        p = self.policy
        return {"policy": p.name, "config": p.config.to_dict(), "obs_keys": list(OBS_KEYS),
                "dtype": str(p.dtype).removeprefix("torch."), "device": str(p.device),
                "limits": dataclasses.asdict(self.limits)}

    # ---- one request ------------------------------------------------------------------------------------------------
    def _check_token(self, given: Any) -> None:
        if self.token is None:
            return
        if not isinstance(given, str) or not hmac.compare_digest(given.encode(), self.token.encode()):
            raise PermissionError("the request's 'token' is missing or wrong")

    def _array(self, obj: Any, key: str) -> np.ndarray:
        """A float array of the request, checked against the limits before the policy sees it."""
        a = decode_array(obj, key)
        if a.dtype.name not in FLOAT_DTYPES:
            raise ProtocolError(f"{key!r}: dtype must be one of {list(FLOAT_DTYPES)} (converted to the policy's "
                                f"{str(self.policy.dtype).removeprefix('torch.')}), found {a.dtype.name}")
        if a.ndim == 0 or not 1 <= a.shape[0] <= self.limits.max_batch:
            found = "a scalar" if a.ndim == 0 else f"batch {a.shape[0]}"
            raise ProtocolError(f"{key!r}: the first axis is the batch, 1 .. {self.limits.max_batch} on this server "
                                f"(--max-batch), found {found} (shape {tuple(a.shape)})")
        if key == "obs.point_cloud" and a.ndim >= 3:
            if a.shape[2] > self.limits.max_points:
                raise ProtocolError(f"'obs.point_cloud': at most {self.limits.max_points} points per cloud on this "
                                    f"server (--max-points), found {a.shape[2]} (shape {tuple(a.shape)})")
            n = getattr(self.policy.config, "n_points", None)
            if n is not None and a.shape[2] < n and not self.limits.fewer_points:
                raise ProtocolError(f"'obs.point_cloud': at least the policy's {n} points per cloud (more are "
                                    f"resampled to {n}; fewer only with --fewer-points), found {a.shape[2]} (shape "
                                    f"{tuple(a.shape)})")
        return a

    def _predict(self, request: Request) -> tuple[dict[str, Any], float]:
        import torch

        obs_map = request.body("obs")
        if not isinstance(obs_map, dict):
            raise ProtocolError(f"'obs': expected a map of arrays with keys {list(OBS_KEYS)}, found "
                                f"{type(obs_map).__name__}")
        unknown = sorted(set(obs_map) - set(OBS_KEYS))
        if unknown:
            raise ProtocolError(f"'obs': unknown keys {short(unknown, 80)}; expected {list(OBS_KEYS)}")
        device, dtype = self.policy.device, self.policy.dtype
        obs = {k: torch.from_numpy(self._array(v, f"obs.{k}")).to(device, dtype) for k, v in obs_map.items()}
        noise = request.body("initial_noise")
        if noise is not None:
            noise = torch.from_numpy(self._array(noise, "initial_noise")).to(device, dtype)
        seed, generator = request.seed, None
        if seed is not None:
            if type(seed) is not int or not 0 <= seed < 2**63:
                raise ProtocolError(f"'seed': expected an int in [0, 2**63), found {short(seed)}")
            generator = torch.Generator(device=device).manual_seed(seed)
        guide = self._guide(request.body("guide"))
        extra = {} if guide is None else {"guide": guide}  # a policy without guidance never sees the argument
        t0 = time.perf_counter()
        with torch.no_grad():
            action = self.policy.predict_action(obs, initial_noise=noise, generator=generator, **extra)["action"]
        action = action.detach().to("cpu").numpy()
        return {"action": encode_array(np.asarray(action))}, time.perf_counter() - t0

    def _guide(self, body: Any):
        """The request's ``guide`` map (``actions``, ``weights``, optional ``method`` and ``max_weight``) as a
        :class:`~sdp.policies.guidance.PrefixGuide`, or None; its shapes are checked by the policy."""
        if body is None:
            return None
        import torch

        from sdp.policies.guidance import GUIDE_METHODS, PrefixGuide

        if not isinstance(body, dict) or not {"actions", "weights"} <= set(body) or \
                not set(body) <= {"actions", "weights", "method", "max_weight"}:
            found = sorted(body) if isinstance(body, dict) else type(body).__name__
            raise ProtocolError(f"'guide': expected a map with 'actions' and 'weights' (and optionally 'method', "
                                f"'max_weight'), found {short(found, 80)}")
        method, beta = body.get("method", "guided"), body.get("max_weight", 5.0)
        if method not in GUIDE_METHODS:
            raise ProtocolError(f"'guide.method': expected one of {list(GUIDE_METHODS)}, found {short(method)}")
        if type(beta) not in (int, float) or not 0 < beta < 1e6:
            raise ProtocolError(f"'guide.max_weight': expected a number in (0, 1e6), found {short(beta)}")
        device, dtype = self.policy.device, self.policy.dtype
        actions = torch.from_numpy(self._array(body["actions"], "guide.actions")).to(device, dtype)
        weights = decode_array(body["weights"], "guide.weights")
        if weights.dtype.name not in FLOAT_DTYPES or weights.ndim not in (1, 2) or weights.size > 4096:
            raise ProtocolError(f"'guide.weights': expected a float array (H,) or (B, H), found {weights.dtype.name} "
                                f"of shape {tuple(weights.shape)}")
        return PrefixGuide(actions, torch.from_numpy(weights).to(device, dtype), method=method, max_weight=float(beta))

    def handle(self, payload: bytes, peer: str = "?") -> bytes:
        """The reply to one request (an error reply for anything that fails; never raises)."""
        t0 = time.perf_counter()
        request_id = None
        self.requests += 1
        try:
            request = read_request(payload, self.max_message_bytes)
            request_id = request.id
            self._check_token(request.token)
            if request.op not in OPS:
                raise ProtocolError(f"'op' must be one of {list(OPS)}, found {short(request.op)}")
            infer_s = 0.0
            if request.op == "ping":
                result: dict[str, Any] = {}
            elif request.op == "info":
                result = self.info()
            else:
                result, infer_s = self._predict(request)
            return pack({"id": request_id, "ok": True, "result": result,
                         "timing": {"infer_s": infer_s, "server_s": time.perf_counter() - t0}})
        except Exception as e:  # every failure becomes an error reply; the server keeps serving
            return self._refuse(peer, request_id, e)

    def _refuse(self, peer: str, request_id: Any, error: BaseException) -> bytes:
        self.errors += 1
        self.refusals(peer, request_id, error)
        return error_reply(request_id, error)

    # ---- the loop ---------------------------------------------------------------------------------------------------
    def _receive(self) -> tuple[bytes, bytes | None, str, str | None]:
        """One message from the socket: (identity, payload or None, peer address, why it is refused or None).

        Frames are read one at a time; only the first payload frame is kept, and the sizes are summed, so a message
        of many frames is refused without being joined."""
        import zmq

        identity = self._socket.recv(copy=False)
        peer = _peer(identity)
        payload, frames, total = None, 0, 0
        while self._socket.getsockopt(zmq.RCVMORE):
            frame = self._socket.recv(copy=False)
            frames += 1
            total += len(frame)
            if frames == 1:
                payload = frame.bytes
        if frames != 1:
            return identity.bytes, None, peer, f"a request is one frame, found {frames} ({total} bytes)"
        return identity.bytes, payload, peer, None

    def serve(self, stop: threading.Event | None = None, max_requests: int | None = None,
              poll_ms: int = 100) -> None:
        """Answer requests until ``stop`` is set or ``max_requests`` were answered (both None: until interrupted)."""
        import zmq

        poller = zmq.Poller()
        poller.register(self._socket, zmq.POLLIN)
        answered = 0
        while (stop is None or not stop.is_set()) and (max_requests is None or answered < max_requests):
            if not len(self._fair) and not poller.poll(poll_ms):
                continue
            self._drain(poller)
            if not len(self._fair):
                continue
            identity, (payload, peer, refused) = self._fair.pop()
            if refused is not None:
                self.requests += 1
                reply = self._refuse(peer, None, ProtocolError(refused))
            else:
                reply = self.handle(payload, peer)
            # fair by requests, not by seconds: by seconds a good client's normal chunks (more work than the hostile
            # requests' refusals) were put behind them (docs/deployment.md, "Limits")
            self._fair.charge(identity, 1.0)
            self._send(identity, reply)
            answered += 1

    def _drain(self, poller, at_most: int = 64) -> None:
        """Move the messages waiting on the socket (at most ``at_most``) into the fair queue; a peer with
        :data:`QUEUE_PER_PEER` requests waiting already is answered at once with a refusal."""
        for _ in range(at_most):
            if not poller.poll(0):
                return
            identity, payload, peer, refused = self._receive()
            if not self._fair.push(identity, (payload, peer, refused)):
                self.requests += 1
                self._send(identity, self._refuse(peer, None, ProtocolError(
                    f"more than {QUEUE_PER_PEER} requests of this connection are waiting; wait for the replies")))

    def _send(self, identity: bytes, reply: bytes) -> None:
        import zmq

        try:
            self._socket.send_multipart([identity, reply], flags=zmq.NOBLOCK)
        except zmq.Again:  # the peer does not read its replies: its queue is full, this reply is dropped
            pass

    def close(self) -> None:
        self._socket.close(0)
        self._context.term()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _peer(frame) -> str:
    """The TCP peer of a received frame (ZeroMQ's ``Peer-Address`` property), or ``?``."""
    try:
        return str(frame.get("Peer-Address"))
    except Exception:  # noqa: BLE001 - not a TCP transport, or an old libzmq
        return "?"
