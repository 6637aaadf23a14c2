"""``sdp push --run RUN (--repo OWNER/NAME | --out DIR)``: a training run's saved policy as a Hub model repository,
with its model card and evaluation records (a thin layer over :mod:`sdp.workflows.model_card`).

``--out`` writes the repository's folder locally (no network); ``--repo`` uploads it. Exit status: 0 done, 1 refused
(the message says why), 2 bad arguments.
"""

from __future__ import annotations

COMMAND = "push"
HELP = "export a run's policy with a model card (--out), or upload it to the Hugging Face Hub (--repo)"
DESCRIPTION = ("Write a training run's saved policy as a Hub model repository: config.json, model.safetensors, a "
               "README.md model card (data, recipe, success per tilt level with intervals) and the run's evaluation "
               "records. --out DIR writes that folder; --repo OWNER/NAME uploads it (needs a network and a token). "
               "load_policy('OWNER/NAME') loads it back.")


def add_arguments(parser) -> None:
    parser.add_argument("--run", required=True, help="the training run folder (sdp train --out)")
    parser.add_argument("--policy-dir", default="policy", help="saved policy inside the run (default policy; "
                                                               "policy_best: the best evaluation during training)")
    parser.add_argument("--repo", default=None, metavar="OWNER/NAME", help="upload to this Hub model repository")
    parser.add_argument("--out", default=None, metavar="DIR", help="write the repository's folder here")
    parser.add_argument("--private", action="store_true", help="make a new Hub repository private")
    parser.add_argument("--overwrite", action="store_true", help="replace --out if it exists")


def run(args) -> int:
    from sdp.workflows.model_card import export_run, push_run

    if not args.repo and not args.out:
        print("sdp push: give --out DIR (write the folder) or --repo OWNER/NAME (upload), or both")
        return 2
    try:
        if args.out:
            out = export_run(args.run, args.out, args.policy_dir, repo_id=args.repo, overwrite=args.overwrite)
            print(f"wrote {out}")
        if args.repo:
            print(f"uploaded: {push_run(args.run, args.repo, args.policy_dir, private=args.private)}")
    except (FileNotFoundError, FileExistsError, ValueError) as e:
        print(f"sdp push: {e}")
        return 1
    return 0
