"""Animations of robot trajectories as files: GIF, WebP (Pillow) or MP4 (imageio-ffmpeg, the ``video`` extra).

A trajectory plays at :data:`STEP_SECONDS` per step and rests on its last frame for
:data:`END_PAUSE_SECONDS` before it loops (GIF, WebP) or ends (MP4). Encoded files are
cached beside the frames (:func:`feeding_animation_file`), keyed like the frames plus
the format and the timing, so the web app serves a query's animations without
rendering or encoding them again.
"""

from __future__ import annotations

import io
import os
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from alignpref.errors import InvalidInputError, ResourceUnavailableError

ANIMATION_FORMATS = ("gif", "webp", "mp4")
"""File formats an animation can be written in (the file name's suffix chooses)."""

MEDIA_TYPES = {"gif": "image/gif", "webp": "image/webp", "mp4": "video/mp4"}

STEP_SECONDS = 0.2
"""Playback time of one trajectory step (s): a 20-step trajectory plays in 4 s."""

END_PAUSE_SECONDS = 1.0
"""How long the last frame stays (s)."""

_WEBP_QUALITY = 85


def animation_format(name: str | os.PathLike[str], argument: str = "out") -> str:
    """The format (one of :data:`ANIMATION_FORMATS`) named by a file's suffix or by itself."""
    text = os.fspath(name)
    suffix = Path(text).suffix.lower().lstrip(".") or text.lower()
    if suffix not in ANIMATION_FORMATS:
        raise InvalidInputError(
            argument, f"cannot write an animation as {text!r}; give a file ending in .gif, .webp or .mp4"
        )
    return suffix


def _checked_frames(frames: object) -> NDArray[np.uint8]:
    array = np.asarray(frames)
    if array.dtype != np.uint8 or array.ndim != 4 or array.shape[-1] != 3 or array.shape[0] < 1:
        raise InvalidInputError("frames", f"expected uint8 RGB frames (F, H, W, 3), got {array.dtype} {array.shape}")
    return array


def encode_animation(frames: object, fmt: str, *, frame_seconds: float, end_pause: float = END_PAUSE_SECONDS) -> bytes:
    """``frames`` (F, H, W, 3) uint8 as an animation file of format ``fmt``, ``frame_seconds`` per frame."""
    array = _checked_frames(frames)
    fmt = animation_format(fmt, "fmt")
    if not frame_seconds > 0 or not end_pause >= 0:
        raise InvalidInputError("frame_seconds", f"expected frame_seconds > 0 and end_pause >= 0, got {frame_seconds}")
    if fmt == "mp4":
        return _encode_mp4(array, frame_seconds, end_pause)
    from PIL import Image

    images = [Image.fromarray(frame) for frame in array]
    milliseconds = [round(1000 * frame_seconds)] * len(images)
    milliseconds[-1] += round(1000 * end_pause)
    buffer = io.BytesIO()
    options = {"quality": _WEBP_QUALITY, "method": 4} if fmt == "webp" else {"optimize": False}
    images[0].save(
        buffer,
        format=fmt.upper(),
        save_all=True,
        append_images=images[1:],
        duration=milliseconds,
        loop=0,
        **options,
    )
    return buffer.getvalue()


def _encode_mp4(frames: NDArray[np.uint8], frame_seconds: float, end_pause: float) -> bytes:
    try:
        import imageio_ffmpeg  # type: ignore[import-untyped]  # (it ships no type hints)
    except ImportError as exc:
        raise ResourceUnavailableError(
            "writing MP4 needs imageio-ffmpeg: pip install 'alignpref[video]' (or write .gif or .webp)"
        ) from exc
    height, width = frames.shape[1:3]
    if height % 2 or width % 2:
        raise InvalidInputError("frames", f"MP4 (H.264) needs an even width and height, got {width}x{height}")
    fps = 1.0 / frame_seconds
    held = [frames[-1]] * round(end_pause * fps)
    with tempfile.TemporaryDirectory(prefix="alignpref-mp4-") as scratch:
        path = Path(scratch) / "animation.mp4"
        writer = imageio_ffmpeg.write_frames(
            str(path), (width, height), fps=fps, codec="libx264", quality=7, macro_block_size=2
        )
        writer.send(None)
        for frame in [*frames, *held]:
            writer.send(np.ascontiguousarray(frame))
        writer.close()
        return path.read_bytes()


def write_animation(
    frames: object, path: str | os.PathLike[str], *, frame_seconds: float, end_pause: float = END_PAUSE_SECONDS
) -> Path:
    """Write ``frames`` (F, H, W, 3) to ``path`` in the format its suffix names; return the path."""
    target = Path(path)
    data = encode_animation(frames, animation_format(target), frame_seconds=frame_seconds, end_pause=end_pause)
    partial = target.with_name(f".{target.name}.{os.getpid()}.partial")
    partial.write_bytes(data)
    os.replace(partial, target)
    return target


def item_animation_file(display: object, item: int, fmt: str = "webp", *, cached_only: bool = False) -> Path | None:
    """The cached animation of ``item`` of a trajectory display, or ``None`` if the display has no robot motion.

    With ``cached_only``, ``None`` too when the animation is not cached yet (nothing is rendered).
    Raises :class:`~alignpref.errors.ResourceUnavailableError` (its subclass
    ``RenderUnavailableError``) when the robot cannot be drawn here.
    """
    from alignpref.domains.base import TrajectoryDisplay

    if not isinstance(display, TrajectoryDisplay) or display.motion is None:
        return None
    joint_angles = np.asarray(display.motion.joint_angles)
    if not 0 <= item < len(joint_angles):
        raise InvalidInputError("item", f"expected an item in 0..{len(joint_angles) - 1}, got {item!r}")
    try:
        return feeding_animation_file(display.motion.robot, joint_angles[item], fmt, cached_only=cached_only)
    except ImportError as exc:
        raise ResourceUnavailableError(f"drawing the robot needs the feeding extra ({exc.name} is missing)") from exc


def save_query_animations(
    display: object, items: Sequence[int], folder: str | os.PathLike[str], stem: str, fmt: str = "webp"
) -> list[Path]:
    """Copy the animation of each option of a query to ``folder/<stem>-option-<n>.<fmt>`` (n from 1).

    Returns the files, or ``[]`` when the display has no robot motion; raises
    :class:`~alignpref.errors.ResourceUnavailableError` when the robot cannot be drawn here.
    """
    targets = []
    for number, item in enumerate(items, start=1):
        source = item_animation_file(display, int(item), fmt)
        if source is None:
            return []
        target = Path(folder) / f"{stem}-option-{number}.{animation_format(fmt, 'fmt')}"
        partial = target.with_name(f".{target.name}.{os.getpid()}.partial")
        shutil.copyfile(source, partial)
        os.replace(partial, target)
        targets.append(target)
    return targets


def feeding_animation_file(
    arm: str,
    joint_path: object,
    fmt: str = "webp",
    settings: object = None,
    *,
    step_seconds: float = STEP_SECONDS,
    cached_only: bool = False,
) -> Path | None:
    """The cached animation file of one feeding trajectory ``(T+1, 7)`` of ``arm``, rendered and encoded once.

    With ``cached_only``, ``None`` when it is not cached yet (nothing is rendered).

    Raises :class:`~alignpref.domains.feeding.rendering.RenderUnavailableError` when no
    OpenGL backend can render here (and nothing is cached yet).
    """
    from alignpref.domains.feeding.rendering import (
        RenderSettings,
        frames_cache_dir,
        frames_cache_key,
        joint_path_array,
        render_trajectory,
    )

    fmt = animation_format(fmt, "fmt")
    settings = RenderSettings() if settings is None else settings
    if not isinstance(settings, RenderSettings):
        raise InvalidInputError("settings", f"expected RenderSettings, got {type(settings).__name__}")
    if not step_seconds > 0:
        raise InvalidInputError("step_seconds", f"must be > 0, got {step_seconds!r}")
    path = joint_path_array(joint_path)
    timing = f"{step_seconds:g}s-{END_PAUSE_SECONDS:g}s"
    target = frames_cache_dir() / f"{frames_cache_key(arm, path, settings)}-{timing}.{fmt}"
    if not target.is_file():
        if cached_only:
            return None
        frames = render_trajectory(arm, path, settings)
        write_animation(frames, target, frame_seconds=step_seconds / settings.frames_per_step)
    return target
