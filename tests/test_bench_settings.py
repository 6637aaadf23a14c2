"""benchmarks/bench_sdp_settings.py: one run measures every setting and the gated rows are exactly equivariant."""

import json
import runpy
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_sdp_settings.py"


def _script() -> dict:
    """The script's globals (its functions by name)."""
    return runpy.run_path(str(SCRIPT))


def test_settings_parse_as_json_values_or_strings():
    parse = _script()["_parse_setting"]
    assert parse("g=unet_activation:gate,n_points:128,unet_s2_res:[8,16]") == (
        "g", {"unet_activation": "gate", "n_points": 128, "unet_s2_res": [8, 16]})
    with pytest.raises(SystemExit, match="KEY:VALUE"):
        parse("bad=n_points")


def test_one_run_measures_every_setting(tmp_path, capsys):
    out = tmp_path / "rows.json"
    assert _script()["main"](["--setting", "recipe=", "--setting", "gate=unet_activation:gate,encoder_activation:gate",
                              "--ddim-steps", "1", "--train-batch", "2", "--repeats", "1", "--json", str(out)]) == 0
    rows = {r["setting"]: r for r in json.loads(out.read_text())["rows"]}
    assert set(rows) == {"recipe", "gate"}
    assert rows["gate"]["equivariance_error"] < 1e-9  # the gated activation is exact
    assert rows["recipe"]["equivariance_error"] < 1e-5  # the S2 grid is approximate, but close
    assert all(r["chunk_cpu_ms"]["1"] > 0 and r["train_step_cpu_ms"] > 0 for r in rows.values())
    assert "| gate |" in capsys.readouterr().out
