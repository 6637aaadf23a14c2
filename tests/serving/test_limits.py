"""The server's bounds (:mod:`sdp.serving.server`, :mod:`sdp.serving.bounded`): every attack of the held-out abuse
run is a regression test here. Requests go through ``PolicyServer.handle`` (no sockets) unless the attack is on the
transport (frames), which uses a loopback server in a thread."""

import contextlib
import logging
import re
import sys
import threading
import tracemalloc

import msgpack
import numpy as np
import pytest
import torch
import zmq

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1] / "policies"))
from policy_fixtures import SMALL_SDP, make_obs  # noqa: E402
from serve_fixtures import small_sdp  # noqa: E402

from sdp.cli import serve as serve_cli  # noqa: E402
from sdp.serving.server import Limits, PolicyServer, RefusalLog, is_loopback  # noqa: E402
from sdp_client.protocol import MAX_ERROR_CHARS, encode_array, pack  # noqa: E402

TIMEOUT_MS = 60_000


class CountingPolicy(torch.nn.Module):
    """Zero chunks in the policy's dtype; counts its calls (a refused request must not reach it)."""

    name = "counting"

    def __init__(self):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(1))
        self.calls = 0

        class Config:
            def to_dict(_):
                return {"n_obs_steps": 2, "horizon": 4, "n_action_steps": 2, "n_arms": 1}

        self.config = Config()

    device = property(lambda self: self.w.device)
    dtype = property(lambda self: self.w.dtype)

    def predict_action(self, obs, initial_noise=None, generator=None):
        self.calls += 1
        dtypes = {v.dtype for v in obs.values()} | ({initial_noise.dtype} if initial_noise is not None else set())
        assert dtypes == {self.dtype}, dtypes  # the server converts every array to the policy's dtype
        return {"action": torch.zeros(obs["ee_pos"].shape[0], 4, 1, 13, dtype=self.dtype)}


def _obs(b=1, n=32, dtype=np.float32):
    return {k: encode_array(v.numpy().astype(dtype)) for k, v in make_obs(b=b, n=n, dtype=torch.float64).items()}


def _reply(server, payload):
    raw = server.handle(payload, peer="test")
    return msgpack.unpackb(raw, raw=False), len(raw)


@pytest.fixture
def server():
    s = PolicyServer(CountingPolicy(), port=0, token="s3cret", limits=Limits(max_batch=4, max_points=64))
    yield s
    s.close()


def _map(**fields):
    """A msgpack map header for one more entry than ``fields``, then ``fields``' entries (the caller appends the last
    key and value as raw bytes)."""
    return bytes([0x80 + len(fields) + 1]) + b"".join(msgpack.packb(k) + msgpack.packb(v) for k, v in fields.items())


def _predict(**fields):
    return pack({"id": 1, "op": "predict", "token": "s3cret", "obs": _obs(), **fields})


def test_a_good_request_is_answered_in_the_policys_dtype(server):
    reply, _ = _reply(server, _predict(initial_noise=encode_array(np.zeros((1, 4, 1, 13), np.float64))))
    assert reply["ok"], reply
    assert reply["result"]["action"]["dtype"] == "float32" and server.policy.calls == 1


def test_a_map_bomb_is_refused_at_the_token_before_it_is_decoded(server):
    bomb = b"\xdd" + (4 * 2**20).to_bytes(4, "big") + b"\x80" * (4 * 2**20)  # an array of 4 Mi empty maps
    payload = _map(v=1, id=1, op="predict") + msgpack.packb("obs") + bomb  # (a dict each: hundreds of MiB)
    tracemalloc.start()
    try:
        reply, size = _reply(server, payload)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert not reply["ok"] and reply["kind"] == "PermissionError"
    # one copy of the message (the decoder's buffer) at most; msgpack.unpackb builds 4 Mi dicts: about 300 MiB
    assert peak < 2 * len(payload), f"refusing a {len(payload)}-byte request allocated {peak} bytes"
    authorised = _map(v=1, id=1, op="predict", token="s3cret") + msgpack.packb("obs") + bomb
    reply, size = _reply(server, authorised)
    assert not reply["ok"] and "at most" in reply["error"] and size < 2 * MAX_ERROR_CHARS
    assert server.policy.calls == 0


@pytest.mark.parametrize("what, payload, words", [
    ("deep nesting", pack({"id": 1, "op": "predict", "token": "s3cret", "obs": {"a": {"a": {"a": {"a": {}}}}}}),
     "nested deeper"),
    ("long key", pack({"id": 1, "op": "ping", "token": "s3cret", "k" * 100_000: 1}), "max_str_len"),
    ("many keys", pack({"id": 1, "op": "ping", "token": "s3cret", **{f"k{i}": 0 for i in range(10**5)}}), "at most"),
    ("many obs keys", _predict(obs={**_obs(), **{f"k{i}": 0 for i in range(10**5)}}), "at most"),
    ("long id", pack({"id": "x" * 10**6, "op": "ping", "token": "s3cret"}), "'id'"),
    ("negative id", pack({"id": -1, "op": "ping", "token": "s3cret"}), "'id'"),
    ("float version", msgpack.packb({"v": 1.0, "id": 1, "op": "ping", "token": "s3cret"}), "protocol version"),
    ("bool version", msgpack.packb({"v": True, "id": 1, "op": "ping", "token": "s3cret"}), "protocol version"),
    ("op as a map", pack({"id": 1, "op": {"x": 1}, "token": "s3cret"}), "'op' must be a single value"),
    ("extension type", pack({"id": 1, "op": "ping", "token": msgpack.ExtType(1, b"x")}), "extension"),
    ("batch 0", _predict(obs=_obs(b=0)), "batch"),
    ("batch over the limit", _predict(obs=_obs(b=5)), "--max-batch"),
    ("points over the limit", _predict(obs=_obs(n=65)), "--max-points"),
    ("float16 observation", _predict(obs=_obs(dtype=np.float16)), "dtype must be one of"),
    ("int noise", _predict(initial_noise=encode_array(np.zeros((1, 4, 1, 13), np.int64))), "'initial_noise': dtype"),
    ("float16 noise", _predict(initial_noise=encode_array(np.zeros((1, 4, 1, 13), np.float16))), "'initial_noise'"),
    ("scalar noise", _predict(initial_noise={"nd": True, "dtype": "float32", "shape": [], "data": bytes(4)}),
     "'initial_noise'"),
    ("huge seed", _predict(seed=2**64 - 1), "'seed'"),
    ("duplicate key", _map(v=1, id=1) + msgpack.packb("id") + msgpack.packb(1), "appears twice"),
])
def test_hostile_requests_get_short_error_replies_and_never_reach_the_policy(server, what, payload, words):
    reply, size = _reply(server, payload)
    assert reply["ok"] is False, what
    if words is not None:
        assert words in reply["error"], f"{what}: {reply['error']!r}"
    assert size < 2 * MAX_ERROR_CHARS, f"{what}: a reply of {size} bytes"
    assert reply["id"] in (None, 1)
    assert server.policy.calls == 0
    assert server.errors == 1


def test_an_echoed_id_is_an_int_and_error_texts_are_bounded(server):
    reply, _ = _reply(server, pack({"id": 7, "op": "ping", "token": "s3cret"}))
    assert reply["ok"] and reply["id"] == 7
    reply, size = _reply(server, pack({"id": 8, "op": "x" * 1000, "token": "s3cret"}))
    assert reply["id"] == 8 and size < 2 * MAX_ERROR_CHARS and "'op' must be one of" in reply["error"]


def test_limits_are_checked_at_construction_and_on_the_command_line():
    with pytest.raises(ValueError, match="max_batch"):
        Limits(max_batch=0)
    with pytest.raises(ValueError, match="max_message_bytes"):
        Limits(max_message_bytes=-1)
    parser = __import__("argparse").ArgumentParser()
    serve_cli.add_arguments(parser)
    for argv, words in ((["--max-message-mb", "0"], "--max-message-mb"), (["--max-message-mb", "-1"], "> 0"),
                        (["--max-batch", "0"], "--max-batch"), (["--max-points", "-5"], "--max-points"),
                        (["--host", "0.0.0.0"], "--insecure"), (["--port", "70000"], "--port")):
        args = parser.parse_args(["--run", "nowhere", *argv])
        with pytest.raises(SystemExit, match=re.escape(words)):
            serve_cli.run(args)
    assert serve_cli.limits_of(parser.parse_args(["--run", "x", "--fewer-points"])).fewer_points
    assert not serve_cli.limits_of(parser.parse_args(["--run", "x"])).fewer_points
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.2") and not is_loopback("*")


def test_a_non_loopback_server_without_a_token_warns(caplog):
    with caplog.at_level(logging.WARNING, logger="sdp.serving.server"):
        PolicyServer(CountingPolicy(), host="0.0.0.0", port=0).close()
    assert "WITHOUT A TOKEN" in caplog.text


def test_refusals_are_logged_with_peer_and_reason_and_rate_limited(monkeypatch, caplog):
    clock = [100.0]
    monkeypatch.setattr("sdp.serving.server.time.monotonic", lambda: clock[0])
    refusals = RefusalLog(burst=3, interval_s=10.0)
    with caplog.at_level(logging.WARNING, logger="sdp.serving.server"):
        for i in range(8):
            refusals("tcp://10.0.0.1", i, ValueError(f"reason {i}"))
        clock[0] += 10.0
        refusals("tcp://10.0.0.1", 99, PermissionError("token"))
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 4 and refusals.logged == 4
    assert "from tcp://10.0.0.1: ValueError: reason 0" in lines[0]
    assert "PermissionError: token (5 more refused since the last line)" in lines[3]


def test_fewer_points_than_the_policy_s_are_refused_by_default_before_any_work():
    policy = small_sdp()
    server = PolicyServer(policy, port=0, trace_batches=())
    try:
        calls = []
        policy.predict_action = lambda *a, **k: calls.append(1)  # must not be reached
        obs = make_obs(b=1, n=SMALL_SDP["n_points"] - 1, dtype=torch.float32)
        reply, _ = _reply(server, pack({"id": 1, "op": "predict",
                                        "obs": {k: encode_array(v.numpy()) for k, v in obs.items()}}))
        assert not reply["ok"] and "'obs.point_cloud'" in reply["error"] and "--fewer-points" in reply["error"]
        assert f"at least the policy's {SMALL_SDP['n_points']} points" in reply["error"]
        assert f"found {SMALL_SDP['n_points'] - 1}" in reply["error"] and not calls
    finally:
        server.close()
    with pytest.raises(ValueError, match="fewer_points"):
        Limits(fewer_points=1)


def test_new_shapes_from_clients_trace_nothing_and_get_the_eager_answer():
    policy = small_sdp()
    server = PolicyServer(policy, port=0, limits=Limits(fewer_points=True))
    try:
        traced = len(policy._traces)
        assert traced > 0  # the policy's own shape, traced at start
        noise = torch.randn(1, SMALL_SDP["horizon"], 1, 13)
        for n in (20, 33, 47, 64, 200):  # fewer points run eagerly; more are resampled to the policy's 64
            obs = make_obs(b=1, n=n, dtype=torch.float32, seed=n)
            payload = pack({"id": n, "op": "predict", "obs": {k: encode_array(v.numpy()) for k, v in obs.items()},
                            "initial_noise": encode_array(noise.numpy())})
            reply, _ = _reply(server, payload)
            assert reply["ok"], reply["error"]
            policy.set_inference({"jit_inference": False})
            with torch.no_grad(), pytest.warns(UserWarning) if n > 64 else contextlib.nullcontext():
                expected = policy.predict_action(obs, initial_noise=noise)["action"].numpy()
            policy.set_inference({"jit_inference": True})
            got = np.frombuffer(reply["result"]["action"]["data"], np.float32).reshape(expected.shape)
            np.testing.assert_allclose(got, expected, atol=1e-5)
        assert len(policy._traces) == traced
    finally:
        server.close()


def test_a_message_of_many_frames_is_refused_without_joining_them():
    server = PolicyServer(CountingPolicy(), port=0)
    stop = threading.Event()
    thread = threading.Thread(target=server.serve, kwargs={"stop": stop, "max_requests": 10}, daemon=True)
    thread.start()
    sock = zmq.Context.instance().socket(zmq.DEALER)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(server.endpoint)
    try:
        sock.send_multipart([b"x" * 2**16] * 50)
        assert sock.poll(TIMEOUT_MS)
        reply = msgpack.unpackb(sock.recv(), raw=False)
        assert "a request is one frame, found 50" in reply["error"] and str(50 * 2**16) in reply["error"]
        sock.send(pack({"id": 3, "op": "ping"}))  # and the server goes on
        assert sock.poll(TIMEOUT_MS) and msgpack.unpackb(sock.recv(), raw=False)["ok"]
    finally:
        sock.close(0)
        stop.set()
        thread.join(timeout=60)
        server.close()
