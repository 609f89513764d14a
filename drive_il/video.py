"""Off-screen frames -> browser-playable video.

Frames come from ``make_env(preset, render=True)`` (``render_mode="rgb_array"`` with
``offscreen_rendering=True``; ``SDL_VIDEODRIVER=dummy`` is never set, since highway-env then draws
black frames). Each frame gets a dark banner on top with the policy name, the step, the action
just taken (:data:`drive_il.features.ACTIONS`), the ego speed in m/s and the return so far.

Timing: one frame per policy step (1 Hz of simulated time) plus the reset frame; highway-env's
intermediate simulation frames are not rendered (that also saves CPU). The default
``fps=DEFAULT_FPS`` (4) plays a 30-step ``fast`` episode (31 frames) in about 8 s, i.e. 4x real
time; pass ``fps=1`` for real time.

Encoding uses the ffmpeg binary bundled with imageio-ffmpeg (OpenCV's wheel cannot write H.264,
and its ``mp4v`` does not play in browsers):

* ``.mp4``  -> H.264 (libx264, yuv420p, ``-movflags +faststart``);
* ``.webm`` -> VP9 (libvpx-vp9), if this ffmpeg has that encoder, else :class:`DriveILError`.

Frames are padded to even dimensions (yuv420p needs them). The video is written to a temporary
file in the destination directory and renamed into place, so a failed write never leaves a
partial file nor clobbers an existing one.
"""

from __future__ import annotations

import contextlib
import functools
import os
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from drive_il.envs import get_preset, make_env
from drive_il.errors import DriveILError
from drive_il.spaces import ACTIONS

DEFAULT_FPS = 4
"""Frames per second of written videos: one frame is one policy step (1 s simulated)."""
BLANK_STD = 2.0
"""A frame whose pixel standard deviation is below this is considered blank."""
BANNER_HEIGHT = 28
"""[px] height of the annotation banner drawn above each rendered frame."""
SUFFIXES = (".mp4", ".webm")

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_FONT_SCALE = 0.5
_BANNER_BG = (32, 32, 32)
_TEXT = (240, 240, 240)
_CRASH = (255, 70, 70)  # RGB

# ffmpeg output arguments per container (after the raw-video input).
_CODEC_ARGS: dict[str, list[str]] = {
    ".mp4": [
        "-c:v", "libx264", "-preset", "medium", "-crf", "23", "-pix_fmt", "yuv420p",
        "-movflags", "+faststart", "-f", "mp4",
    ],
    ".webm": [
        "-c:v", "libvpx-vp9", "-b:v", "0", "-crf", "32", "-deadline", "good", "-cpu-used", "4",
        "-row-mt", "1", "-pix_fmt", "yuv420p", "-f", "webm",
    ],
}  # fmt: skip
_ENCODER = {".mp4": "libx264", ".webm": "libvpx-vp9"}


def frame_is_blank(frame: np.ndarray, threshold: float = BLANK_STD) -> bool:
    """True if ``frame`` is empty or (nearly) uniform: pixel standard deviation below
    ``threshold``. highway-env draws all-black frames when its viewer is disabled."""
    a = np.asarray(frame)
    return a.size == 0 or float(a.std()) < threshold


def annotate_frame(
    frame: np.ndarray,
    *,
    policy: str,
    step: int,
    action: int | None,
    speed: float,
    ret: float,
    crashed: bool = False,
) -> np.ndarray:
    """Return ``frame`` (H, W, 3) with a banner of height :data:`BANNER_HEIGHT` on top:
    ``<policy> | step <k> | <ACTION> | <speed> m/s | return <R>`` and, if ``crashed``, CRASHED.
    ``action=None`` (the reset frame) shows ``-``."""
    img = np.ascontiguousarray(frame, dtype=np.uint8)
    h, w = img.shape[:2]
    out = np.empty((h + BANNER_HEIGHT, w, 3), dtype=np.uint8)
    out[:BANNER_HEIGHT] = _BANNER_BG
    out[BANNER_HEIGHT:] = img[..., :3]
    name = "-" if action is None else ACTIONS[action]
    text = f"{policy} | step {step} | {name} | {speed:4.1f} m/s | return {ret:.2f}"
    baseline = BANNER_HEIGHT - 9
    cv2.putText(out, text, (6, baseline), _FONT, _FONT_SCALE, _TEXT, 1, cv2.LINE_AA)
    if crashed:
        (tw, _), _ = cv2.getTextSize("CRASHED", _FONT, _FONT_SCALE, 2)
        cv2.putText(
            out, "CRASHED", (w - tw - 6, baseline), _FONT, _FONT_SCALE, _CRASH, 2, cv2.LINE_AA
        )
    return out


def _render(env: Any, preset: str) -> np.ndarray:
    frame = env.render()
    # Rendering sets highway-env's auto-render flag, which would also draw (and discard) every
    # intermediate simulation frame of the next step; only policy steps are kept, so turn it off.
    env.unwrapped.enable_auto_render = False
    if frame is None or frame_is_blank(frame):
        raise DriveILError(
            f"the renderer produced a blank frame (preset {preset!r}); is SDL_VIDEODRIVER=dummy "
            f"set? (it is {os.environ.get('SDL_VIDEODRIVER')!r}; highway-env then draws black)"
        )
    return np.asarray(frame)


def _speed(env: Any) -> float:
    v = env.unwrapped.vehicle
    return float(v.speed * np.cos(v.heading))


def record_episode(
    policy: Any,
    preset: str = "fast",
    *,
    seed: int,
    obs_type: str = "features",
    max_steps: int | None = None,
) -> tuple[list[np.ndarray], dict[str, Any]]:
    """Run one episode of ``policy`` with rendering and collect annotated RGB frames.

    The env is ``make_env(preset, obs_type=obs_type, render=True)`` reset with ``seed``; actions
    come from ``policy.act(obs, env, rng)`` with ``rng = np.random.default_rng(seed)``. The
    episode stops when it terminates, is truncated or after ``max_steps`` policy steps.

    Returns ``(frames, summary)``: ``steps + 1`` uint8 frames of shape
    ``(screen_height + BANNER_HEIGHT, screen_width, 3)`` (the reset frame first) and a dict with
    ``policy, seed, preset, obs_type, steps, return, crashed, terminated, truncated, frames``.
    Raises :class:`DriveILError` if the renderer produces blank frames.
    """
    if max_steps is not None and max_steps < 0:
        raise DriveILError(f"max_steps must be >= 0, got {max_steps}")
    preset_name = get_preset(preset).name
    name = str(getattr(policy, "name", type(policy).__name__))
    rng = np.random.default_rng(seed)
    env: Any = make_env(preset, obs_type=obs_type, render=True)
    try:
        obs, _ = env.reset(seed=seed)
        ret, steps = 0.0, 0
        crashed = terminated = truncated = False

        def frame(action: int | None) -> np.ndarray:
            raw = _render(env, preset_name)
            return annotate_frame(
                raw, policy=name, step=steps, action=action, speed=_speed(env), ret=ret,
                crashed=crashed,
            )  # fmt: skip

        frames = [frame(None)]
        while not (terminated or truncated) and (max_steps is None or steps < max_steps):
            action = int(policy.act(obs, env, rng))
            obs, r, terminated, truncated, info = env.step(action)
            ret += float(r)
            steps += 1
            crashed = bool(info.get("crashed", env.unwrapped.vehicle.crashed))
            frames.append(frame(action))
    finally:
        env.close()
    summary = {
        "policy": name,
        "seed": int(seed),
        "preset": preset_name,
        "obs_type": obs_type,
        "steps": steps,
        "return": ret,
        "crashed": crashed,
        "terminated": bool(terminated),
        "truncated": bool(truncated),
        "frames": len(frames),
    }
    return frames, summary


def ffmpeg_exe() -> str:
    """Path of imageio-ffmpeg's bundled ffmpeg (or the one ``IMAGEIO_FFMPEG_EXE`` names)."""
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


@functools.lru_cache(maxsize=8)
def _encoders(exe: str) -> str:
    res = subprocess.run(
        [exe, "-hide_banner", "-encoders"], capture_output=True, text=True, check=False
    )
    return res.stdout


def has_encoder(encoder: str) -> bool:
    """Whether the ffmpeg used by :func:`write_video` has ``encoder`` (e.g. ``libvpx-vp9``)."""
    return any(line.split()[1:2] == [encoder] for line in _encoders(ffmpeg_exe()).splitlines())


def _check_suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise DriveILError(
            f"unsupported video extension {path.suffix or '(none)'!r} for {path}; "
            f"use {' or '.join(SUFFIXES)}"
        )
    return suffix


def _stack_frames(frames: Sequence[np.ndarray]) -> np.ndarray:
    """Validate frames and return them as one (N, H, W, 3) uint8 array with even H and W."""
    if len(frames) == 0:
        raise DriveILError("no frames to write")
    shape = np.shape(frames[0])
    if len(shape) != 3 or shape[2] not in (3, 4) or shape[0] == 0 or shape[1] == 0:
        raise DriveILError(f"frames must be (H, W, 3) RGB arrays, got shape {shape}")
    for i, f in enumerate(frames):
        if np.shape(f) != shape:
            raise DriveILError(f"frame {i} has shape {np.shape(f)}, frame 0 has {shape}")
    arr = np.stack([np.asarray(f)[..., :3] for f in frames])
    if arr.dtype != np.uint8:
        if np.issubdtype(arr.dtype, np.floating) and arr.size and arr.max() <= 1.0:
            arr = arr * 255.0
        arr = np.clip(arr, 0, 255).astype(np.uint8)
    pad_h, pad_w = shape[0] % 2, shape[1] % 2
    if pad_h or pad_w:
        arr = np.pad(arr, ((0, 0), (0, pad_h), (0, pad_w), (0, 0)), mode="edge")
    return np.ascontiguousarray(arr)


def write_video(
    frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float = DEFAULT_FPS
) -> Path:
    """Write RGB ``frames`` (equal shapes, uint8 or floats in [0, 1]) to ``path``.

    ``.mp4`` gives H.264 (yuv420p, faststart), ``.webm`` gives VP9; both play in browsers. Odd
    frame sizes are padded by one edge pixel. Missing parent directories are created. Encodes
    into a temporary file next to ``path`` and renames it into place: on failure
    (:class:`DriveILError`, one line) no partial file is left and an existing ``path`` is intact.
    Returns ``path`` as a :class:`~pathlib.Path`.
    """
    path = Path(path)
    suffix = _check_suffix(path)
    if not fps > 0:
        raise DriveILError(f"fps must be > 0, got {fps}")
    arr = _stack_frames(frames)
    exe = ffmpeg_exe()
    if suffix == ".webm" and not has_encoder(_ENCODER[suffix]):
        raise DriveILError(f"this ffmpeg ({exe}) has no libvpx-vp9 encoder; write .mp4 instead")
    if path.is_dir():
        raise DriveILError(f"cannot write video to {path}: it is a directory")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
        os.close(fd)
    except OSError as e:
        raise DriveILError(f"cannot write video to {path}: {e.strerror or e}") from None
    tmp = Path(tmp_name)
    n, h, w, _ = arr.shape
    cmd = [
        exe, "-y", "-hide_banner", "-loglevel", "error", "-nostdin",
        "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "pipe:0",
        "-an", *_CODEC_ARGS[suffix], str(tmp),
    ]  # fmt: skip
    try:
        try:
            res = subprocess.run(cmd, input=arr.tobytes(), capture_output=True, check=False)
        except OSError as e:
            raise DriveILError(f"cannot run ffmpeg ({exe}): {e.strerror or e}") from None
        if res.returncode != 0 or not tmp.exists() or tmp.stat().st_size == 0:
            lines = res.stderr.decode(errors="replace").strip().splitlines()
            detail = lines[-1].strip() if lines else f"exit code {res.returncode}"
            raise DriveILError(f"ffmpeg failed to write {path}: {detail}")
        os.chmod(tmp, 0o644)
        try:
            os.replace(tmp, path)
        except OSError as e:
            raise DriveILError(f"cannot write video to {path}: {e.strerror or e}") from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return path


def read_frames(path: str | os.PathLike) -> list[np.ndarray]:
    """The RGB frames of a video file written by :func:`write_video` (decoded by OpenCV)."""
    cap = cv2.VideoCapture(str(path))
    frames = []
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
    finally:
        cap.release()
    if not frames:
        raise DriveILError(f"cannot read video frames from {path}")
    return frames


def _tile(
    frames: Sequence[np.ndarray], t: int, summary: dict[str, Any], scale: float
) -> np.ndarray:
    """Frame ``t`` of one episode (its last frame once it has ended), scaled, under a caption
    ``<policy> | return R`` and framed red from the step it crashed."""
    last = len(frames) - 1
    img = np.asarray(frames[min(t, last)])[..., :3]
    if scale != 1.0:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    h, w = img.shape[:2]
    out = np.empty((h + BANNER_HEIGHT, w, 3), dtype=np.uint8)
    out[:BANNER_HEIGHT] = _BANNER_BG
    out[BANNER_HEIGHT:] = img
    crashed = bool(summary.get("crashed")) and t >= last
    text = f"{summary['policy']} | return {summary['return']:.2f}"
    cv2.putText(out, text, (6, BANNER_HEIGHT - 9), _FONT, _FONT_SCALE, _TEXT, 1, cv2.LINE_AA)
    if crashed:
        cv2.rectangle(out, (0, 0), (w - 1, h + BANNER_HEIGHT - 1), _CRASH, 4)
    return out


def grid_frames(
    episodes: Sequence[tuple[Sequence[np.ndarray], dict[str, Any]]],
    *,
    columns: int = 2,
    scale: float = 0.5,
) -> list[np.ndarray]:
    """Episodes of :func:`record_episode` side by side, one tile each in a grid of ``columns``,
    step by step; an episode that ended early holds its last frame (framed red if it crashed).
    Every tile is captioned with its policy and episode return."""
    if not episodes:
        raise DriveILError("no episodes to tile")
    if columns < 1:
        raise DriveILError(f"columns must be >= 1, got {columns}")
    n = max(len(f) for f, _ in episodes)
    rows = -(-len(episodes) // columns)
    out = []
    for t in range(n):
        tiles = [_tile(f, t, s, scale) for f, s in episodes]
        blank = np.zeros_like(tiles[0])
        tiles += [blank] * (rows * columns - len(tiles))
        grid = [np.concatenate(tiles[r * columns : (r + 1) * columns], axis=1) for r in range(rows)]
        out.append(np.concatenate(grid, axis=0))
    return out


def render_policy_video(
    policy: Any,
    out_path: str | os.PathLike,
    preset: str = "fast",
    *,
    seed: int,
    obs_type: str = "features",
    max_steps: int | None = None,
    fps: float = DEFAULT_FPS,
) -> dict[str, Any]:
    """:func:`record_episode` then :func:`write_video`; returns the episode summary plus
    ``path``, ``fps``, ``duration_s`` (video length) and ``bytes``. The extension is checked
    before the episode is run."""
    _check_suffix(Path(out_path))
    frames, summary = record_episode(
        policy, preset, seed=seed, obs_type=obs_type, max_steps=max_steps
    )
    path = write_video(frames, out_path, fps=fps)
    summary.update(path=str(path), fps=fps, duration_s=len(frames) / fps, bytes=path.stat().st_size)
    return summary
