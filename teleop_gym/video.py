# Episode videos: a scenario played with one or more controllers, overlaid, with a live strip.
"""Record a scenario to an MP4 (or a GIF where no encoder is installed), with the overlays.

    python -m teleop_gym.video --scenario case2.2 --controller predictive_pd --compare pd \\
        --start 3 --seconds 10 --fps 20 --out clip.mp4

Each column of the video is one controller on the same scenario, seed and channel; its top is
the plant's top view with the overlays of :mod:`teleop_gym.views` (each side's ghost of the
remote arm as last received, force arrows, delays, packet ages, loss, phase), its bottom a strip
of the coordination error ``|q_m - q_s|`` (rad) and of the wall's and the reflected force (N)
over the recorded window, drawn up to the frame's time. The run is the runner's
(:func:`teleop_gym.runner.run_config`), so the recorded numbers are the benchmark's; frames are
taken every ``1 / fps`` s of simulated time. Writing uses imageio (its ffmpeg plugin for MP4,
libx264; Pillow for GIF): ``pip install 'teleop_gym[video]'``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from . import checks, views
from .channel import delay_argument
from .config import TeleopConfig
from .plants import top_view_extent

__all__ = ["encoder_available", "record", "main"]

PANE_W, PANE_H, STRIP_H = 640, 360, 168  # pixels; multiples of 16 for the H.264 encoder


def encoder_available() -> bool:
    """Whether imageio's ffmpeg plugin (an MP4 encoder) is installed."""
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return False
    return True


def _imageio():
    try:
        import imageio.v2 as imageio
    except ImportError as err:
        raise ImportError(
            "videos are written with imageio: pip install 'teleop_gym[video]'"
        ) from err
    return imageio


class _Column:
    """One controller's recording: the strip's series (every tick of the window) and, per
    frame, the arms' joint angles and the overlay; the top view is drawn when the video is
    composed, from a plant of the same backend placed at those angles, so a long video keeps
    no images in memory."""

    def __init__(self, label: str, config: TeleopConfig) -> None:
        self.label = label
        self.config = config
        self.t: list[float] = []
        self.coordination: list[float] = []
        self.contact: list[float] = []
        self.reflected: list[float] = []
        self.frames: list[tuple[np.ndarray, np.ndarray, views.Overlay]] = []
        self.frame_index: list[int] = []  # index into the series of each frame's tick
        self.plant = None

    def view(self, i: int) -> tuple[np.ndarray, views.Overlay, tuple]:
        """The top view of frame ``i``, its overlay and the view's extent (m)."""
        if self.plant is None:
            from .plants import make_plant

            self.plant = make_plant(self.config.backend, **self.config.plant_kwargs())
        q_m, q_s, overlay = self.frames[i]
        self.plant.reset(q_m, q_s)
        extent = top_view_extent(self.plant.master_base, self.plant.slave_base, PANE_W, PANE_H)
        return self.plant.render_rgb(PANE_W, PANE_H), overlay, extent

    def close(self) -> None:
        if self.plant is not None:
            self.plant.close()
            self.plant = None


def _capture(column: _Column, every: int, first: int, last: int):
    """The runner observer: samples the strip every tick of the window, a frame every
    ``every`` ticks, and ends the run with the window."""

    def observe(system, tick) -> bool:
        k = tick.k
        if k < first:
            return False
        plant = system.plant
        q_m, _, q_s, _ = plant.state()
        force = np.asarray(plant.contact_force(), dtype=float)[:2]
        column.t.append((k + 1) * system.dt)  # the state after the tick, as the overlay
        column.coordination.append(float(np.linalg.norm(q_m - q_s)))
        column.contact.append(float(np.linalg.norm(force)))
        if (k - first) % every == 0:
            overlay = views.overlay_of(system, tick)
            column.reflected.append(float(np.linalg.norm(overlay.master.force)))
            column.frames.append((q_m, q_s, overlay))
            column.frame_index.append(len(column.t) - 1)
        else:
            column.reflected.append(float(np.linalg.norm(views.reflected_force(system, tick))))
        return k >= last

    return observe


class _Composer:
    """One figure for every frame: static parts drawn once, the view, overlays and strip
    lines blitted per frame (matplotlib's animation technique; about 10x faster)."""

    def __init__(self, columns: list[_Column], window: tuple[float, float]) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.ticker import MaxNLocator

        n = len(columns)
        width, height = PANE_W * n, PANE_H + STRIP_H
        self.fig = Figure(figsize=(width / 100, height / 100), dpi=100)
        self.canvas = FigureCanvasAgg(self.fig)
        top = PANE_H / height
        peak_force = max(1.0, *(max(c.contact + c.reflected, default=0.0) for c in columns))
        peak_coord = max(0.05, *(max(c.coordination, default=0.0) for c in columns))
        self.columns, self.panes = columns, []
        for j, column in enumerate(columns):
            image, _, extent = column.view(0)
            ax = self.fig.add_axes((j / n, 1 - top, 1 / n, top))
            im = ax.imshow(image, extent=extent, origin="upper", interpolation="nearest",
                           aspect="auto", animated=True)  # fmt: skip
            ax.set_xlim(extent[0], extent[1])
            ax.set_ylim(extent[2], extent[3])
            ax.set_axis_off()
            strip = self.fig.add_axes((j / n + 0.07 / n, 0.1, 0.84 / n, (1 - top) - 0.15))
            (coord,) = strip.plot([], [], color="k", lw=1.2, label="|q_m - q_s| (rad)",
                                  animated=True)  # fmt: skip
            strip.set_xlim(*window)
            strip.set_ylim(0, 1.1 * peak_coord)
            strip.set_xlabel("time (s)", fontsize=7, labelpad=1)
            strip.tick_params(labelsize=6, pad=1)
            strip.yaxis.set_major_locator(MaxNLocator(3))
            twin = strip.twinx()
            (contact,) = twin.plot([], [], color=views.CONTACT_RGB, lw=1.0, label="contact (N)",
                                   animated=True)  # fmt: skip
            (reflected,) = twin.plot([], [], color=views.REFLECTED_RGB, lw=1.0,
                                     label="reflected (N)", animated=True)  # fmt: skip
            twin.set_ylim(0, 1.1 * peak_force)
            twin.tick_params(labelsize=6, pad=1)
            twin.yaxis.set_major_locator(MaxNLocator(3))
            cursor = strip.axvline(window[0], color="0.5", lw=0.8, animated=True)
            handles = [coord, contact, reflected]
            strip.legend(handles=handles, fontsize=6, loc="upper left", ncol=3, frameon=False)
            strip.set_title(column.label, fontsize=8, pad=2)
            self.panes.append((ax, im, strip, twin, coord, contact, reflected, cursor))
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(self.fig.bbox)

    def frame(self, i: int) -> np.ndarray:
        self.canvas.restore_region(self.background)
        for column, pane in zip(self.columns, self.panes, strict=True):
            ax, im, strip, twin, coord, contact, reflected, cursor = pane
            image, overlay, _ = column.view(i)
            im.set_data(image)
            ax.draw_artist(im)
            for artist in views.draw_overlay(ax, overlay):
                ax.draw_artist(artist)
                artist.remove()
            end = column.frame_index[i] + 1
            t = column.t[:end]
            coord.set_data(t, column.coordination[:end])
            contact.set_data(t, column.contact[:end])
            reflected.set_data(t, column.reflected[:end])
            cursor.set_xdata([t[-1], t[-1]])
            for axes, artist in ((strip, coord), (strip, cursor), (twin, contact),
                                 (twin, reflected)):  # fmt: skip
                axes.draw_artist(artist)
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()


def record(
    config: TeleopConfig | Sequence[TeleopConfig],
    out: str | Path,
    *,
    seed: int = 0,
    start: float = 0.0,
    seconds: float | None = None,
    fps: int = 20,
    progress: bool = False,
    still: str | Path | None = None,
) -> Path:
    """Play each config (one column each) and write the video; returns the path written.

    ``start`` (s): the first frame's time; ``seconds``: the recorded length (default: to the
    end of the run); ``fps``: frames per simulated second (the video plays in real time). An
    ``.mp4`` needs imageio's ffmpeg plugin; without it a ``.gif`` beside it is written instead
    (with a message), and a ``.gif`` path always writes a GIF. ``still``: also write the
    middle frame as a PNG there.
    """
    from .runner import run_config

    configs = [config] if isinstance(config, TeleopConfig) else list(config)
    if not configs or not all(isinstance(c, TeleopConfig) for c in configs):
        raise ValueError(
            f"config must be a TeleopConfig or a list of them, actual value: {config!r}"
        )
    if isinstance(fps, bool) or not isinstance(fps, int) or not 1 <= fps <= 100:
        raise ValueError(f"fps must be an int in [1, 100], actual value: {fps!r}")
    start = checks.nonnegative("start", start, "s")
    if seconds is not None:
        seconds = checks.positive("seconds", seconds, "s")
    out = Path(out)
    if out.suffix not in (".mp4", ".gif"):
        raise ValueError(f"out must end in .mp4 or .gif, actual value: {str(out)!r}")
    if out.suffix == ".mp4" and not encoder_available():
        print(f"imageio-ffmpeg is not installed: writing a GIF instead of {out}", file=sys.stderr)
        out = out.with_suffix(".gif")
    dt = configs[0].dt
    every = round(1.0 / (fps * dt))
    if abs(every * fps * dt - 1.0) > 1e-9:
        raise ValueError(f"fps must divide the {1 / dt:g} Hz tick rate, actual value: {fps!r}")
    columns = []
    for c in configs:
        end = c.duration if seconds is None else min(c.duration, start + seconds)
        if end <= start:
            raise ValueError(f"start must be before the run's end ({c.duration:g} s), "
                             f"actual value: {start!r}")  # fmt: skip
        name = c.controller if isinstance(c.controller, str) else c.controller.name
        column = _Column(f"{name} ({c.scenario.name})", c)
        first, last = round(start / dt), round(end / dt) - 1
        run_config(c, seed, delay_free_partner=False, observe=_capture(column, every, first, last))
        columns.append(column)
    n = min(len(c.frames) for c in columns)
    window = (start, max(c.t[-1] for c in columns))
    imageio = _imageio()
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".mp4":
        writer = imageio.get_writer(out, fps=fps, codec="libx264", quality=7,
                                    macro_block_size=16, ffmpeg_log_level="error")  # fmt: skip
    else:
        writer = imageio.get_writer(out, mode="I", duration=1000.0 / fps, loop=0)
    composer = _Composer(columns, window)
    try:
        for i in range(n):
            frame = composer.frame(i)
            writer.append_data(frame)
            if still is not None and i == n // 2:
                imageio.imwrite(still, frame)
            if progress:
                print(f"\rframe {i + 1}/{n}", end="", file=sys.stderr, flush=True)
    finally:
        writer.close()
        for column in columns:
            column.close()
    if progress:
        print(file=sys.stderr)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m teleop_gym.video",
                                     description=__doc__.splitlines()[0])  # fmt: skip
    parser.add_argument("--scenario", default="case1.1")
    parser.add_argument("--controller", default="predictive_pd")
    parser.add_argument("--compare", action="append", default=[], metavar="CONTROLLER",
                        help="another controller side by side (repeatable)")  # fmt: skip
    parser.add_argument("--delay", default=None, help="delay spec (s, 'case1', 'case2')")
    parser.add_argument("--backend", default="pybullet", choices=("pybullet", "numpy"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--start", type=float, default=0.0, help="first frame (s)")
    parser.add_argument("--seconds", type=float, default=10.0, help="length (s)")
    parser.add_argument("--fps", type=int, default=20, help="frames per second (divides 1000)")
    parser.add_argument("--out", type=Path, default=Path("clip.mp4"))
    parser.add_argument("--still", type=Path, default=None, help="also write the middle frame")
    args = parser.parse_args(argv)
    delay = delay_argument(args.delay)
    try:
        configs = [TeleopConfig.make(args.scenario, delay=delay, controller=c, backend=args.backend)
                   for c in (args.controller, *args.compare)]  # fmt: skip
        path = record(configs, args.out, seed=args.seed, start=args.start, seconds=args.seconds,
                      fps=args.fps, progress=True, still=args.still)  # fmt: skip
    except (ValueError, ImportError) as err:
        parser.error(str(err))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
