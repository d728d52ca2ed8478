# Episode videos: a playable file of the stated length and frame rate, read back.
"""teleop_gym.video and the benchmark's clips stage."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from teleop_gym import video
from teleop_gym.config import TeleopConfig

iio = pytest.importorskip(
    "imageio.v2", reason="videos need imageio: pip install 'teleop_gym[video]'"
)


def _configs(*controllers: str, scenario: str = "case1.1") -> list[TeleopConfig]:
    return [TeleopConfig.make(scenario, controller=c, backend="numpy") for c in controllers]


@pytest.mark.integration
@pytest.mark.skipif(not video.encoder_available(), reason="imageio-ffmpeg is not installed")
def test_mp4_has_the_stated_length_frame_rate_and_size(tmp_path: Path) -> None:
    still = tmp_path / "still.png"
    path = video.record(_configs("predictive_pd", "pd"), tmp_path / "clip.mp4", start=0.5,
                        seconds=1.0, fps=10, still=still)  # fmt: skip
    reader = iio.get_reader(path)
    meta = reader.get_meta_data()
    frames = [frame for frame in reader]
    reader.close()
    assert meta["codec"] == "h264" and meta["fps"] == 10.0
    assert meta["duration"] == pytest.approx(1.0, abs=0.01)
    assert len(frames) == 10
    assert frames[0].shape == (video.PANE_H + video.STRIP_H, 2 * video.PANE_W, 3)
    assert not np.array_equal(frames[0], frames[-1])  # the arms and the strip moved
    image = iio.imread(still)
    assert image.shape[:2] == frames[0].shape[:2]


@pytest.mark.integration
def test_gif_has_the_stated_frames_and_frame_duration(tmp_path: Path) -> None:
    path = video.record(_configs("pd"), tmp_path / "clip.gif", seconds=0.4, fps=5)
    assert path.suffix == ".gif"
    reader = iio.get_reader(path)
    frames = [frame for frame in reader]
    assert len(frames) == 2
    assert reader.get_meta_data()["duration"] == pytest.approx(200, abs=1)  # ms per frame
    assert frames[0].shape[:2] == (video.PANE_H + video.STRIP_H, video.PANE_W)


def test_bad_arguments_are_named(tmp_path: Path) -> None:
    configs = _configs("pd")
    with pytest.raises(ValueError, match="out must end in .mp4 or .gif"):
        video.record(configs, tmp_path / "clip.avi")
    with pytest.raises(ValueError, match="fps must divide the 1000 Hz tick rate, actual value: 7"):
        video.record(configs, tmp_path / "clip.gif", fps=7)
    with pytest.raises(ValueError, match=r"fps must be an int in \[1, 100\]"):
        video.record(configs, tmp_path / "clip.gif", fps=0)
    with pytest.raises(ValueError, match="start must be before the run's end"):
        video.record(configs, tmp_path / "clip.gif", start=99.0)
    with pytest.raises(SystemExit) as exc:
        video.main(["--fps", "7", "--out", str(tmp_path / "c.gif"), "--backend", "numpy"])
    assert exc.value.code == 2


def test_the_benchmark_writes_one_clip_per_case(quick_out: Path) -> None:
    """The quick run's clips stage: a playable clip per case and the README's still."""
    suffix = ".mp4" if video.encoder_available() else ".gif"
    for case in ("case1.1", "case1.2", "case2.1", "case2.2"):
        reader = iio.get_reader(quick_out / "clips" / f"{case}{suffix}")
        assert sum(1 for _ in reader) == 5  # quick: 1 s at 5 fps
    assert (quick_out / "clips" / "case2.2.png").stat().st_size > 1000
