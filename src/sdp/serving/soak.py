"""A soak and abuse run against a policy server: good clients and hostile ones at once, a fixed number of requests.

:func:`hostile_requests` lists the attacks of the held-out abuse run on ``sdp serve`` (each a name, a payload and
whether the server must refuse it): a map bomb, deep nesting, long strings and ids, many keys, many frames, over-limit
batches and clouds, a stream of new point counts (each a would-be eager run), wrong tokens, float16 and integer arrays,
garbage. :func:`soak` drives them from several threads against a running server (``sdp serve``, another process, so
that its memory can be read from ``/proc``) while good clients ask for chunks and compare every answer with the
expected one. It returns what happened; ``tests/serving/test_soak.py`` asserts the bounds and
``benchmarks/bench_serve_soak.py`` prints the table of docs/deployment.md. Loopback only, bounded in count and time.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np

from sdp_client.client import PolicyClient
from sdp_client.protocol import encode_array, pack

__all__ = ["Attack", "hostile_requests", "SoakResult", "soak", "rss_mib"]


@dataclasses.dataclass(frozen=True)
class Attack:
    """One hostile request: ``frames`` (sent as one message), and the words its refusal must contain (None: the
    server may answer it, e.g. a valid request of an unusual point count)."""

    name: str
    frames: tuple[bytes, ...]
    refusal: str | None


def _map(**fields: Any) -> bytes:
    """A map header for one entry more than ``fields``, then their entries (the caller appends the last one raw)."""
    return bytes([0x80 + len(fields) + 1]) + b"".join(msgpack.packb(k) + msgpack.packb(v) for k, v in fields.items())


def hostile_requests(obs: Callable[[int, int], dict[str, np.ndarray]], token: str | None, max_batch: int,
                     max_points: int, max_message_bytes: int, n_points: int) -> list[Attack]:
    """The attacks, for a server with these limits. ``obs(batch, points)`` makes a valid observation history."""
    good = {k: encode_array(v) for k, v in obs(1, n_points).items()}
    tok = {"token": token}

    def req(**fields: Any) -> bytes:
        return pack({"id": 1, "op": "predict", **tok, "obs": good, **fields})

    bomb_n = max(1, max_message_bytes // 2)
    bomb = b"\xdd" + bomb_n.to_bytes(4, "big") + b"\x80" * bomb_n  # an array of empty maps, half the size limit
    deep = {}
    for _ in range(64):
        deep = {"a": deep}
    half = {k: encode_array(v.astype(np.float16)) for k, v in obs(1, n_points).items()}
    attacks = [
        Attack("map bomb, no token", (_map(v=1, id=1, op="predict") + msgpack.packb("obs") + bomb,),
               "token" if token else "at most"),
        Attack("map bomb, with the token", (_map(v=1, id=1, op="predict", **tok) + msgpack.packb("obs") + bomb,),
               "at most"),
        Attack("deep nesting", (req(obs=deep),), "nested deeper"),
        Attack("long id", (pack({"id": "x" * 100_000, "op": "ping", **tok}),), "'id'"),
        Attack("many keys", (pack({"op": "ping", **tok, **{f"k{i}": 0 for i in range(10_000)}}),), "at most"),
        Attack("long key", (pack({"op": "ping", **tok, "k" * 100_000: 0}),), "max_str_len"),
        Attack("many frames", tuple([b"\x00" * 2**16] * 64), "one frame"),
        Attack("batch over the limit", (pack({"id": 1, "op": "predict", **tok, "obs": {
            k: encode_array(v) for k, v in obs(max_batch + 1, n_points).items()}}),), "--max-batch"),
        Attack("cloud over the limit", (pack({"id": 1, "op": "predict", **tok, "obs": {
            k: encode_array(v) for k, v in obs(1, max_points + 1).items()}}),), "--max-points"),
        Attack("float16 observation", (req(obs=half),), "dtype must be one of"),
        Attack("integer noise", (req(initial_noise=encode_array(np.zeros((1, 2), np.int64))),), "'initial_noise'"),
        Attack("garbage", (b"\xc1" + bytes(range(256)) * 64,), "not a msgpack message"),
        Attack("version 1.0", (msgpack.packb({"v": 1.0, "op": "ping", **tok}),), "protocol version"),
    ]
    if token is not None:
        attacks.append(Attack("wrong token", (pack({"id": 1, "op": "ping", "token": token + "x"}),), "token"))
    return attacks


def new_point_counts(obs: Callable[[int, int], dict[str, np.ndarray]], token: str | None, n_points: int,
                     count: int, served: bool = False) -> list[Attack]:
    """Otherwise valid requests, each with a point count not seen before (below the policy's: no resampling, a new
    shape that would run eagerly). ``served``: the server was started with ``--fewer-points`` and answers them;
    else it refuses them before any work."""
    low = max(16, n_points // 4)
    counts = [low + i % max(1, n_points - low) for i in range(count)]
    return [Attack(f"{n} points", (pack({"id": 1, "op": "predict", "token": token, "obs": {
        k: encode_array(v) for k, v in obs(1, n).items()}}),), None if served else "--fewer-points") for n in counts]


@dataclasses.dataclass
class SoakResult:
    """What a soak run saw: per attack name, the replies (``"ok"``, the error text or ``"no reply"``); the good
    client's round trips (s) before the attack and during it, and its wrong answers; the server's resident memory
    (MiB) before and after the attack, and its peak over its life."""

    replies: dict[str, list[str]]
    quiet_round_trips_s: list[float]
    attacked_round_trips_s: list[float]
    wrong_answers: int
    rss_before_mib: float
    rss_after_mib: float
    peak_mib: float


def rss_mib(pid: int) -> tuple[float, float]:
    """``(resident, peak resident)`` memory of process ``pid`` in MiB (Linux ``/proc``)."""
    fields = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            key, _, value = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                fields[key] = int(value.split()[0]) / 1024
    return fields["VmRSS"], fields["VmHWM"]


def _hostile(endpoint: str, attacks: list[Attack], rounds: int, replies: dict[str, list[str]],
             lock: threading.Lock, timeout_s: float) -> None:
    import zmq

    sock = zmq.Context.instance().socket(zmq.DEALER)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(endpoint)
    try:
        for _ in range(rounds):
            for attack in attacks:
                sock.send_multipart(list(attack.frames))
                if sock.poll(int(1000 * timeout_s)):
                    reply = msgpack.unpackb(sock.recv(), raw=False)
                    text = "ok" if reply.get("ok") else str(reply.get("error"))
                else:
                    text = "no reply"
                with lock:
                    replies.setdefault(attack.name, []).append(text)
    finally:
        sock.close(0)


def soak(port: int, pid: int, obs: Callable[[int, int], dict[str, np.ndarray]],
         expected: Callable[[dict[str, np.ndarray], np.ndarray], np.ndarray], noise: np.ndarray,
         attacks: list[Attack], token: str | None = None, hostile_clients: int = 3, rounds: int = 4,
         good_requests: int = 10, n_points: int = 64, timeout_s: float = 60.0) -> SoakResult:
    """A good client asks for ``good_requests`` chunks (observations ``obs(1, n_points)``, initial noise ``noise``)
    alone, then again while ``hostile_clients`` threads each send every attack ``rounds`` times, until they are
    done; every answer must equal ``expected(obs, noise)``. The server (process ``pid``) is on 127.0.0.1:``port``."""
    observations = [obs(1, n_points) for _ in range(good_requests)]
    wants = [expected(o, noise) for o in observations]
    wrong = 0
    with PolicyClient(port=port, token=token, timeout_s=timeout_s) as client:
        def ask(i: int) -> float:
            nonlocal wrong
            got = client.predict_action(observations[i], initial_noise=noise)["action"]
            wrong += int(not np.allclose(got, wants[i], rtol=1e-4, atol=1e-4))  # traced against eager float32
            return client.last_timing["round_trip_s"]

        ask(0)  # the first call of a shape pays for allocations
        quiet = [ask(i) for i in range(good_requests)]
        before, _ = rss_mib(pid)
        replies: dict[str, list[str]] = {}
        lock = threading.Lock()
        threads = [threading.Thread(target=_hostile, daemon=True,
                                    args=(f"tcp://127.0.0.1:{port}", attacks, rounds, replies, lock, timeout_s))
                   for _ in range(hostile_clients)]
        for t in threads:
            t.start()
        attacked, i = [], 0
        deadline = time.monotonic() + timeout_s * rounds * len(attacks)
        while (i < good_requests or any(t.is_alive() for t in threads)) and time.monotonic() < deadline:
            attacked.append(ask(i % good_requests))
            i += 1
        for t in threads:
            t.join(timeout=timeout_s)
        after, peak = rss_mib(pid)
    return SoakResult(replies, quiet, attacked, wrong, before, after, peak)
