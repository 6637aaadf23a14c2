"""Soak and abuse (:mod:`sdp.serving.soak`): ``sdp serve`` in its own process, with a token, a small message limit
and a small policy, takes good requests and every attack from three hostile clients at once, for a fixed number of
requests. Asserted: every good answer is right; every attack that must be refused is, with its reason; the server's
memory stays within 1.5x of its memory before the attack, peak included; its log names each refusal. Time is only
bounded (a timeout per reply), never asserted."""

import subprocess
import sys
import time

import numpy as np
import pytest
import torch

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1] / "policies"))
from policy_fixtures import SMALL_SDP  # noqa: E402
from serve_fixtures import save_run, stop  # noqa: E402

from sdp.policies import load_policy  # noqa: E402
from sdp.serving.server import synthetic_observation  # noqa: E402
from sdp.serving.soak import hostile_requests, new_point_counts, soak  # noqa: E402

TOKEN = "soak-token"
MAX_MB, MAX_BATCH, MAX_POINTS = 2, 4, 256


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    run = save_run(tmp_path_factory.mktemp("run"))
    log = run / "serve.log"
    with open(log, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "sdp", "serve", "--run", str(run), "--port", "0", "--threads",
                                 "1", "--token", TOKEN, "--max-message-mb", str(MAX_MB), "--max-batch", str(MAX_BATCH),
                                 "--max-points", str(MAX_POINTS)], stdout=subprocess.PIPE, stderr=err, text=True)
    line = proc.stdout.readline()
    assert line.startswith("serving"), f"sdp serve did not start: {line!r}; log: {log.read_text()[-2000:]}"
    yield proc, int(line.strip().rsplit(":", 1)[1]), run, log
    stop(proc)


def test_soak_under_attack(server):
    proc, port, run, log = server
    config = SMALL_SDP | {"n_obs_steps": 2, "n_arms": 1}
    seeds = iter(range(10**6))

    def obs(batch, points):
        return synthetic_observation({**config, "n_points": points}, batch, seed=next(seeds))

    local = load_policy(run / "policy").eval()
    local.set_inference({"jit_inference": False})

    def expected(o, noise):
        with torch.no_grad():
            return local.predict_action({k: torch.from_numpy(v) for k, v in o.items()},
                                        initial_noise=torch.from_numpy(noise))["action"].numpy()

    n = SMALL_SDP["n_points"]
    attacks = hostile_requests(obs, TOKEN, MAX_BATCH, MAX_POINTS, MAX_MB * 2**20, n)
    sweep = new_point_counts(obs, TOKEN, n, 10)
    noise = np.random.default_rng(0).standard_normal((1, SMALL_SDP["horizon"], 1, 13)).astype(np.float32)
    result = soak(port, proc.pid, obs, expected, noise, attacks + sweep, token=TOKEN, hostile_clients=3, rounds=2,
                  good_requests=6, n_points=n)
    assert result.wrong_answers == 0
    assert len(result.attacked_round_trips_s) >= 6
    for attack in attacks + sweep:
        replies = result.replies[attack.name]
        assert len(replies) == 3 * 2, (attack.name, replies)
        if attack.refusal is None:
            assert all(r == "ok" for r in replies), (attack.name, replies[:1])
        else:
            assert all(attack.refusal in r and len(r) <= 1100 for r in replies), (attack.name, replies[:1])
    assert result.rss_after_mib <= 1.5 * result.rss_before_mib, result
    assert result.peak_mib <= 1.5 * result.rss_before_mib, result
    time.sleep(0.2)
    text = log.read_text()
    refused = [a for a in attacks if a.refusal is not None]
    assert text.count("refused request") >= len(refused)
    for attack in refused:  # the first round of every hostile client lies within the log's burst
        assert attack.refusal in text, f"the log does not name the refusal of {attack.name!r}"
    assert "from 127.0.0.1" in text
