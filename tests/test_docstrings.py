"""Docstrings and comments of ``src/sdp`` carry no measurements of one machine.

They say what a thing is, its shapes, frames and units, and why it is so; timings, speed ratios, memory figures and
descriptions of the machine they were measured on age with every change of code or hardware, so they live in docs/
(docs/performance.md "Measurements behind design choices", docs/training.md, docs/benchmark.md, ...). This test reads
every docstring (any string statement: module, class, function and attribute docstrings; ``ast``) and every comment
(``tokenize``) and fails on a pattern that reads as such a measurement. Definitions that look like timings (the
physics time step, a step limit given in seconds, how long a success must hold) are allowed by phrase.
"""

from __future__ import annotations

import ast
import io
import re
import tokenize
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "sdp"

_NUM = r"\d+(?:\.\d+)?(?:\s*(?:-|to)\s*\d+(?:\.\d+)?)?"  # 26, 11.6, 1.4-1.8, 3 to 10
_TIME_UNIT = r"(?:ns|us|µs|ms|s|secs?|seconds?|min|mins|minutes?|h|hours?)"
_RATIO = r"(?:x|×|times|-fold|%)"
_SPEED_WORDS = r"faster|slower|quicker|cheaper|costlier|more expensive|speed-?up"
_SPEED = rf"(?:{_SPEED_WORDS})"

PATTERNS = {
    # "26 ms", "about 35 minutes", "1.5 s"; not "10 s^3" (a polynomial in s), "m/s" or "rad/s" (no number before s)
    "timing": re.compile(rf"(?<![\w.^])\b{_NUM}\s*{_TIME_UNIT}\b(?![\^/])"),
    # "1.9x faster", "3 to 10 times slower", "20 % faster", "ten times slower"
    "speed ratio": re.compile(rf"\b(?:{_NUM}|two|three|four|five|ten|twenty|a hundred)\s*{_RATIO}\s*{_SPEED}",
                              re.IGNORECASE),
    # "beats a grouped convolution by 2-30x", "faster by 20 %", "the same chunk drifted by up to 1.8x"
    "speed ratio after the comparison": re.compile(rf"\b(?:{_SPEED_WORDS}|beats?|wins?|drift\w*|var(?:y|ies|ied))\b"
                                                   rf"[^.;:]{{0,60}}?\bby\s+(?:up to\s+)?{_NUM}\s*{_RATIO}",
                                                   re.IGNORECASE),
    # "about a second", "well under a millisecond", "compiles for minutes"; not "a second call" (the ordinal)
    "spelled-out timing": re.compile(r"\b(?:about|under|over|within|nearly|almost|roughly|than|takes?|took|costs?)\s+"
                                     r"(?:a|an|one|half a|a few|several|ten|tens of|hundreds of)\s+"
                                     r"(?:milli|micro|nano)?seconds?\b|\b(?:milli|micro|nano)seconds?\b"
                                     r"|\bfor (?:minutes|hours)\b", re.IGNORECASE),
    # "512 MB of weights", "adds about 260 MB", "0.58 GB", "a few hundred MB"
    "memory figure": re.compile(rf"\b{_NUM}\s*(?:[KMGT]i?B)\b(?!/)|\b(?:a few|several|hundreds of)\s+"
                                rf"(?:hundred\s+)?(?:[KMGT]i?B|[kmg]\w*bytes)\b"),
    # the machine a number was measured on
    "machine description": re.compile(r"development (?:CPU|machine)|\b\d+-core\b|\b\d+\s+(?:CPU\s+)?cores\b"
                                      r"|measured on (?:this|the|our|a)\b", re.IGNORECASE),
}

# Definitions, not measurements: removed from the text before the patterns run.
ALLOWED = [
    re.compile(r"\b2 ms time step\b"),  # the physics time step (sdp.envs.scene.PHYSICS_DT)
    re.compile(r"\bphysics steps (?:at|of) 2 ms\b"),  # a control step is 25 physics steps
    re.compile(r"\bStep limit \d+ \(\d+(?:\.\d+)? s\)"),  # a task's step limit, in seconds at the 20 Hz control rate
    re.compile(r"\bheld for \d+(?:\.\d+)? s\b"),  # how long a success state must last
    re.compile(r"\bsettle for \d+(?:\.\d+)? s\b"),  # the objects' settling time at reset
    re.compile(r"\b2\^16 values \(256 KB\)"),  # a chunk size in float32 values (arithmetic, not a measurement)
]


def offences(text: str) -> list[tuple[str, str]]:
    """``(kind, matched text)`` of every measurement-like phrase in ``text``, after the allowed phrases are removed."""
    text = " ".join(text.split())  # one line: phrases that a docstring wraps still match
    for allowed in ALLOWED:
        text = allowed.sub(" ", text)
    return [(kind, m.group(0)) for kind, pattern in PATTERNS.items() for m in pattern.finditer(text)]


def texts(source: str) -> list[tuple[int, str]]:
    """``(line, text)`` of every docstring (any string statement) and every comment of a Python source."""
    found = [(node.value.lineno, node.value.value) for node in ast.walk(ast.parse(source))
             if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
             and isinstance(node.value.value, str)]
    found += [(tok.start[0], tok.string.lstrip("#")) for tok in tokenize.generate_tokens(io.StringIO(source).readline)
              if tok.type == tokenize.COMMENT]
    return found


def source_offences(source: str) -> list[str]:
    return [f"{line}: {kind}: {match!r}" for line, text in texts(source) for kind, match in offences(text)]


FILES = sorted(SRC.rglob("*.py"))


def test_sources_found():
    assert len(FILES) > 50 and (SRC / "policies" / "sdp.py") in FILES


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(SRC)))
def test_no_measurements_in_docstrings_or_comments(path: Path):
    found = source_offences(path.read_text(encoding="utf-8"))
    assert not found, (f"{path.relative_to(SRC.parents[1])}: docstrings and comments say what and why; measurements "
                       f"go to docs/ (docs/performance.md 'Measurements behind design choices'):\n" + "\n".join(found))


@pytest.mark.parametrize("text", [
    "The SDTU step takes 26 ms.",
    "about 11 ms in eager mode and 6 ms traced",
    "compiles for about 5 minutes",
    "about 35 minutes on one core",
    "the step (1088 vs 909 ms)",
    "a denoising step about 1.9x faster at batch 1",
    "made training steps 3 to 10 times slower",
    "20 % faster than 2^18",
    "beats a grouped convolution over the coefficients by 2-30x",
    "the traces add about 260 MB to the process",
    "on the 2-core development CPU",
    "on a machine with 2 CPU cores",
    "the next call traces again (about a second for ``cpu-small``)",
    "building a batch costs well under a millisecond per sample",
    "``torch.compile`` would fuse more, but compiles for minutes on a CPU",
    "a 100-demo file is a few hundred MB",
    "measured one after the other, the same chunk drifted by up to 1.8x",
    "subnormal floats, which are about ten times slower to multiply",
])
def test_measurements_are_found(text):
    assert offences(text)
    assert source_offences(f'def f():\n    """{text}"""\n') and source_offences(f"x = 1  # {text}\n")


@pytest.mark.parametrize("text", [
    "Physics: 2 ms time step, ``implicitfast`` integrator",
    "one control step, 25 physics steps at 2 ms",
    "Step limit 250 (12.5 s).",
    "Success (all at one step, held for 1 s of consecutive control steps)",
    "lets the objects settle for 0.3 s",
    "Minimum-jerk time scaling ``10 s^3 - 15 s^4 + 6 s^5``",
    "the lever turns slower than 0.1 rad/s; it moves slower than 5 cm/s",
    "``seconds`` per control step (20 Hz); wall and CPU seconds",
    "an unfold + GEMM version was slower in backward (docs/performance.md)",
    "the peak memory of a block in MB",
    "chunks of 2^16 values (256 KB) per thread",
    "the grid values are 22x larger than the features",
    "95 % Wilson interval",
    "Chunks of about a megabyte stay in cache",
    "wall-clock seconds spent in each stage; the process CPU seconds of the whole call",
    "one thread trains far faster than two (docs/baselines.md)",
    "a second ``train`` in the same process",
])
def test_definitions_pass(text):
    assert offences(text) == []
