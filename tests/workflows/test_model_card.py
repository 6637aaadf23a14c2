"""A run as a Hub model repository: the exported folder, its model card, and ``sdp push``."""

import json

import pytest
import torch

from sdp.policies import load_policy, make_policy
from sdp.workflows.model_card import export_run, model_card

TINY = dict(n_points=64, horizon=8, n_action_steps=4, encoder_channels=(8, 16), encoder_out_channels=8,
            encoder_heads=2, encoder_k=8, unet_dims=(8, 16), time_channels=8, num_inference_steps=4)


def _record(task, successes):
    """A records file as ``sdp eval`` writes it: per tilt level, episodes with a success flag."""
    levels = [{"tilt_level_deg": float(t), "episodes": [{"seed": 200000 + i, "success": bool(s)}
                                                        for i, s in enumerate(flags)]}
              for t, flags in successes.items()]
    return {"schema": 1, "kind": "policy", "label": "SDP", "task": task,
            "rule": {"name": "hold-10+supported", "hold_steps": 10},
            "eval": {"seed": 200000, "seed_range": "evaluation"}, "levels": levels}


@pytest.fixture
def run(tmp_path):
    torch.manual_seed(0)
    run = tmp_path / "runs" / "lift_sdp"
    policy = make_policy("sdp", **TINY)
    policy.save_pretrained(run / "policy")
    (run / "train_config.json").write_text(json.dumps({
        "data": ["/home/someone/private/lift50.hdf5"], "out": str(run), "policy": "sdp", "preset": "cpu-small",
        "steps": 2400, "batch_size": 8, "lr": 0.001, "seed": 1, "policy_overrides": {"lmax": 2},
        "eval_task": "lift"}))
    (run / "train_summary.json").write_text(json.dumps({"steps": 2400, "cpu_s": 1500.0, "threads": 1,
                                                         "commit": "abc123"}))
    (run / "eval").mkdir()
    record = _record("lift", {0: [1] * 9 + [0], 30: [1] * 7 + [0] * 3})
    (run / "eval" / "records_lift.json").write_text(json.dumps(record))
    return run, policy


def test_model_card_says_data_recipe_and_success(run):
    run_dir, policy = run
    card = model_card(run_dir, repo_id="someone/sdp-lift", parameters=3_710_000)
    head, body = card.split("---\n")[1], card.split("---\n", 2)[2]
    assert "library_name: spherical-diffusion-policy" in head and "- lift" in head and "pipeline_tag: robotics" in head
    assert "load_policy('someone/sdp-lift')" in body
    assert "lift50.hdf5" in body and "/home/someone" not in card  # local paths stay local
    assert "2400 steps of batch 8" in body and "training seed 1" in body and "lmax=2" in body
    assert "25.0 CPU minutes" in body and "3.71 M" in body
    assert "| lift | 0 | 90 % [60-98] | 10 | from 200000 (evaluation) | hold-10+supported | `policy` |" in body
    assert "| lift | 30 | 70 % [40-89] | 10 |" in body


def test_export_is_a_loadable_repository_with_its_records(run, tmp_path):
    run_dir, policy = run
    out = export_run(run_dir, tmp_path / "repo", repo_id="someone/sdp-lift")
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "config.json", "model.safetensors", "results",
                                                     "train_config.json", "train_summary.json"]
    assert (out / "results" / "records_lift.json").is_file()
    assert json.loads((out / "train_config.json").read_text())["data"] == ["lift50.hdf5"]
    loaded = load_policy(out)
    a, b = policy.state_dict(), loaded.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert f"{sum(p.numel() for p in policy.parameters()) / 1e6:.2f} M" in (out / "README.md").read_text()
    with pytest.raises(FileExistsError):
        export_run(run_dir, out)
    with pytest.raises(FileNotFoundError, match="no saved policy 'policy_best'"):
        export_run(run_dir, tmp_path / "other", policy_dir="policy_best")
    assert not (tmp_path / "other").exists()


def test_cli_push_exports_and_uploads(run, tmp_path, monkeypatch, capsys):
    import sdp.policies.hub as hub
    from sdp.cli import main

    run_dir, _ = run
    assert main(["push", "--run", str(run_dir), "--out", str(tmp_path / "repo")]) == 0
    assert (tmp_path / "repo" / "README.md").is_file()
    uploaded = {}

    def fake_push(folder, repo_id, **kw):
        uploaded.update(repo=repo_id, files=sorted(p.name for p in folder.iterdir()),
                        card=(folder / "README.md").read_text())
        return "https://huggingface.co/x/commit/1"

    monkeypatch.setattr(hub, "push_folder", fake_push)
    assert main(["push", "--run", str(run_dir), "--repo", "someone/sdp-lift"]) == 0
    assert uploaded["repo"] == "someone/sdp-lift" and "README.md" in uploaded["files"]
    assert "load_policy('someone/sdp-lift')" in uploaded["card"]
    assert main(["push", "--run", str(run_dir)]) == 2
    assert main(["push", "--run", str(tmp_path / "nothing"), "--out", str(tmp_path / "o")]) == 1
    assert "no saved policy" in capsys.readouterr().out
