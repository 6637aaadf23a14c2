"""benchmarks/bench_sdp_settings.py: one run measures every setting and the gated rows are exactly equivariant."""

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_sdp_settings.py"


def _module():
    spec = importlib.util.spec_from_file_location("bench_sdp_settings", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_settings_parse_as_json_values_or_strings():
    mod = _module()
    assert mod._parse_setting("g=unet_activation:gate,n_points:128,unet_s2_res:[8,16]") == (
        "g", {"unet_activation": "gate", "n_points": 128, "unet_s2_res": [8, 16]})
    with pytest.raises(SystemExit, match="KEY:VALUE"):
        mod._parse_setting("bad=n_points")


def test_one_run_measures_every_setting(tmp_path, capsys):
    out = tmp_path / "rows.json"
    assert _module().main(["--setting", "recipe=", "--setting", "gate=unet_activation:gate,encoder_activation:gate",
                           "--ddim-steps", "1", "--train-batch", "2", "--repeats", "1", "--json", str(out)]) == 0
    rows = {r["setting"]: r for r in json.loads(out.read_text())["rows"]}
    assert set(rows) == {"recipe", "gate"}
    assert rows["gate"]["equivariance_error"] < 1e-9  # the gated activation is exact
    assert rows["recipe"]["equivariance_error"] < 1e-5  # the S2 grid is approximate, but close
    assert all(r["chunk_cpu_ms"]["1"] > 0 and r["train_step_cpu_ms"] > 0 for r in rows.values())
    assert "| gate |" in capsys.readouterr().out
