"""Data-parallel training with the test policy; every process writes its final raw weights to
``OUT/rank{r}.safetensors``.

Usage: ``accelerate launch --num_processes 2 --cpu _ddp_train.py CONFIG_JSON`` (or torchrun).
"""

import json
import sys
from pathlib import Path

import torch
from safetensors.torch import save_file

from sdp.policies import POLICIES

POLICIES["tiny"] = "_tiny_policy:TinyPolicy"
torch.set_num_threads(1)

if __name__ == "__main__":
    from accelerate import PartialState

    from sdp.training import TrainConfig, train

    config = TrainConfig.from_dict(json.loads(Path(sys.argv[1]).read_text()))
    result = train(config)
    state = PartialState()
    weights = {k: v.contiguous() for k, v in result.policy.state_dict().items()}
    save_file(weights, str(Path(config.out) / f"rank{state.process_index}.safetensors"))
    info = {"rank": state.process_index, "world": state.num_processes, "steps": result.step,
            "n_losses": len(result.losses)}
    (Path(config.out) / f"rank{state.process_index}.json").write_text(json.dumps(info))
