"""``sdp validate FILE [FILE ...]``: check demonstration files and print a summary (a thin layer over
:func:`sdp.data.validate.validate_file`).

Exit status: 0 when every file is usable, 1 when any has problems (listed), 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import json

COMMAND = "validate"
HELP = "check robomimic-style hdf5 demonstration files: problems, warnings and a summary"
DESCRIPTION = ("Check demonstration files (missing keys, shapes, frame counts, NaN/inf, arm counts, quaternion order, "
               "delta actions, units, truncated or non-hdf5 files) and print a summary of each: demos, steps, arms, "
               "point counts, value ranges, demo attributes and env_args. Exit status 1 if any file has problems.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE", help="hdf5 demonstration files")
    parser.add_argument("--n-arms", type=int, choices=[1, 2],
                        help="arms every demo must have (default: the first demo's)")
    parser.add_argument("--orientation-key", default="eef_quat", metavar="KEY",
                        help="read orientations from obs/robot{i}_KEY, as sdp train --orientation-key (default "
                             "eef_quat; robosuite also writes eef_quat_site)")
    parser.add_argument("--json", action="store_true", help="print one JSON object per file instead of text")
    parser.add_argument("--max-messages", type=int, default=20, metavar="K",
                        help="problems and warnings listed per file (default 20; the rest are counted)")


def _span(r) -> str:
    """``[min, max]`` per column; three columns are labelled x, y, z."""
    if r is None:
        return "-"
    lo, hi = r
    names = ("x ", "y ", "z ") if len(lo) == 3 else ("",) * len(lo)
    return " ".join(f"{n}[{a:.3g}, {b:.3g}]" for n, a, b in zip(names, lo, hi))


def _messages(title: str, items: list[str], k: int) -> list[str]:
    if not items:
        return [f"  {title:<12} none"]
    out = [f"  {title:<12} {len(items)}"] + [f"    - {m}" for m in items[:k]]
    if len(items) > k:
        out.append(f"    ... and {len(items) - k} more")
    return out


def format_report(report, max_messages: int = 20) -> str:
    """Text of one :class:`~sdp.data.validate.FileReport`."""
    from sdp.data.validate import describe_offset

    s = report.summary
    lines = [f"{report.path}: {'OK' if report.ok else 'PROBLEMS'}"]
    if s:
        st, rng, q = s["steps"], s["ranges"], s["quaternions"]
        done = {None: "", True: ", collection complete", False: ", collection NOT complete"}[s["complete"]]
        lines += [
            f"  {'demos':<12} {s['demos']}{done}",
            f"  {'steps':<12} {st['total']} in all; per demo {st['min']} / {st['mean']} / {st['max']} "
            f"(min / mean / max)",
            f"  {'arms':<12} {s['arms']}",
            f"  {'points':<12} {', '.join(map(str, s['points'])) or '-'} per frame; xyz {_span(rng['xyz'])} m; "
            f"rgb {_span(rng['rgb'])}",
            f"  {'ee_pos':<12} {_span(rng['ee_pos'])} m; finger opening {_span(rng['gripper_opening'])} m",
            f"  {'actions':<12} position {_span(rng['action_pos'])} m; axis-angle norm "
            f"{_span(rng['action_angle_deg'])} deg; gripper {_span(rng['gripper_command'])}",
            f"  {'quaternions':<12} {q['convention']} (votes {q['votes']}, median angle to the actions' orientations "
            f"{q['median_deg_to_actions']} deg)",
            f"  {'orientation':<12} {describe_offset(s.get('orientation_offset'))}",
        ]
        attrs = ", ".join(f"{k} ({n})" for k, n in sorted(s["attributes"].items())) or "none"
        lines.append(f"  {'demo attrs':<12} {attrs}")
        rw = s["rewards"]
        ends = f"; {rw['last_positive']} of {rw['demos']} demos end on a positive reward" if rw["demos"] else ""
        lines.append(f"  {'success':<12} " + (", ".join(f"{k}: {n}" for k, n in s["success"].items()) if s["success"]
                                              else "no per-demo success attribute (robomimic files keep successful "
                                                   "demos only)") + ends)
        lines.append(f"  {'env_args':<12} {json.dumps(s['env_args']) if s['env_args'] is not None else '-'}")
    lines += _messages("problems", report.problems, max_messages)
    lines += _messages("warnings", report.warnings, max_messages)
    return "\n".join(lines)


def run(args) -> int:
    from sdp.data.validate import validate_file

    bad = 0
    for i, path in enumerate(args.files):
        report = validate_file(path, n_arms=args.n_arms, orientation_key=args.orientation_key)
        bad += not report.ok
        if args.json:
            print(json.dumps({"path": report.path, "ok": report.ok, "problems": report.problems,
                              "warnings": report.warnings, "summary": report.summary}))
        else:
            if i:
                print()
            print(format_report(report, args.max_messages))
    if len(args.files) > 1 and not args.json:
        print(f"\n{len(args.files) - bad} of {len(args.files)} file(s) OK")
    return 1 if bad else 0
