import json

import torch

from sdp.cli import main
from sdp.policies import make_policy
from sdp.workflows.speed import benchmark_policy, format_results, interleaved_latency, peak_memory

TINY = dict(n_points=32, horizon=8, n_action_steps=4, encoder_channels=(8, 16), encoder_out_channels=8, encoder_heads=2,
            encoder_k=8, unet_dims=(8, 16), time_channels=8)


def test_benchmark_policy_reports_every_field():
    r = benchmark_policy(make_policy("sdp", **TINY), "tiny", ddim_steps=2, train_batch=2, repeats=1, warmup=0)
    assert r.policy == "sdp" and r.batch == 1 and r.ddim_steps == 2
    assert r.chunk_latency_s > 0 and r.train_step_s > 0 and r.params > 0
    assert r.gflop_per_chunk is None or r.gflop_per_chunk > 0
    assert r.jit_inference is True  # the default: the chunk ran through traces, and the table says so
    assert "sdp" in format_results([r]) and "sdp traced" in format_results([r])
    cfg = dict(TINY, jit_inference=False)
    eager = benchmark_policy(make_policy("sdp", **cfg), "tiny", ddim_steps=2, train_batch=0, repeats=1, warmup=0)
    assert eager.jit_inference is False and "sdp eager" in format_results([eager])


def test_peak_memory_sees_a_large_allocation():
    with peak_memory(torch.device("cpu")) as m:
        x = torch.ones(64, 1024, 1024)  # 256 MB
        del x
    assert m.mb > 100, m.mb


def test_cli_writes_documented_json(tmp_path):
    out = tmp_path / "bench.json"
    sets = [f"{k}={','.join(map(str, v)) if isinstance(v, tuple) else v}" for k, v in TINY.items()]
    code = main(["bench", "--policies", "sdp", "--ddim-steps", "2", "--repeats", "1", "--train-batch", "2",
                 "--json", str(out), "--set", *sets])
    assert code == 0
    data = json.loads(out.read_text())
    assert isinstance(data["device"], str)
    rec = data["results"][0]
    for key, typ in [("policy", str), ("preset", str), ("batch", int), ("ddim_steps", int), ("chunk_latency_s", float),
                     ("peak_mem_mb", float), ("params", int)]:
        assert isinstance(rec[key], typ), key
    assert rec["train_step_s"] is None or isinstance(rec["train_step_s"], float)


def test_training_step_options_are_applied_and_recorded(monkeypatch):
    """``--mixed-precision bf16``: the timed loss runs under autocast; ``--compile eager``: through torch.compile."""
    seen, compiled = [], []
    policy = make_policy("sdp", **TINY)
    loss = policy.compute_loss

    def recording_loss(batch):
        seen.append(torch.is_autocast_enabled("cpu"))
        return loss(batch)

    monkeypatch.setattr(policy, "compute_loss", recording_loss)
    real_compile = torch.compile

    def counting_compile(fn, **kw):
        compiled.append(kw.get("backend"))
        return real_compile(fn, **kw)

    monkeypatch.setattr(torch, "compile", counting_compile)
    r = benchmark_policy(policy, "tiny", ddim_steps=2, train_batch=2, repeats=1, warmup=0, count_flops=False,
                         train_compile="eager", mixed_precision="bf16", tf32_on=True)
    assert len(seen) > 1 and all(seen[1:]) and compiled == ["eager"]  # seen[0]: compile_loss's eager warm-up call
    assert (r.train_compile, r.mixed_precision, r.tf32) == ("eager", "bf16", True) and r.train_step_s > 0
    assert "compile eager, autocast bf16, tf32 on" in format_results([r])


def test_interleaved_latency_times_every_run_round_robin(monkeypatch, tmp_path):
    """``--interleave``: every (policy, K) row is timed once per round, in turn, and the rows record it."""
    order = []
    policy = make_policy("sdp", **TINY)
    benchmark_policy(policy, "tiny", ddim_steps=2, train_batch=0, repeats=1, warmup=0, count_flops=False)
    before = (policy.config.num_inference_steps, policy.config.sampler)
    predict = policy.predict_action

    def recording_predict(obs, *a, **k):
        order.append(policy.config.num_inference_steps)
        return predict(obs, *a, **k)

    monkeypatch.setattr(policy, "predict_action", recording_predict)
    out = interleaved_latency([(policy, 2), (policy, 3)], repeats=3, warmup=1)
    assert order == [2, 3] * 4  # one warm-up round, then three timed rounds, alternating
    assert len(out) == 2 and all(w > 0 and c > 0 for w, c in out)
    assert (policy.config.num_inference_steps, policy.config.sampler) == before  # settings restored
    sets = [f"{k}={','.join(map(str, v)) if isinstance(v, tuple) else v}" for k, v in TINY.items()]
    path = tmp_path / "bench.json"
    assert main(["bench", "--policies", "sdp", "--ddim-steps", "2", "3", "--repeats", "1", "--train-batch", "0",
                 "--interleave", "--json", str(path), "--set", *sets]) == 0
    rows = json.loads(path.read_text())["results"]
    assert [r["ddim_steps"] for r in rows] == [2, 3] and all(r["interleaved"] for r in rows)


def test_bench_changes_settings_through_set_inference_and_never_writes_the_config(monkeypatch):
    """DDIM steps and the eager FLOP count are set, and restored, by ``Policy.set_inference``."""
    policy = make_policy("sdp", **TINY)
    original = policy.config
    snapshot = original.to_dict()
    calls = []
    set_inference = policy.set_inference

    def recording(overrides):
        calls.append(dict(overrides))
        set_inference(overrides)

    monkeypatch.setattr(policy, "set_inference", recording)
    r = benchmark_policy(policy, "tiny", ddim_steps=2, train_batch=0, repeats=1, warmup=0)
    assert original.to_dict() == snapshot  # the config object was never written
    assert policy.config == original and r.jit_inference is True  # every setting restored
    assert calls == [{"num_inference_steps": 2, "sampler": "ddim"}, {"jit_inference": False}, {"jit_inference": True},
                     {"num_inference_steps": 8, "sampler": "ddim"}]
    calls.clear()
    interleaved_latency([(policy, 3)], repeats=1, warmup=0)
    assert calls == [{"num_inference_steps": 3, "sampler": "ddim"}, {"num_inference_steps": 8, "sampler": "ddim"}]
    assert policy.config == original
