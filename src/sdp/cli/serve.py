"""``sdp serve``: serve a trained policy to robot computers over ZeroMQ (:mod:`sdp.serving`).

Binds to 127.0.0.1 unless ``--host`` says otherwise; another address needs a token (``--token`` or
``$SDP_SERVE_TOKEN``) or an explicit ``--insecure``. Limits per request (``--max-message-mb``, ``--max-batch``,
``--max-points``) are checked before the work they bound, and every refused request is logged to stderr with its peer
and reason (rate-limited): :mod:`sdp.serving.server`. Clients (``from sdp.client import PolicyClient``) send
observation histories and get action chunks; a bad request gets an error reply and the server goes on. ``--bench N``
measures instead: the round trip through a loopback server against local ``predict_action``, N calls each.
"""

from __future__ import annotations

import argparse
import os

from sdp.serving.server import Limits, is_loopback

from ._args import key_value

COMMAND = "serve"
HELP = "serve a trained policy over the network (ZeroMQ + msgpack), or measure its latency with --bench"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    a = parser.add_argument
    a("--run", required=True, metavar="RUN_DIR", help="run folder with the trained policy")
    a("--policy-dir", default="policy", help="sub-folder of the run with the policy (policy or policy_best)")
    a("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    a("--port", type=int, default=5555, help="port (default 5555; 0: a free port, printed)")
    a("--device", default="cpu", help="torch device for the policy (default cpu)")
    a("--token", default=os.environ.get("SDP_SERVE_TOKEN"),
      help="shared token every request must carry (default: $SDP_SERVE_TOKEN, else none)")
    a("--max-message-mb", type=float, default=64.0, help="largest request accepted, MiB (default 64)")
    a("--max-batch", type=int, default=Limits.max_batch,
      help=f"most observations per request (default {Limits.max_batch})")
    a("--max-points", type=int, default=Limits.max_points,
      help=f"most points per cloud (default {Limits.max_points}; more than the policy's count are resampled)")
    a("--fewer-points", action="store_true",
      help="also serve clouds with fewer points than the policy's (each such count runs eagerly, untraced: several "
           "chunks' time during which other clients wait; default: refused)")
    a("--insecure", action="store_true",
      help="allow a non-loopback --host without a token (anyone who reaches the port drives the policy)")
    a("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"),
      help="stderr logging of the server (refused requests are WARNING; default INFO)")
    a("--threads", type=int, help="torch CPU threads (default: torch's choice)")
    a("--set", action="append", default=[], type=key_value, metavar="KEY=VALUE",
      help="change an inference setting of the trained policy (repeatable): num_inference_steps, sampler, ...")
    a("--max-requests", type=int, help="stop after answering this many requests (default: serve until interrupted)")
    a("--bench", type=int, metavar="N", help="measure latency with N requests instead of serving, print a table")
    a("--batch", type=int, default=1, help="--bench: observations per request (default 1)")


def limits_of(args) -> Limits:
    """The :class:`~sdp.serving.server.Limits` of the command line; a bad value stops ``sdp serve`` before it loads
    anything (SystemExit naming the option)."""
    if not args.max_message_mb > 0:
        raise SystemExit(f"sdp serve: --max-message-mb must be > 0, got {args.max_message_mb:g}")
    for option, value in (("--max-batch", args.max_batch), ("--max-points", args.max_points)):
        if value < 1:
            raise SystemExit(f"sdp serve: {option} must be >= 1, got {value}")
    return Limits(max_message_bytes=max(64, int(args.max_message_mb * 2**20)), max_batch=args.max_batch,
                  max_points=args.max_points, fewer_points=args.fewer_points)


def run(args) -> int:
    import logging

    limits = limits_of(args)
    if args.port < 0 or args.port > 65535:
        raise SystemExit(f"sdp serve: --port must be 0 .. 65535, got {args.port}")
    if not args.bench and not args.token and not is_loopback(args.host) and not args.insecure:
        raise SystemExit(f"sdp serve: --host {args.host} is reachable from other machines and no token is set; "
                         "set --token (or $SDP_SERVE_TOKEN), or pass --insecure to serve without one")
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s: %(message)s")

    import torch

    from sdp.policies import load_policy
    from sdp.serving.server import PolicyServer

    if args.threads:
        torch.set_num_threads(args.threads)
    policy = load_policy(os.path.join(args.run, args.policy_dir), map_location=args.device)
    if args.set:
        policy.set_inference(dict(args.set))
    if args.bench:
        from sdp.serving.latency import format_latency, measure_latency

        print(f"{policy.name} ({args.run}), batch {args.batch}, {args.bench} requests, loopback, "
              f"{torch.get_num_threads()} torch threads")
        print(format_latency(measure_latency(policy, args.bench, args.batch)))
        return 0
    with PolicyServer(policy, args.host, args.port, token=args.token or None, limits=limits) as server:
        print(f"serving {policy.name} from {args.run} on {server.endpoint}", flush=True)
        try:
            server.serve(max_requests=args.max_requests)
        except KeyboardInterrupt:
            pass
        print(f"answered {server.requests} requests ({server.errors} refused)", flush=True)
    return 0
