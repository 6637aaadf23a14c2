"""Run the ``sdp`` CLI with the test policy registered (for subprocess tests: kills, accelerate launch)."""

import sys

import torch

from sdp.cli import main
from sdp.policies import POLICIES

POLICIES["tiny"] = "_tiny_policy:TinyPolicy"
torch.set_num_threads(1)

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
