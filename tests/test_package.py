# Packaging: the sdist and the wheel build, ship LICENSE and the URDFs, and run when installed.
"""The release artifacts as a user gets them.

``python -m build --sdist --wheel --no-isolation`` runs on a copy of the source (pyproject.toml,
README.md, LICENSE, teleop_gym/, assets/, as ``tests/test_sim.py`` copies it), so nothing is
downloaded and the checkout gets no build/ or dist/. The artifacts must hold LICENSE, the URDFs
and every module of the source tree. Each is then installed with ``--no-deps`` into a fresh
venv, and a script run from a folder outside the repository must import teleop_gym from that
venv and load the URDFs from there.

The venvs take their dependencies (numpy, numba, pybullet, gymnasium, scipy) from the
interpreter running the tests: a ``.pth`` file adds its site-packages folders after the venv's
own, which works whether the tests run in a venv or not (``--system-site-packages`` would only
see the base interpreter's). The host's teleop_gym (editable or not) is visible there too, so
the scripts assert where teleop_gym was imported from, and pip installs with
``--ignore-installed`` (it never uninstalls the host's copy).

The wheel's episode runs the predictive PD controller as a Controller object, which ticks on
the Python objects (``config.build_system``): only the small impedance kernel compiles (about
a second, in a numba cache folder of the test's own). The default compiled tick would compile
the whole closed-loop kernel for the new install path (45-75 s with an empty cache); its
modules are imported, not run. The episode's last observation must equal the same episode run
here on the checkout.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import site
import subprocess
import sys
import tarfile
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip(
    "build",
    reason="the packaging tests run `python -m build`: pip install build (not in the test extra)",
)

import gymnasium as gym  # noqa: E402

import teleop_gym  # noqa: E402
from teleop_gym.control import make_controller  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
NAME = f"teleop_gym-{teleop_gym.__version__}"
URDFS = ("planar_2link.urdf", "wall.urdf")
EPISODE = {"duration": 2.0}  # s: 200 agent steps of 10 ms

# The host's site-packages folders, processed as site dirs (their .pth files included) after
# the venv's own, so the venv gets the host's dependencies.
USER_SITE = [site.getusersitepackages()] if site.ENABLE_USER_SITE else []
HOST_SITES = site.getsitepackages() + USER_SITE

SMOKE_WHEEL = textwrap.dedent(
    """
    import importlib.metadata
    import json
    import math
    import sys
    from pathlib import Path

    import gymnasium as gym
    import numpy as np
    import teleop_gym
    import teleop_gym.kernels.loop
    import teleop_gym.kernels.plant
    from teleop_gym.arm import ArmParams, asset_path
    from teleop_gym.control import make_controller

    prefix = Path(sys.prefix).resolve()
    modules = [teleop_gym, teleop_gym.kernels.loop, teleop_gym.kernels.plant]
    paths = [Path(m.__file__) for m in modules] + [asset_path(name) for name in URDFS]
    for path in paths:
        assert prefix in path.resolve().parents, (str(path), str(prefix))
    dist = importlib.metadata.distribution("teleop_gym")
    assert dist.version == teleop_gym.__version__, dist.version
    licenses = [f for f in dist.files if f.name == "LICENSE"]
    assert licenses and prefix in Path(dist.locate_file(licenses[0])).resolve().parents
    assert abs(ArmParams.from_urdf().theta[0] - 0.176346) < 1e-9
    controller = make_controller("predictive_pd")  # an object: the Python tick, see docstring
    env = gym.make("PredPDTeleop-v0", controller=controller, **EPISODE)
    obs, _ = env.reset(seed=0)
    assert not env.unwrapped.system.compiled
    steps, done = 0, False
    while not done:
        action = np.zeros(env.action_space.shape, env.action_space.dtype)
        obs, reward, terminated, truncated, _ = env.step(action)
        steps += 1
        assert not terminated and math.isfinite(reward)
        done = truncated
    env.close()
    print(json.dumps({"steps": steps, "obs": [float(x) for x in obs]}))
    """
)

SMOKE_SDIST = textwrap.dedent(
    """
    import sys
    from pathlib import Path

    import teleop_gym
    import teleop_gym.kernels.loop
    from teleop_gym.arm import asset_path
    from teleop_gym.plants.bullet import TeleopSim

    prefix = Path(sys.prefix).resolve()
    paths = [Path(teleop_gym.__file__), Path(teleop_gym.kernels.loop.__file__)]
    for path in paths + [asset_path(name) for name in URDFS]:
        assert prefix in path.resolve().parents, (str(path), str(prefix))
    with TeleopSim() as world:  # loads both URDFs from the venv
        world.step([0.0, 0.0], [0.0, 0.0])
    print("ok")
    """
)


def _run(cmd, cwd, env=None, timeout=300):
    result = subprocess.run(
        [str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )
    shown = " ".join(str(c) if len(str(c)) < 120 else "<script>" for c in cmd)
    assert result.returncode == 0, f"{shown}\nstdout:\n{result.stdout}\nstderr:\n{result.stderr}"
    return result.stdout


def _pip_targets_other_interpreters() -> bool:
    """Whether this pip has ``--python`` (pip 22.3), so a venv needs no pip of its own."""
    major, minor = (int(part) for part in importlib.metadata.version("pip").split(".")[:2])
    return (major, minor) >= (22, 3)


def _venv(path: Path) -> Path:
    """A fresh venv at ``path`` that sees the host's packages after its own; its python."""
    flags = ["--without-pip"] if _pip_targets_other_interpreters() else []  # else its own pip
    _run([sys.executable, "-m", "venv", *flags, path], path.parent)
    python = path / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    purelib = _run([python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], path)
    lines = [f"import site; site.addsitedir({folder!r})" for folder in HOST_SITES]
    (Path(purelib.strip()) / "_host_site_packages.pth").write_text("\n".join(lines) + "\n")
    return python


def _install(python: Path, artifact: Path, cwd: Path) -> None:
    pip = [sys.executable, "-m", "pip", "--python", python]
    if not _pip_targets_other_interpreters():
        pip = [python, "-m", "pip"]
    _run([*pip, "install", "--no-deps", "--no-build-isolation", "--ignore-installed", "--quiet",
          "--disable-pip-version-check", "--no-input", artifact], cwd)  # fmt: skip


def _clean_env(tmp: Path) -> dict:
    """The environment of a smoke script: nothing of the checkout on the path, a fresh cache."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["NUMBA_CACHE_DIR"] = str(tmp / "numba_cache")
    return env


def _smoke(script: str) -> str:
    return f"URDFS = {URDFS!r}\nEPISODE = {EPISODE!r}\n{script}"


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> tuple[Path, Path]:
    """The sdist and the wheel built from a copy of the source: (sdist, wheel)."""
    root = tmp_path_factory.mktemp("package")
    source = root / "src"
    source.mkdir()
    for name in ("pyproject.toml", "LICENSE"):
        shutil.copy(REPO / name, source)
    readme = REPO / "README.md"
    (source / "README.md").write_text(readme.read_text() if readme.is_file() else "teleop_gym\n")
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc")
    shutil.copytree(REPO / "teleop_gym", source / "teleop_gym", ignore=ignore)
    shutil.copytree(REPO / "assets", source / "assets", ignore=ignore)
    out = root / "dist"
    # --skip-dependency-check: build-system.requires names `wheel`, which setuptools >= 70.1
    # no longer needs and --no-isolation would otherwise insist on
    _run([sys.executable, "-m", "build", "--sdist", "--wheel", "--no-isolation",
          "--skip-dependency-check", "--outdir", out, source], root)  # fmt: skip
    sdists, wheels = sorted(out.glob("*.tar.gz")), sorted(out.glob("*.whl"))
    assert [p.name for p in sdists] == [f"{NAME}.tar.gz"], sdists
    assert [p.name for p in wheels] == [f"{NAME}-py3-none-any.whl"], wheels
    return sdists[0], wheels[0]


def _modules() -> list[str]:
    """Every module of the source tree, as ``teleop_gym/...py``."""
    package = REPO / "teleop_gym"
    return sorted(
        f"teleop_gym/{p.relative_to(package).as_posix()}"
        for p in package.rglob("*.py")
        if "__pycache__" not in p.parts
    )


def test_sdist_holds_license_urdfs_and_every_module(dist):
    sdist, _ = dist
    with tarfile.open(sdist) as archive:
        names = {name.removeprefix(f"{NAME}/") for name in archive.getnames()}
        pkg_info = archive.extractfile(f"{NAME}/PKG-INFO").read().decode()
    assert {"LICENSE", "pyproject.toml", "README.md"} <= names
    assert {f"assets/urdf/{urdf}" for urdf in URDFS} <= names
    missing = [module for module in _modules() if module not in names]
    assert not missing, f"modules left out of the sdist: {missing}"
    assert "License-File: LICENSE" in pkg_info


def test_wheel_holds_license_urdfs_and_every_module(dist):
    _, wheel = dist
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        metadata = archive.read(f"{NAME}.dist-info/METADATA").decode()
    assert {f"teleop_gym/assets/urdf/{urdf}" for urdf in URDFS} <= names
    assert "teleop_gym/py.typed" in names
    # setuptools >= 68 picks LICENSE* up by default: dist-info/licenses/ (PEP 639, from 70.x),
    # dist-info/ before
    licenses = {f"{NAME}.dist-info/licenses/LICENSE", f"{NAME}.dist-info/LICENSE"} & names
    assert licenses, sorted(n for n in names if ".dist-info/" in n)
    with zipfile.ZipFile(wheel) as archive:
        assert archive.read(licenses.pop()) == (REPO / "LICENSE").read_bytes()
    missing = [module for module in _modules() if module not in names]
    assert not missing, f"modules left out of the wheel (pyproject's packages list?): {missing}"
    assert "License-File: LICENSE" in metadata
    assert f"Version: {teleop_gym.__version__}" in metadata


@pytest.mark.integration
def test_wheel_installs_and_runs_an_episode_outside_the_repo(dist, tmp_path):
    _, wheel = dist
    python = _venv(tmp_path / "venv")
    _install(python, wheel, tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out = _run([python, "-c", _smoke(SMOKE_WHEEL)], elsewhere, _clean_env(tmp_path))
    result = json.loads(out.strip().splitlines()[-1])
    assert result["steps"] == 200
    # the same episode on the checkout: the installed copy computes what the source does
    env = gym.make("PredPDTeleop-v0", controller=make_controller("predictive_pd"), **EPISODE)
    env.reset(seed=0)
    for _ in range(result["steps"]):
        obs, *_ = env.step(np.zeros(env.action_space.shape, env.action_space.dtype))
    env.close()
    np.testing.assert_allclose(result["obs"], obs, rtol=1e-12, atol=1e-12)


@pytest.mark.integration
def test_sdist_installs_and_loads_its_urdfs_outside_the_repo(dist, tmp_path):
    sdist, _ = dist
    python = _venv(tmp_path / "venv")
    _install(python, sdist, tmp_path)  # pip builds a wheel from the sdist: it must be complete
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out = _run([python, "-c", _smoke(SMOKE_SDIST)], elsewhere, _clean_env(tmp_path))
    assert out.strip().endswith("ok")
