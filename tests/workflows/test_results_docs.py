"""The docs' tables are the records' tables: every results block of the docs equals what ``sdp results`` makes of
``results/`` (regenerate with ``sdp results`` after adding records)."""

import pathlib

from sdp.cli.results import DOCS
from sdp.workflows.results import regenerate

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_docs_match_their_records():
    stale = regenerate([ROOT / d for d in DOCS], ROOT / "results", check=True)
    assert not stale, f"regenerate with `sdp results`: {[str(p.relative_to(ROOT)) for p in stale]} differ"


def test_every_block_names_records_that_exist():
    from sdp.workflows.results import _BLOCK

    for d in DOCS:
        for m in _BLOCK.finditer((ROOT / d).read_text()):
            folder = m.group("name").partition(":")[0]
            assert (ROOT / "results" / folder).is_dir(), f"{d}: results:{m.group('name')} has no records folder"
