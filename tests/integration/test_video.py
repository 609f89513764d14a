"""drive_il.video: off-screen frames are drawn, H.264/VP9 files are written atomically."""

from __future__ import annotations

import os
import stat
import subprocess
from pathlib import Path

import numpy as np
import pytest

from drive_il import video
from drive_il.envs import get_preset
from drive_il.errors import DriveILError
from drive_il.types import RandomPolicy

MAX_STEPS = 4


@pytest.fixture(scope="module")
def episode() -> tuple[list[np.ndarray], dict]:
    return video.record_episode(RandomPolicy(), "tiny", seed=0, max_steps=MAX_STEPS)


def _probe(path: Path) -> str:
    """ffmpeg's description of ``path`` (``ffmpeg -i`` prints it on stderr and exits 1)."""
    res = subprocess.run(
        [video.ffmpeg_exe(), "-hide_banner", "-i", str(path)], capture_output=True, text=True
    )
    return res.stderr


def _count_frames(path: Path) -> tuple[int, tuple[int, int]]:
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    n = sum(1 for _ in gen)
    return n, tuple(meta["size"])


def _synthetic(n: int = 3, h: int = 16, w: int = 20) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(n)]


def test_frame_is_blank() -> None:
    assert video.frame_is_blank(np.zeros((10, 10, 3), np.uint8))
    assert video.frame_is_blank(np.full((10, 10, 3), 100, np.uint8))
    assert video.frame_is_blank(np.zeros((0, 0, 3), np.uint8))
    assert not video.frame_is_blank(_synthetic(1)[0])


def test_record_episode_frames(episode: tuple[list[np.ndarray], dict]) -> None:
    frames, summary = episode
    cfg = get_preset("tiny").config("features", render=True)
    shape = (cfg["screen_height"] + video.BANNER_HEIGHT, cfg["screen_width"], 3)
    assert 1 <= summary["steps"] <= MAX_STEPS
    assert summary["steps"] == MAX_STEPS or summary["terminated"]
    assert len(frames) == summary["steps"] + 1 == summary["frames"]
    for f in frames:
        assert f.shape == shape and f.dtype == np.uint8
        # The road below the banner is drawn (the banner alone would not make a frame non-blank).
        assert not video.frame_is_blank(f[video.BANNER_HEIGHT :])
        assert f[video.BANNER_HEIGHT :].mean() > 20  # not black
    assert not np.array_equal(frames[0], frames[-1])
    assert summary["policy"] == "random" and summary["seed"] == 0
    assert summary["preset"] == "tiny"
    assert isinstance(summary["return"], float) and summary["return"] >= 0
    assert isinstance(summary["crashed"], bool)


def test_record_episode_is_seeded(episode: tuple[list[np.ndarray], dict]) -> None:
    frames, summary = episode
    frames2, summary2 = video.record_episode(RandomPolicy(), "tiny", seed=0, max_steps=MAX_STEPS)
    assert summary2 == summary
    assert all(np.array_equal(a, b) for a, b in zip(frames, frames2))


def test_write_mp4_is_h264(episode: tuple[list[np.ndarray], dict], tmp_path: Path) -> None:
    frames, _ = episode
    path = video.write_video(frames, tmp_path / "sub" / "ep.mp4", fps=2)
    assert path == tmp_path / "sub" / "ep.mp4"
    assert path.stat().st_size > 1000
    info = _probe(path)
    assert "Video: h264" in info and "yuv420p" in info, info
    data = path.read_bytes()
    assert 0 <= data.find(b"moov") < data.find(b"mdat")  # +faststart: index before the data
    n, (w, h) = _count_frames(path)
    assert n == len(frames)
    assert (h, w) == frames[0].shape[:2]
    assert [p.name for p in path.parent.iterdir()] == ["ep.mp4"]  # no temp files left


def test_odd_frame_size_is_padded(tmp_path: Path) -> None:
    path = video.write_video(_synthetic(h=15, w=21), tmp_path / "odd.mp4")
    n, size = _count_frames(path)
    assert (n, size) == (3, (22, 16))


def test_write_webm_vp9(tmp_path: Path) -> None:
    path = tmp_path / "ep.webm"
    if not video.has_encoder("libvpx-vp9"):
        with pytest.raises(DriveILError, match="libvpx-vp9"):
            video.write_video(_synthetic(), path)
        return
    video.write_video(_synthetic(), path)
    assert "Video: vp9" in _probe(path)
    assert _count_frames(path)[0] == 3


@pytest.mark.parametrize("name", ["ep.avi", "ep.gif", "ep"])
def test_unsupported_extension(tmp_path: Path, name: str) -> None:
    with pytest.raises(DriveILError, match="unsupported video extension"):
        video.write_video(_synthetic(), tmp_path / name)
    with pytest.raises(DriveILError, match="unsupported video extension"):
        # Checked before the episode is run.
        video.render_policy_video(RandomPolicy(), tmp_path / name, "tiny", seed=0)
    assert list(tmp_path.iterdir()) == []


def test_unwritable_path(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(DriveILError, match="cannot write video") as exc:
        video.write_video(_synthetic(), blocker / "ep.mp4")
    assert "\n" not in str(exc.value)
    (tmp_path / "d.mp4").mkdir()
    with pytest.raises(DriveILError, match="is a directory"):
        video.write_video(_synthetic(), tmp_path / "d.mp4")


def test_bad_frames_rejected(tmp_path: Path) -> None:
    with pytest.raises(DriveILError, match="no frames"):
        video.write_video([], tmp_path / "a.mp4")
    with pytest.raises(DriveILError, match="frame 1 has shape"):
        video.write_video([_synthetic(1)[0], _synthetic(1, h=8)[0]], tmp_path / "a.mp4")
    with pytest.raises(DriveILError, match="RGB"):
        video.write_video([np.zeros((4, 4))], tmp_path / "a.mp4")
    assert list(tmp_path.iterdir()) == []


def test_failed_write_keeps_existing_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    good = tmp_path / "ep.mp4"
    video.write_video(_synthetic(), good)
    before = good.read_bytes()
    # An ffmpeg that writes half a file to its output (the last argument) and then fails.
    fake = tmp_path / "fake_ffmpeg.sh"
    fake.write_text(
        '#!/bin/sh\nfor a; do out="$a"; done\ncat > /dev/null\n'
        'printf partial > "$out"\necho "Conversion failed!" >&2\nexit 1\n'
    )
    fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setattr(video, "ffmpeg_exe", lambda: str(fake))
    with pytest.raises(DriveILError, match="ffmpeg failed.*Conversion failed") as exc:
        video.write_video(_synthetic(n=5), good)
    assert "\n" not in str(exc.value)
    assert good.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep.mp4", "fake_ffmpeg.sh"]
    # Invalid frames fail before touching anything, too.
    monkeypatch.undo()
    with pytest.raises(DriveILError):
        video.write_video([_synthetic(1)[0], np.zeros((2, 2, 3), np.uint8)], good)
    assert good.read_bytes() == before


def test_render_policy_video(tmp_path: Path) -> None:
    out = tmp_path / "videos" / "random.mp4"
    summary = video.render_policy_video(
        RandomPolicy(), out, "tiny", seed=1, max_steps=3, fps=video.DEFAULT_FPS
    )
    assert summary["path"] == str(out) and out.is_file()
    assert summary["bytes"] == out.stat().st_size > 0
    assert summary["frames"] == summary["steps"] + 1
    assert summary["duration_s"] == pytest.approx(summary["frames"] / video.DEFAULT_FPS)
    assert _count_frames(out)[0] == summary["frames"]
    assert os.access(out, os.R_OK)
