"""Policy speed benchmark: the same as ``sdp bench`` (SDP vs DiffPo-C latency, training step, memory, params, FLOPs).

    python benchmarks/bench_policies.py --policies sdp diffpo --preset cpu-small --ddim-steps 8 16 --json bench.json
"""

import sys

from sdp.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
