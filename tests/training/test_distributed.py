"""Data-parallel training on 2 CPU processes (gloo) through HF Accelerate: completes, ranks agree, equals one
process."""

import json
import os
import pathlib
import socket
import subprocess
import sys

import pytest
import torch
from _demo_files import write_demo_file
from safetensors.torch import load_file

from sdp.training import TrainConfig, train

HERE = pathlib.Path(__file__).resolve().parent
SRC = HERE.parents[1] / "src"  # this checkout's package, before an installed one


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("launcher,data_cache", [("accelerate", "off"), ("torchrun", "auto")])
def test_two_process_gloo_run_agrees_with_one_process(tmp_path, launcher, data_cache):
    """With ``data_cache="auto"`` the two processes map one cache entry (built by one of them) and train as the
    in-memory single process does."""
    demos = write_demo_file(tmp_path / "demos.hdf5", lengths=(20, 25, 30, 18), n_points=32)
    common = dict(data=[str(demos)], policy="tiny", steps=20, lr=1e-3, checkpoint_every=10, log_every=5,
                  progress=False, seed=3, cpu=True)
    cfg = tmp_path / "ddp.json"
    cfg.write_text(json.dumps({**common, "out": str(tmp_path / "ddp"), "batch_size": 4, "data_cache": data_cache}))
    port = str(_free_port())
    bin_dir = pathlib.Path(sys.executable).parent
    if launcher == "accelerate":  # --multi_gpu selects torch's launcher; on a machine without GPUs it runs gloo on CPU
        cmd = [str(bin_dir / "accelerate"), "launch", "--multi_gpu", "--num_processes", "2", "--num_machines", "1",
               "--mixed_precision", "no", "--dynamo_backend", "no", "--main_process_port", port]
    else:
        cmd = [str(bin_dir / "torchrun"), "--nproc_per_node", "2", "--master_port", port]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), str(SRC)]), "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd + [str(HERE / "_ddp_train.py"), str(cfg)], env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    out = tmp_path / "ddp"
    infos = [json.loads((out / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert [i["world"] for i in infos] == [2, 2] and [i["steps"] for i in infos] == [20, 20]
    w0, w1 = (load_file(str(out / f"rank{r}.safetensors")) for r in (0, 1))
    for k in w0:
        assert torch.equal(w0[k], w1[k]), f"ranks disagree on {k}"
    assert (out / "policy" / "model.safetensors").is_file() and (out / "checkpoints" / "last.pt").is_file()
    cache = tmp_path / ".sdp_cache"
    entries = [p for p in cache.glob("*") if p.is_dir() and p.name not in ("digests", "locks")]
    assert len(entries) == (1 if data_cache == "auto" else 0) and not list(tmp_path.glob(".sdp_cache/.tmp-*"))
    state = torch.load(out / "checkpoints" / "last.pt", weights_only=True)
    assert state["sampler"]["num_replicas"] == 2 and state["step"] == 20
    # two processes with batch 4 see the same samples as one process with batch 8, and DDP averages gradients:
    one = train(TrainConfig(**common, out=str(tmp_path / "single"), batch_size=8))
    for k, v in one.policy.state_dict().items():
        assert torch.allclose(v, w0[k], atol=1e-5, rtol=0), (f"{k}: 2 x 4 differs from 1 x 8 by "
                                                             f"{(v - w0[k]).abs().max()}")
    ema_ddp = load_file(str(out / "policy" / "model.safetensors"))
    for k, v in load_file(str(tmp_path / "single" / "policy" / "model.safetensors")).items():
        assert torch.allclose(v, ema_ddp[k], atol=1e-5, rtol=0)
