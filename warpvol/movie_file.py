"""Movie files: MP4 / MOV / WebM (ffmpeg) or GIF, checked before anything is rendered and written
frame by frame. :func:`write_movie` encodes frames through imageio: its ffmpeg plugin (the ffmpeg
binary of ``imageio-ffmpeg``) for video, its Pillow plugin for GIF. What renders the frames
(:func:`warpvol.write_orbit`, in-core or on a Dask cluster) is above this module
(:mod:`warpvol.movie`, :mod:`warpvol.distributed.movie`), so both reach the same checks and writer.

Video is H.264 (``.mp4``, ``.mov``) or VP9 (``.webm``) in yuv420p, the pixel format every player
decodes; yuv420p stores colour at half resolution, so width and height must be even. Odd sizes
are refused (not padded or scaled) so the movie is exactly the size asked for.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

__all__ = ["GIF_MAX_BYTES", "GIF_MAX_FPS", "MAX_FRAMES", "MOVIE_FORMATS", "check_frames", "check_movie",
           "check_movie_path", "gif_durations", "write_movie"]

# Constant-quality encodes: crf 18 is about visually lossless for H.264; VP9's scale differs
# (31 is its recommended value at 1080p) and needs -b:v 0 to be constant-quality at all.
_H264 = ("libx264", ["-crf", "18", "-preset", "medium", "-movflags", "+faststart"])
_VP9 = ("libvpx-vp9", ["-crf", "31", "-b:v", "0", "-row-mt", "1"])

#: Output suffix → codec (``None``: GIF, written by Pillow).
MOVIE_FORMATS = {".mp4": _H264, ".mov": _H264, ".webm": _VP9, ".gif": None}


def _valid_suffixes() -> str:
    return ", ".join(sorted(MOVIE_FORMATS))


#: Frames in one orbit: 100000 is 55 minutes at 30 fps (the cameras are made before rendering).
MAX_FRAMES = 100_000

#: The longest side each format takes: x264's limit (16384), VP9's (65536), GIF's 16-bit size fields.
_MAX_SIDE = {".mp4": 16384, ".mov": 16384, ".webm": 65536, ".gif": 65535}

#: A GIF holds every frame in memory until it is written (Pillow's RGB images: 4 bytes a pixel).
GIF_MAX_BYTES = 4 << 30

#: GIF frame times are whole centiseconds in a 16-bit field: at most 655.35 s a frame.
_GIF_MAX_CENTISECONDS = 65535
#: The fastest GIF: browsers (Chromium, Firefox, Safari) play a frame of 0 or 10 ms as 100 ms.
GIF_MAX_FPS = 50.0


def check_movie_path(path, width: int | None = None, height: int | None = None) -> Path:
    """Refuse an output path (and a frame size the format cannot take) before anything is rendered.

    Raises:
        ValueError: The suffix is not one of :data:`MOVIE_FORMATS` (the message lists them);
            the path is a folder; a video format is asked for with an odd width or height
            (yuv420p needs even ones); a side is longer than the encoder takes (16384 for
            H.264, 65536 for VP9, 65535 for GIF), or the frame is larger than ffmpeg reads.
        FileNotFoundError: The folder the movie would go in does not exist.
        PermissionError: That folder cannot be written to.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MOVIE_FORMATS:
        raise ValueError(f"cannot write a movie as {path.name!r}: unsupported suffix {path.suffix or '(none)'!r}; "
                         f"valid suffixes are {_valid_suffixes()}")
    if path.is_dir():
        example = str(path / ("orbit" + suffix))
        raise ValueError(f"output {str(path)!r} is a folder; give a file name such as {example!r}")
    folder = path.parent
    if not folder.is_dir():
        raise FileNotFoundError(f"output folder {str(folder)!r} does not exist" if not folder.exists()
                                else f"output folder {str(folder)!r} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise PermissionError(f"output folder {str(folder)!r} cannot be written to; choose another folder")
    if width is not None and height is not None:
        _check_frame_size(suffix, width, height)
    return path


def _check_frame_size(suffix: str, width: int, height: int) -> None:
    side = _MAX_SIDE[suffix]
    if max(width, height) > side:
        why = {".gif": "GIF stores sizes in 16 bits", ".webm": "VP9's limit"}.get(suffix, "x264's limit")
        raise ValueError(f"{suffix} frames are at most {side} pixels a side ({why}), got {width}x{height}; "
                         "use a smaller size")
    if MOVIE_FORMATS[suffix] is None:
        return
    if width % 2 or height % 2:
        raise ValueError(f"{suffix} movies are yuv420p, which needs an even width and height, got "
                         f"{width}x{height}; use e.g. {width + width % 2}x{height + height % 2}, or write a .gif")
    # ffmpeg refuses an input frame unless (8 w + 1024) (h + 128) < 2**31 (av_image_check_size).
    if (8 * width + 1024) * (height + 128) >= 2**31 - 1:
        raise ValueError(f"a {width}x{height} frame is larger than ffmpeg reads (about 2.6e8 pixels, "
                         "(8 w + 1024) (h + 128) < 2**31); use a smaller size")


def check_movie(path, width: int, height: int, frames: int, fps) -> Path:
    """Everything :func:`write_orbit` needs to know about its output, checked before any work.

    ``path`` and the frame size as :func:`check_movie_path`; ``frames`` an integer in
    1..:data:`MAX_FRAMES`; ``fps`` a positive number (for a GIF 100/65535, a frame time of at most
    655.35 s, to :data:`GIF_MAX_FPS`); a GIF's frames must fit :data:`GIF_MAX_BYTES` of memory.
    """
    path = check_movie_path(path, width, height)
    check_frames(frames)
    fps = _check_fps(fps, path.suffix.lower())
    if path.suffix.lower() == ".gif" and frames * width * height * 4 > GIF_MAX_BYTES:
        need = frames * width * height * 4 / 2**30
        raise ValueError(f"a GIF keeps every frame in memory until it is written: {frames} frames of {width}x{height} "
                         f"need {need:.1f} GiB, over the {GIF_MAX_BYTES / 2**30:g} GiB allowed; write an .mp4 "
                         "or use fewer or smaller frames")
    return path


def check_frames(frames) -> int:
    """``frames`` as an int in 1..:data:`MAX_FRAMES`, or ValueError naming it and the range."""
    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or not 1 <= frames <= MAX_FRAMES:
        raise ValueError(f"frames must be a positive integer up to {MAX_FRAMES} (55 minutes at 30 fps), "
                         f"got {frames!r}")
    return int(frames)


def _check_fps(fps, suffix: str | None = None) -> float:
    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.integer, np.floating)) \
            or not math.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive number of frames per second, got {fps!r}")
    if suffix == ".gif" and math.ceil(100.0 / fps) > _GIF_MAX_CENTISECONDS:
        raise ValueError(f"fps must be at least {100.0 / _GIF_MAX_CENTISECONDS:.6f} for a GIF (a GIF frame "
                         f"lasts at most {_GIF_MAX_CENTISECONDS / 100:g} s), got {fps!r}; write an .mp4 for slower "
                         "movies")
    if suffix == ".gif" and fps > GIF_MAX_FPS:
        raise ValueError(f"fps must be at most {GIF_MAX_FPS:g} for a GIF, got {fps!r}: browsers play a GIF frame "
                         f"shorter than 20 ms as 100 ms, so a faster GIF would play slower; write an .mp4, or a GIF "
                         f"at {GIF_MAX_FPS:g} fps or less")
    return float(fps)


def _rgb(frame, first_shape=None) -> np.ndarray:
    """An (H, W, 3) uint8 copy of an RGB or RGBA frame (alpha dropped)."""
    arr = np.asarray(frame)
    if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] not in (3, 4):
        raise ValueError(f"movie frames must be (H, W, 3) or (H, W, 4) uint8 arrays, got {arr.shape} {arr.dtype}; "
                         "render with dtype='uint8'")
    if first_shape is not None and arr.shape[:2] != first_shape:
        raise ValueError(f"every frame must be {first_shape[1]}x{first_shape[0]} like the first, got "
                         f"{arr.shape[1]}x{arr.shape[0]}")
    # Always a copy: the caller may reuse its buffer for the next frame (render_many with
    # reuse_buffers=True) and the GIF writer keeps every frame until it closes; imageio's
    # writers happen to copy too, but that is theirs to change.
    return np.array(arr[..., :3], order="C")


def gif_durations(fps: float, frames: int) -> list[int]:
    """Each GIF frame's duration in ms (whole centiseconds, GIF's unit) for ``frames`` at ``fps``.

    Frame i ends at ``round(100 (i + 1) / fps)`` cs, so the times alternate where 1000 / fps is
    not a whole number of centiseconds (30 fps: 30, 40, 30 ms, ...) and the movie plays at
    ``fps`` on average: 120 frames at 30 fps last 4.00 s. One rounded time for all would play
    at another rate (30 ms a frame is 33.3 fps).
    """
    ends = [round(100.0 * i / fps) for i in range(frames + 1)]
    return [10 * (b - a) for a, b in zip(ends, ends[1:])]


class _Writer:
    """One open movie: ``append(rgb)`` per frame, ``close()``, then ``verify()`` what was written."""

    def __init__(self, path: Path, suffix: str, fps: float):
        self._path = path
        self._codec = MOVIE_FORMATS[suffix]
        self._count = 0
        if self._codec is None:
            # Pillow itself (as imageio's plugin would call it): a failed save is then not
            # retried by the plugin's __del__, which printed a second traceback.
            self._frames = []
            self._fps = fps  # durations in whole centiseconds, made at close (gif_durations)
        else:
            import imageio.v2 as iio2  # noqa: PLC0415  (kept out of `import warpvol`)

            name, params = self._codec
            # macro_block_size=1: imageio would otherwise rescale to multiples of 16;
            # quality=None: the crf in output_params decides the quality instead.
            self._file = iio2.get_writer(path, format="FFMPEG", mode="I", fps=fps, codec=name,
                                         pixelformat="yuv420p", quality=None, macro_block_size=1,
                                         output_params=list(params), ffmpeg_log_level="error")

    @property
    def encoder(self) -> str:
        return "Pillow (GIF)" if self._codec is None else f"ffmpeg ({self._codec[0]})"

    def append(self, rgb: np.ndarray) -> None:
        if self._codec is None:
            from PIL import Image  # noqa: PLC0415

            self._frames.append(Image.fromarray(rgb))
        else:
            self._file.append_data(rgb)
        self._count += 1

    def close(self) -> None:
        if self._codec is not None:
            self._file.close()
            return
        frames, self._frames = self._frames, []
        more = {"save_all": True, "append_images": frames[1:]} if len(frames) > 1 else {}
        ms = gif_durations(self._fps, len(frames))  # Pillow would truncate other ms to centiseconds
        frames[0].save(self._path, format="GIF", duration=ms if len(frames) > 1 else ms[0], loop=0,
                       **more)  # loop=0: forever

    def verify(self) -> None:
        """Raise OSError unless the file holds the frames appended: imageio does not check
        ffmpeg's exit status, so a refused size or a full disk left an empty or cut movie."""
        size = self._path.stat().st_size if self._path.exists() else 0
        got = self._frames_in_file() if size else 0
        # Pillow stores identical consecutive frames as one longer frame, so a GIF may hold fewer.
        ok = 1 <= got <= self._count if self._codec is None else got == self._count
        if not ok:
            held = "nothing" if not size else f"{size} bytes that hold {got} readable frame(s)"
            raise OSError(f"{self.encoder} wrote {held} for {self._count} frames: the encoder refused the "
                          "movie or the disk is full (the encoder's own messages, if any, are above)")

    def _frames_in_file(self) -> int:
        try:
            if self._codec is None:
                from PIL import Image  # noqa: PLC0415

                with open(self._path, "rb") as fh:
                    fh.seek(-1, os.SEEK_END)
                    if fh.read(1) != b";":  # the GIF trailer: a cut file lacks it
                        return 0
                with Image.open(self._path) as im:
                    n = int(getattr(im, "n_frames", 1)) if im.format == "GIF" else 0
                    for i in range(n):  # every frame decodes (a cut one raises)
                        im.seek(i)
                        im.load()
                    return n
            import imageio_ffmpeg  # noqa: PLC0415

            return int(imageio_ffmpeg.count_frames_and_secs(str(self._path))[0])
        except Exception:  # noqa: BLE001  (an unreadable file holds no frames)
            return 0


def write_movie(path, frames, fps: float = 30, n_frames: int | None = None, progress: bool = True) -> Path:
    """Encode ``frames`` into a movie at ``path`` (.mp4, .mov, .webm or .gif); returns the path.

    Frames are taken one at a time and copied before the next is asked for, so an iterable that
    reuses one buffer (``render_many(..., reuse_buffers=True)``) is safe. The movie is written
    to a hidden file beside ``path``, read back (it must hold every frame: ffmpeg's exit status
    alone is not reported by imageio) and only then moved into place: a refused encode, a full
    disk or an interruption leaves no movie (and an existing file at ``path`` untouched).

    Args:
        path: Output file; its suffix picks the format (see :data:`MOVIE_FORMATS`).
        frames: Iterable of (H, W, 3) or (H, W, 4) uint8 images, row 0 at the top, all one size.
            RGBA frames should be opaque or premultiplied: alpha is dropped, which shows a
            premultiplied frame on black.
        fps: Frames per second (> 0). A GIF takes 100/65535 to :data:`GIF_MAX_FPS` (50): its
            frame times are whole centiseconds, alternated so that it plays at ``fps`` on
            average (30 fps: 30, 40, 30 ms; see :func:`gif_durations`), and browsers play frames
            shorter than 20 ms as 100 ms. Pillow
            stores a run of identical consecutive frames as one longer frame: a GIF plays for
            the same time but may hold fewer frames than were written (an orbit's frames
            differ, so it holds them all).
        n_frames: Number of frames, for the progress bar only (``len(frames)`` when it has one).
        progress: Show a tqdm progress bar (on stderr).

    Raises:
        ValueError: Unknown suffix, a folder as ``path``, no frames, frames of the wrong type
            or of differing sizes, a size the format cannot take, or a bad fps.
        FileNotFoundError: The output folder does not exist.
        OSError: ffmpeg or Pillow failed to write, or wrote a movie without all the frames.
    """
    from tqdm.auto import tqdm  # noqa: PLC0415

    path = check_movie_path(path)
    suffix = path.suffix.lower()
    fps = _check_fps(fps, suffix)
    if n_frames is None and hasattr(frames, "__len__"):
        n_frames = len(frames)
    it = iter(frames)
    try:
        first = _rgb(next(it))
    except StopIteration:
        raise ValueError("no frames to write") from None
    shape = first.shape[:2]
    check_movie_path(path, shape[1], shape[0])
    tmp = path.with_name(f".{path.stem}.partial-{os.getpid()}{path.suffix}")
    bar = tqdm(total=n_frames, unit="frame", desc=path.name, disable=not progress, leave=False)
    writer = None
    try:
        writer = _Writer(tmp, suffix, fps)
        writer.append(first)
        bar.update(1)
        for frame in it:  # each frame is copied (by _rgb) before the next is asked for
            writer.append(_rgb(frame, shape))
            bar.update(1)
        done, writer = writer, None
        try:
            done.close()
        except OSError as exc:
            raise OSError(f"{done.encoder} could not finish the movie: {_first_line(exc)}") from exc
        done.verify()
        os.replace(tmp, path)
    except BaseException as exc:  # KeyboardInterrupt too: never leave the partial file behind
        if writer is not None:
            try:
                writer.close()
            except BaseException:  # noqa: BLE001  (the first error is the one to report)
                pass
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and writer is not None:  # ffmpeg stopped taking frames
            raise OSError(f"{writer.encoder} stopped taking frames after {writer._count}: {_first_line(exc)} (the "
                          "encoder refused the movie or the disk is full; its own messages, if any, are above)"
                          ) from exc
        raise
    finally:
        bar.close()
    return path


def _first_line(exc: BaseException) -> str:
    """imageio's errors carry the whole ffmpeg command line and log; the first line says what failed."""
    return next((line.strip() for line in str(exc).splitlines() if line.strip()), type(exc).__name__)
