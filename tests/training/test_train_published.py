"""``sdp train --data FILE`` on a file in the published EquiDiff / SDP point-cloud layout (``*_pc_abs.hdf5``), with and
without the data cache, and the refusal of the same file with delta actions."""

import pytest
from _demo_files import write_published_file

from sdp.cli import main


@pytest.mark.parametrize("cache", ["off", "auto"])
def test_sdp_train_on_a_published_file(tmp_path, cache):
    data = write_published_file(tmp_path / "stack_d1_pc_abs.hdf5", lengths=(12, 9, 15))
    out = tmp_path / "run"
    assert main(["train", "--data", str(data), "--policy", "tiny", "--out", str(out), "--steps", "2",
                 "--batch-size", "2", "--no-progress", "--threads", "1", "--val-demos", "1", "--val-every", "2",
                 "--data-cache", cache]) == 0
    assert (out / "policy" / "model.safetensors").is_file()
    assert (tmp_path / ".sdp_cache").is_dir() == (cache == "auto")


def test_sdp_train_refuses_delta_actions(tmp_path):
    data = write_published_file(tmp_path / "stack_d1_pc.hdf5", lengths=(6, 7), delta=True)
    with pytest.raises(ValueError, match=r"found delta actions.*robomimic_dataset_conversion\.py"):
        main(["train", "--data", str(data), "--policy", "tiny", "--out", str(tmp_path / "run"), "--steps", "1",
              "--no-progress"])
