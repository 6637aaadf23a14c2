"""``sdp serve`` and ``PolicyClient``: the same actions as the local policy, malformed requests refused while the server
keeps serving, several clients at once, a token, and the asynchronous action queue. Everything talks to 127.0.0.1
only, with bounded request counts and timeouts."""

import socket
import subprocess
import sys
import threading
import time

import msgpack
import numpy as np
import pytest
import torch
import zmq

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1] / "policies"))
from policy_fixtures import SMALL_SDP, make_obs  # noqa: E402

from sdp.client import PolicyClient, RemoteError  # noqa: E402
from sdp.serving.server import PolicyServer  # noqa: E402
from sdp_client.protocol import OBS_KEYS, encode_array, pack  # noqa: E402

TIMEOUT_S = 60.0


def _numpy(obs):
    return {k: v.numpy() for k, v in obs.items()}


def _local(run_dir):
    from sdp.policies import load_policy

    return load_policy(run_dir / "policy").eval()


def test_served_actions_equal_the_local_policy(run_dir, served):
    obs = {k: v.float() for k, v in make_obs(b=2, n=64).items()}
    noise = torch.randn(2, SMALL_SDP["horizon"], 1, 13)
    with torch.no_grad():
        local = _local(run_dir).predict_action(obs, initial_noise=noise)["action"].numpy()
    with PolicyClient(port=served, timeout_s=TIMEOUT_S) as client:
        assert client.info["policy"] == "sdp" and client.config["horizon"] == SMALL_SDP["horizon"]
        remote = client.predict_action(_numpy(obs), initial_noise=noise.numpy())["action"]
        assert remote.shape == (2, SMALL_SDP["horizon"], 1, 13) and remote.dtype == np.float32
        np.testing.assert_allclose(remote, local, atol=1e-5)
        again = client.predict_action(_numpy(obs), seed=3)["action"]
        np.testing.assert_array_equal(again, client.predict_action(_numpy(obs), seed=3)["action"])
        t = client.last_timing
        assert 0 < t["infer_s"] <= t["server_s"] <= t["round_trip_s"]


def _array(a):
    return encode_array(np.asarray(a, dtype=np.float32))


def _good_obs():
    return {k: _array(v) for k, v in make_obs(b=1, n=64, dtype=torch.float32).items()}


def _bad_requests():
    """(description, payload bytes, words the error reply must contain)."""
    good = _good_obs()
    cloud = good["point_cloud"]
    return [
        ("garbage bytes", b"\xc1\xff\x00garbage", "not a msgpack message"),
        ("trailing bytes", pack({"id": 1, "op": "ping"}) + b"\x01", "not a msgpack message"),
        ("not a map", msgpack.packb([1, 2, 3]), "must be a map"),
        ("no version", msgpack.packb({"id": 1, "op": "ping"}), "protocol version"),
        ("unknown op", pack({"id": 1, "op": "train"}), "'op' must be one of"),
        ("no obs", pack({"id": 1, "op": "predict"}), "'obs': expected a map"),
        ("unknown obs key", pack({"id": 1, "op": "predict", "obs": {**good, "depth": cloud}}),
         "unknown keys ['depth']"),
        ("missing key", pack({"id": 1, "op": "predict", "obs": {k: v for k, v in good.items() if k != "gripper"}}),
         "gripper"),
        ("not an array", pack({"id": 1, "op": "predict", "obs": {**good, "ee_pos": [1, 2, 3]}}),
         "expected an array map"),
        ("bad dtype", pack({"id": 1, "op": "predict",
                            "obs": {**good, "ee_pos": {**good["ee_pos"], "dtype": "object"}}}),
         "dtype must be one of"),
        ("short data", pack({"id": 1, "op": "predict",
                             "obs": {**good, "point_cloud": {**cloud, "data": cloud["data"][:-4]}}}),
         "needs"),
        ("bad shape", pack({"id": 1, "op": "predict", "obs": {**good, "point_cloud": {**cloud, "shape": [-1, 6]}}}),
         "non-negative ints"),
        ("too many dims", pack({"id": 1, "op": "predict",
                                "obs": {**good, "ee_pos": {**good["ee_pos"], "shape": [1] * 9}}}),
         "at most 8"),
        ("wrong shape", pack({"id": 1, "op": "predict",
                              "obs": {**good, "point_cloud": _array(np.zeros((1, 2, 64, 5)))}}),
         "point_cloud"),
        ("wrong arms", pack({"id": 1, "op": "predict", "obs": {**good, "ee_pos": _array(np.zeros((1, 2, 2, 3)))}}),
         "ee_pos"),
        ("nan", pack({"id": 1, "op": "predict", "obs": {**good, "ee_pos": _array(np.full((1, 2, 1, 3), np.nan))}}),
         "ee_pos"),
        ("bad seed", pack({"id": 1, "op": "predict", "obs": good, "seed": -3}), "'seed'"),
        ("bad noise", pack({"id": 1, "op": "predict", "obs": good, "initial_noise": _array(np.zeros((1, 3)))}),
         "noise"),
        ("extra array field", pack({"id": 1, "op": "predict", "obs": {**good, "gripper": {**good["gripper"], "x": 1}}}),
         "unknown array fields"),
        ("guide not a map", pack({"id": 1, "op": "predict", "obs": good, "guide": 3}), "'guide': expected a map"),
        ("guide method", pack({"id": 1, "op": "predict", "obs": good,
                               "guide": {**_good_guide(), "method": "ensemble"}}), "'guide.method'"),
        ("guide weights", pack({"id": 1, "op": "predict", "obs": good,
                                "guide": {**_good_guide(), "weights": _array(np.ones(3))}}),
         "guide.weights must have shape"),
        ("guide actions", pack({"id": 1, "op": "predict", "obs": good,
                                "guide": {**_good_guide(), "actions": _array(np.zeros((1, 4, 1, 13)))}}),
         "guide.actions must have shape"),
    ]


def _good_guide():
    h = SMALL_SDP["horizon"]
    return {"actions": _array(np.zeros((1, h, 1, 13))), "weights": _array(np.ones(h))}


def test_malformed_requests_get_error_replies_and_the_server_keeps_serving(served):
    ctx = zmq.Context.instance()
    sock = ctx.socket(zmq.DEALER)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(f"tcp://127.0.0.1:{served}")
    try:
        for what, payload, words in _bad_requests():
            sock.send(payload)
            assert sock.poll(int(1000 * TIMEOUT_S)), f"{what}: no reply"
            reply = msgpack.unpackb(sock.recv(), raw=False)
            assert reply["ok"] is False, what
            assert words in reply["error"], f"{what}: {reply['error']!r} does not say {words!r}"
        sock.send_multipart([b"one", b"two"])  # two frames
        assert sock.poll(int(1000 * TIMEOUT_S))
        assert "one frame" in msgpack.unpackb(sock.recv(), raw=False)["error"]
    finally:
        sock.close(0)
    # oversize (dropped by ZeroMQ on the server, which closes that connection), raw TCP garbage, a peer that leaves
    # in the middle of its greeting
    big = ctx.socket(zmq.DEALER)
    big.setsockopt(zmq.LINGER, 0)
    big.connect(f"tcp://127.0.0.1:{served}")
    big.send(b"\x00" * (65 * 2**20))
    assert not big.poll(1000)
    big.close(0)
    for raw in (b"GET / HTTP/1.1\r\n\r\n" * 10, b"\xff\x00\x00\x00\x00\x00\x00\x00\x01\x7f\x03"):
        with socket.create_connection(("127.0.0.1", served), timeout=5) as s:
            s.sendall(raw)
    gone = ctx.socket(zmq.DEALER)  # a client that leaves before its reply is sent
    gone.setsockopt(zmq.LINGER, 1000)
    gone.connect(f"tcp://127.0.0.1:{served}")
    gone.send(pack({"id": 1, "op": "predict", "obs": _good_obs(), "seed": 0}))
    gone.close()
    with PolicyClient(port=served, timeout_s=TIMEOUT_S) as client:
        with pytest.raises(RemoteError, match="point_cloud"):
            client.predict_action({**_numpy(make_obs(b=1, n=64, dtype=torch.float32)),
                                   "point_cloud": np.zeros((1, 2, 64, 5), np.float32)})
        out = client.predict_action(_numpy(make_obs(b=1, n=64, dtype=torch.float32)), seed=0)["action"]
        assert out.shape == (1, SMALL_SDP["horizon"], 1, 13) and np.isfinite(out).all()


def test_two_clients_at_once(run_dir, served):
    obs = [{k: v.float() for k, v in make_obs(b=1, n=64, seed=s).items()} for s in (1, 2)]
    noise = torch.randn(1, SMALL_SDP["horizon"], 1, 13)
    policy = _local(run_dir)
    with torch.no_grad():
        expected = [policy.predict_action(o, initial_noise=noise)["action"].numpy() for o in obs]
    results, errors = {}, []

    def drive(i):
        try:
            with PolicyClient(port=served, timeout_s=TIMEOUT_S) as client:
                results[i] = [client.predict_action(_numpy(obs[i]), initial_noise=noise.numpy())["action"]
                              for _ in range(3)]
        except Exception as e:  # reported below
            errors.append(e)

    threads = [threading.Thread(target=drive, args=(i,)) for i in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=4 * TIMEOUT_S)
    assert not errors, errors
    for i in (0, 1):
        for a in results[i]:
            np.testing.assert_allclose(a, expected[i], atol=1e-5)


def test_client_imports_without_torch():
    code = "import sys, sdp.client; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == "False"


# A robot-side process where torch, mujoco, robosuite and e3nn cannot be imported at all.
DRIVE_WITHOUT_TORCH = """
import importlib.abc, sys
BLOCKED = ("torch", "mujoco", "robosuite", "e3nn", "diffusers")
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{name} is not installed on the robot computer")
sys.meta_path.insert(0, Block())
import numpy as np
from sdp.client import PolicyClient
rng = np.random.default_rng(0)
step = {"point_cloud": rng.random((1, 64, 6), dtype=np.float32), "ee_pos": np.zeros((1, 1, 3), np.float32),
        "ee_rot": np.eye(3, dtype=np.float32)[None, None].copy(), "gripper": np.zeros((1, 1, 1), np.float32)}
with PolicyClient(port=PORT, timeout_s=60, asynchronous=True, guide="replace") as client:
    shapes = [client.select_action(step).shape for _ in range(6)]
    chunk = client.predict_action({k: np.stack([v, v], axis=1) for k, v in step.items()})["action"]
print(shapes[0], chunk.shape, client.stats["chunks"] >= 1, [m for m in BLOCKED if m in sys.modules])
"""


def test_the_client_drives_a_server_where_torch_and_mujoco_cannot_be_imported(served):
    code = DRIVE_WITHOUT_TORCH.replace("PORT", str(served))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == f"(1, 1, 13) (1, {SMALL_SDP['horizon']}, 1, 13) True []"


def test_protocol_obs_keys_are_the_policies():
    from sdp.policies.base import OBS_KEYS as POLICY_KEYS

    assert OBS_KEYS == POLICY_KEYS


# ---- in-process server with a scripted policy: token, timeouts and the asynchronous queue -------------------------
class ScriptedPolicy(torch.nn.Module):
    """A chunk whose action ``i`` carries ``(observation step, i)`` in its position, after ``delay_s`` seconds."""

    name = "scripted"

    def __init__(self, n_obs_steps=2, horizon=12, n_action_steps=8, delay_s=0.0):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(1))
        self.delay_s = delay_s

        class Config:
            def to_dict(_):
                return {"n_obs_steps": n_obs_steps, "horizon": horizon, "n_action_steps": n_action_steps,
                        "n_arms": 1, "n_points": 8}

        self.config = Config()
        self.horizon = horizon

    @property
    def device(self):
        return self.w.device

    @property
    def dtype(self):
        return self.w.dtype

    def predict_action(self, obs, initial_noise=None, generator=None):
        time.sleep(self.delay_s)
        b = obs["ee_pos"].shape[0]
        step = obs["ee_pos"][:, -1, 0, 0]  # the observation's step number, sent in ee_pos x
        a = torch.zeros(b, self.horizon, 1, 13)
        a[..., 0] = step[:, None, None]
        a[..., 1] = torch.arange(self.horizon, dtype=torch.float32)[None, :, None]
        return {"action": a}


def _serve_in_thread(policy, **kw):
    server = PolicyServer(policy, port=0, **kw)
    stop = threading.Event()
    thread = threading.Thread(target=server.serve, kwargs={"stop": stop, "max_requests": 400}, daemon=True)
    thread.start()

    def close():
        stop.set()
        thread.join(timeout=TIMEOUT_S)
        server.close()

    return server, close


def _step_obs(step):
    return {"point_cloud": np.zeros((1, 8, 6), np.float32), "ee_pos": np.full((1, 1, 3), step, np.float32),
            "ee_rot": np.broadcast_to(np.eye(3, dtype=np.float32), (1, 1, 3, 3)).copy(),
            "gripper": np.zeros((1, 1, 1), np.float32)}


def test_token_is_required_when_set():
    server, close = _serve_in_thread(ScriptedPolicy(), token="s3cret")
    try:
        with PolicyClient(port=server.port, timeout_s=TIMEOUT_S) as client:
            with pytest.raises(RemoteError, match="token"):
                client.ping()
        with PolicyClient(port=server.port, token="wrong", timeout_s=TIMEOUT_S) as client:
            with pytest.raises(RemoteError, match="PermissionError"):
                client.info  # noqa: B018
        with PolicyClient(port=server.port, token="s3cret", timeout_s=TIMEOUT_S) as client:
            assert client.info["policy"] == "scripted"
    finally:
        close()


def test_synchronous_select_action_executes_chunks_in_order():
    server, close = _serve_in_thread(ScriptedPolicy())
    try:
        with PolicyClient(port=server.port, timeout_s=TIMEOUT_S) as client:
            got = [client.select_action(_step_obs(s))[0, 0, :2].tolist() for s in range(20)]
    finally:
        close()
    # chunks predicted at steps 0, 8, 16; step s executes chunk index To-1 + (s - request step)
    assert got == [[8 * (s // 8), 1 + s % 8] for s in range(20)]
    assert client.stats["chunks"] == 3 and client.stats["waits"] == 3


def test_asynchronous_select_action_switches_to_the_fresh_chunk():
    server, close = _serve_in_thread(ScriptedPolicy(delay_s=0.15))
    try:
        with PolicyClient(port=server.port, timeout_s=TIMEOUT_S, asynchronous=True, threshold=4) as client:
            got = []
            for s in range(24):
                got.append(client.select_action(_step_obs(s))[0, 0, :2].tolist())
                time.sleep(0.05)  # the robot executes: a chunk takes 3 steps to arrive
    finally:
        close()
    for s, (obs_step, index) in enumerate(got):
        assert index == 1 + s - obs_step, (s, obs_step, index)  # the action of step s in the chunk of obs_step
        assert 1 <= index <= 8  # within the executed part of a chunk
    sources = sorted({int(o) for o, _ in got})
    assert sources[0] == 0 and len(sources) >= 5  # switched to a fresher chunk every few steps, not every 8
    assert client.stats["waits"] == 1  # only the first chunk was waited for


class GuideRecordingPolicy(ScriptedPolicy):
    """:class:`ScriptedPolicy` that takes a guide and keeps every guide it was given."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.guides = []

    def predict_action(self, obs, initial_noise=None, generator=None, guide=None):
        self.guides.append(guide)
        return super().predict_action(obs, initial_noise, generator)


def test_real_time_chunking_sends_the_previous_chunk_aligned_to_the_new_steps():
    from sdp_client.chunking import soft_mask

    policy = GuideRecordingPolicy()
    server, close = _serve_in_thread(policy)
    try:
        with PolicyClient(port=server.port, timeout_s=TIMEOUT_S, guide="replace") as client:
            for s in range(18):
                client.select_action(_step_obs(s))
            client.reset()
            client.select_action(_step_obs(0))
    finally:
        close()
    first, second, third, after_reset = policy.guides
    assert first is None and after_reset is None  # nothing to agree with at an episode's start
    assert second.method == "replace" and second.max_weight == 5.0
    # requested at step 8 from the chunk of step 0 (H 12, To 2): new indices 0..3 are the old 8..11
    np.testing.assert_array_equal(second.actions[0, :4, 0, 1].numpy(), [8, 9, 10, 11])
    np.testing.assert_array_equal(second.actions[0, :4, 0, 0].numpy(), 0)  # all from the chunk of step 0
    np.testing.assert_allclose(second.weights.numpy(), soft_mask(12, 1, 4), rtol=1e-6)
    np.testing.assert_array_equal(third.actions[0, :4, 0, 0].numpy(), 8)  # the previous chunk is the one of step 8


def test_served_guided_chunks_equal_the_local_policy_and_replace_keeps_the_plan(run_dir, served):
    from sdp.policies.guidance import PrefixGuide, prefix_weights

    obs = {k: v.float() for k, v in make_obs(b=1, n=64).items()}
    h = SMALL_SDP["horizon"]
    noise = torch.randn(1, h, 1, 13, generator=torch.Generator().manual_seed(2))
    local_policy = _local(run_dir)
    with torch.no_grad():
        plan = local_policy.predict_action(obs, initial_noise=torch.randn(1, h, 1, 13))["action"]
    weights = prefix_weights(h, 3, 6)
    with PolicyClient(port=served, timeout_s=TIMEOUT_S) as client:
        for method in ("guided", "replace"):
            guide = {"actions": plan.numpy(), "weights": weights.numpy(), "method": method, "max_weight": 5.0}
            remote = client.predict_action(_numpy(obs), initial_noise=noise.numpy(), guide=guide)["action"]
            local = local_policy.predict_action(obs, initial_noise=noise, guide=PrefixGuide(plan, weights, method))
            np.testing.assert_allclose(remote, local["action"].numpy(), atol=1e-4)
            if method == "replace":
                np.testing.assert_allclose(remote[:, :3], plan[:, :3].numpy(), atol=1e-4)


def test_noise_seed_of_an_episode_fixes_every_chunk(served):
    obs = _numpy({k: v.float() for k, v in make_obs(b=1, n=64).items()})
    with PolicyClient(port=served, timeout_s=TIMEOUT_S) as client:
        expected = client.predict_action(obs, seed=5)["action"][:, 1]  # To = 2: index To - 1 is this step's action
        client.reset(noise_seed=5)
        history_start = {k: v[:, 0] for k, v in obs.items()}  # the first step repeated fills the history
        first = client.select_action(history_start)
        repeated = client.predict_action({k: np.stack([v, v], axis=1) for k, v in history_start.items()}, seed=5)
        np.testing.assert_array_equal(first, repeated["action"][:, 1])
        assert expected.shape == first.shape
