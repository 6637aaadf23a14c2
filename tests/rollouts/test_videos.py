"""Rollout videos: captioned MP4s beside the GIFs (readable by imageio, the frame count and size expected, the caption
band says success or failure)."""

from collections import deque

import numpy as np
import pytest

from sdp.rollouts import runner
from sdp.rollouts.recording import CAPTION_BAND, caption_frames, save_mp4, video_caption

imageio = pytest.importorskip("imageio.v2")
pytest.importorskip("imageio_ffmpeg")


def frames(n=7, h=60, w=90):
    """``n`` frames ``(h, w, 3)``: a colour ramp that changes over time."""
    y, x = np.mgrid[0:h, 0:w]
    return [np.stack([(x * 2 + 20 * t) % 256, (y * 3) % 256, np.full_like(x, 40 * t % 256)], -1).astype(np.uint8)
            for t in range(n)]


def read(path):
    reader = imageio.get_reader(path, format="FFMPEG")
    try:
        return [np.asarray(f) for f in reader]
    finally:
        reader.close()


def test_caption_band_and_padding_to_the_codec_block():
    out = caption_frames(frames(h=60, w=90), "lift | SUCCESS")
    assert out[0].shape == (96, 96, 3)  # 60 + 24 -> 96 (a multiple of 16), width 90 -> 96
    assert np.array_equal(out[3][:60, :90], frames()[3])
    assert caption_frames(frames(h=360, w=480), "x")[0].shape == (360 + CAPTION_BAND, 480, 3)
    with pytest.raises(ValueError, match="differ"):
        caption_frames([np.zeros((8, 8, 3), np.uint8), np.zeros((9, 8, 3), np.uint8)], "x")


def test_mp4_is_readable_with_the_frames_and_size(tmp_path):
    path = save_mp4(caption_frames(frames(n=9), "push | FAILURE"), tmp_path / "v" / "ep.mp4", fps=10)
    got = read(path)
    assert len(got) == 9 and got[0].shape == (96, 96, 3)
    assert np.abs(got[4][:60, :90].astype(float) - frames(n=9)[4]).mean() < 12  # lossy, but close
    assert [p.name for p in (tmp_path / "v").iterdir()] == ["ep.mp4"]  # no temporary file left


def test_caption_text():
    text = video_caption("lift", 30, 12.345, True, 2)
    assert text == "lift  |  ep 2  |  tilt level 30 deg  |  table +12.3 deg  |  SUCCESS"
    assert video_caption("push", 0, None, False).endswith("tilt level 0 deg  |  FAILURE")


def test_runner_writes_captioned_mp4s_beside_the_gifs(tmp_path):
    fr = frames(n=5)
    wave = runner._Wave(ids=[0, 1], hist=[deque(), deque()], infos=[{"tilt_deg": 8.0}, {"tilt_deg": 8.0}],
                        active=[False, False], steps=[5, 5], success=[True, False], frames={0: fr, 1: fr})
    gifs = runner._save_videos(wave, "lift", 30.0, tmp_path)
    assert [p.split("/")[-1] for p in gifs] == ["lift_tilt30_ep0_success.gif", "lift_tilt30_ep1_fail.gif"]
    ok, bad = read(tmp_path / "lift_tilt30_ep0_success.mp4"), read(tmp_path / "lift_tilt30_ep1_fail.mp4")
    assert len(ok) == len(bad) == 5 and ok[0].shape == bad[0].shape == (96, 96, 3)
    band_diff = np.abs(ok[2][60:].astype(float) - bad[2][60:]).mean()
    image_diff = np.abs(ok[2][:60, :90].astype(float) - bad[2][:60, :90]).mean()
    assert band_diff > 5 * max(image_diff, 0.2), (band_diff, image_diff)  # the caption differs, the picture not


def test_without_imageio_ffmpeg_the_gifs_are_still_written(tmp_path, monkeypatch, caplog):
    def no_ffmpeg(*a, **k):
        raise ImportError("The `FFMPEG` plugin is not installed.")

    monkeypatch.setattr(runner, "save_mp4", no_ffmpeg)
    wave = runner._Wave(ids=[0], hist=[deque()], infos=[{}], active=[False], steps=[3], success=[False],
                        frames={0: frames(n=3)})
    with caplog.at_level("WARNING"):
        gifs = runner._save_videos(wave, "push", 0.0, tmp_path)
    assert len(gifs) == 1 and not list(tmp_path.glob("*.mp4")) and "imageio-ffmpeg" in caplog.text
