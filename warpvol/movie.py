"""Movies: an orbit of the camera around a volume, written as MP4 / MOV / WebM (ffmpeg) or GIF.

:func:`write_orbit` renders the frames with :meth:`Renderer.render_many` (on CUDA the march of
frame k + 1 overlaps the copy of frame k) as 8-bit RGB on the background and hands each one to
:func:`~warpvol.movie_file.write_movie` (:mod:`warpvol.movie_file`: the formats, their checks and
the writer); with a Dask client it hands the turn to :mod:`warpvol.distributed.movie`.
"""

from __future__ import annotations

from pathlib import Path

from .camera import orbit_cameras  # re-exported: movies are where users meet it
from .movie_file import (  # noqa: F401  (re-exported: warpvol.movie's names before the split)
    GIF_MAX_BYTES,
    GIF_MAX_FPS,
    MAX_FRAMES,
    MOVIE_FORMATS,
    _check_fps,
    check_frames,
    check_movie,
    check_movie_path,
    gif_durations,
    write_movie,
)

__all__ = ["GIF_MAX_BYTES", "GIF_MAX_FPS", "MAX_FRAMES", "MOVIE_FORMATS", "ORBIT_ELEVATION", "check_frames",
           "check_movie", "check_movie_path", "gif_durations", "orbit_cameras", "write_movie", "write_orbit"]


#: A movie's default elevation, degrees: the turn seen a little from above.
ORBIT_ELEVATION = 15.0


def _streams(volume) -> bool:
    from .streaming.dispatch import streams  # noqa: PLC0415

    return streams(volume, None)


def write_orbit(volume, path, tf=None, *, frames: int = 120, fps: float = 30, azimuth: float = 0.0,
                elevation: float = ORBIT_ELEVATION, zoom: float = 1.0, device=None, progress: bool = True,
                settings=None, client=None, parallel: str = "auto", **setting_kwargs) -> Path:
    """Render one turn of the camera around ``volume`` and write it as a movie; returns the path.

    Frames are 8-bit RGB composited on ``background`` (a render setting, black by default;
    ``None`` gives premultiplied frames, which with alpha dropped are the same as on black),
    rendered with :meth:`Renderer.render_many` so that on CUDA the next frame marches while the
    last is copied and encoded. The path, format, size and settings are all checked before
    anything is rendered.

    Args:
        volume: A :class:`Volume` (or what :func:`as_volume` takes: a path, a (z, y, x) array, a
            ``pyvista.ImageData``), or a :class:`Renderer` to reuse (its transfer function,
            device and default settings; ``tf`` and ``device`` must then be left out).
        path: Output file: ``.mp4`` / ``.mov`` (H.264), ``.webm`` (VP9) or ``.gif``.
        tf: Transfer function or preset name; the modality's default when omitted.
        frames: Number of frames in the turn (the azimuth step is 360° / frames).
        fps: Frames per second; the movie lasts ``frames / fps`` seconds.
        azimuth: Degrees about the up axis of the first frame (0: the front).
        elevation: Degrees above the front view, the same for every frame.
        zoom: As :meth:`Camera.orbit`.
        device: Warp device (``"cpu"``, ``"cuda:0"``); Warp's default when omitted.
        progress: Show a tqdm progress bar.
        settings, **setting_kwargs: :class:`RenderSettings` and fields to change (``width``,
            ``height``, ``blending``, ``background``, ``skip``, ...). ``pixel`` is ``"uint8"``.
        client: A ``distributed.Client``: render on its workers (docs/distributed.md), whole
            frames per worker when the volume fits one, sort-last otherwise (``parallel``:
            ``"auto"``, ``"frames"`` or ``"sort-last"``). ``volume`` may then also be an OME-Zarr
            path or a dask array, which the workers read themselves.

    Raises:
        ValueError: Unknown suffix (the valid ones are listed), odd size for a video, bad
            frames / fps / settings.
        FileNotFoundError: The output folder does not exist.
    """
    from .inputs import as_volume  # noqa: PLC0415
    from .renderer import Renderer, check_volume  # noqa: PLC0415
    from .settings import RenderSettings  # noqa: PLC0415

    if client is not None:  # on a Dask cluster: warpvol/distributed/movie.py
        from .distributed.movie import write_orbit_distributed  # noqa: PLC0415

        return write_orbit_distributed(client, volume, path, tf, frames=frames, fps=fps, azimuth=azimuth,
                                       elevation=elevation, zoom=zoom, device=device, progress=progress,
                                       settings=settings, parallel=parallel, **setting_kwargs)
    if parallel != "auto":
        raise ValueError(f"parallel={parallel!r} needs a Dask client (client=...)")
    path = check_movie_path(path)
    fps = _check_fps(fps, path.suffix.lower())
    check_frames(frames)
    for name in ("pixel", "dtype"):  # dtype: pixel's name before 0.3
        if setting_kwargs.get(name, "uint8") != "uint8":
            raise ValueError(f"movies are made of uint8 frames; {name}={setting_kwargs[name]!r} cannot be used")
    setting_kwargs.pop("dtype", None)
    setting_kwargs["pixel"] = "uint8"
    if isinstance(volume, Renderer):
        if tf is not None or device is not None:
            raise ValueError("give tf and device to the Renderer itself, not to write_orbit")
        renderer = volume
        s = renderer.frame_settings(settings, **setting_kwargs)
    elif _streams(volume):  # a multiscale volume that does not fit in memory: streamed (issue #20)
        if settings is not None and not isinstance(settings, RenderSettings):
            raise TypeError(f"settings must be a warpvol.RenderSettings, got {type(settings).__name__}")
        s = RenderSettings.from_kwargs(settings, **setting_kwargs)
        renderer = Renderer(volume, tf, device=device, settings=s)
    else:
        volume = as_volume(volume, "write_orbit")  # a path, an array or a grid, as render takes them
        check_volume(volume, "write_orbit")  # before the cameras need its bounds
        if settings is not None and not isinstance(settings, RenderSettings):
            raise TypeError(f"settings must be a warpvol.RenderSettings, got {type(settings).__name__}")
        s = RenderSettings.from_kwargs(settings, **setting_kwargs)
        renderer = None
    check_movie(path, s.width, s.height, frames, fps)
    cameras = orbit_cameras(renderer.volume if renderer else volume, int(frames), azimuth=azimuth,
                            elevation=elevation, zoom=zoom)
    if renderer is None:
        renderer = Renderer(volume, tf, device=device, settings=s)
    # write_movie copies each frame before asking for the next, which is what makes the
    # pinned-buffer reuse safe (and saves a host copy per frame).
    images = renderer.render_many(cameras, s, reuse_buffers=True)
    return write_movie(path, images, fps, n_frames=len(cameras), progress=progress)
