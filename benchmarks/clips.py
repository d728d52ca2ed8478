# One short clip per paper case: predictive PD and PD side by side, with the overlays.
"""Stage ``clips`` of ``python -m benchmarks.paper``: ``results/clips/<case>.mp4``.

Each clip plays one paper case with predictive PD (left) and PD without prediction (right) on
the same seed-0 run the paper table reports, through :func:`teleop_gym.video.record`: the top
view with each side's ghost of the remote arm as last received, the force arrows, delays,
packet ages and phase, over a strip of the coordination error and the forces. The contact cases
start at 2 s, so the approach, the impact and the first seconds of the push are in the clip.
``case2.2.png`` is a still of that clip's middle frame (the README shows it). An ``.mp4`` needs
imageio's ffmpeg plugin (installed with the ``bench`` extra); without it GIFs are written.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

from teleop_gym.config import TeleopConfig
from teleop_gym.parallel import TaskFailure, run_tasks

CASES = ("case1.1", "case1.2", "case2.1", "case2.2")
CONTROLLERS = ("predictive_pd", "pd")
STILL = "case2.2"  # the clip whose middle frame is written as a still


@dataclass(frozen=True)
class ClipConfig:
    backend: str = "pybullet"
    fps: int = 10
    seconds: float = 8.0
    contact_start: float = 2.0  # s: the contact cases' clips start here (approach ends at 5 s)


QUICK = ClipConfig(backend="numpy", fps=5, seconds=1.0, contact_start=0.0)


def clip(case: str, cfg: ClipConfig) -> dict[str, bytes]:
    """Record one case's clip (and the still, for :data:`STILL`) in a temporary folder of the
    worker; returns ``{file name: bytes}`` for the driver to write (a worker on another machine
    cannot write into the driver's folder, docs/design.md section 12)."""
    from teleop_gym import video

    configs = [TeleopConfig.make(case, controller=c, backend=cfg.backend) for c in CONTROLLERS]
    start = cfg.contact_start if configs[0].wall else 0.0
    with tempfile.TemporaryDirectory(prefix="teleop_gym_clip_") as tmp:
        still = Path(tmp) / f"{case}.png" if case == STILL else None
        path = video.record(configs, Path(tmp) / f"{case}.mp4", start=start,
                            seconds=cfg.seconds, fps=cfg.fps, still=still)  # fmt: skip
        return {p.name: p.read_bytes() for p in (path, still) if p is not None}


def run(cfg: ClipConfig, out: Path, workers: int, ray: str | None = None) -> list:
    """Every case's clip, in parallel like the runs, written here; failures in their slots."""
    folder = out / "clips"
    folder.mkdir(parents=True, exist_ok=True)
    tasks = [(case, cfg) for case in CASES]
    done = run_tasks(clip, tasks, [f"clip {case}" for case in CASES], workers=workers, ray=ray)
    for files in done:
        if not isinstance(files, TaskFailure):
            for name, data in files.items():
                (folder / name).write_bytes(data)
    return done
