"""A built wheel works outside the repository: its scenarios are package data.

The wheel is built from a copy of the sources (an in-tree build would leave ``build/`` in the
checkout) and installed into a fresh venv outside the repository that sees this environment's
dependencies through a ``.pth`` file, so nothing is downloaded.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import os
import shutil
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

from autospec.scenario import DEFAULT_SCENARIO, scenario_dir

REPO = Path(__file__).resolve().parent.parent
SOURCES = ("autospec", "specs", "envs", "trainers")
"""the folders pyproject.toml maps to packages"""
DEPENDENCIES = ("torch", "torchrl", "tensordict", "gymnasium", "numpy", "scipy", "cvxpy",
                "wandb", "matplotlib", "tqdm", "pip")


def _site_dirs() -> list[str]:
    """The folders this interpreter imports the dependencies (and pip) from."""
    dirs: list[str] = []
    for name in DEPENDENCIES:
        spec = importlib.util.find_spec(name)
        assert spec is not None and spec.origin is not None, f"{name} is not installed"
        where = str(Path(spec.origin).resolve().parent.parent)
        if where not in dirs:
            dirs.append(where)
    return dirs


def _wheel_capable_setuptools() -> str | None:
    """A site folder whose setuptools builds wheels by itself (>= 70.1, which ships
    ``bdist_wheel``), or None when this interpreter's own one does (or has ``wheel``)."""
    def version(v: str) -> tuple[int, ...]:
        return tuple(int(x) for x in v.split(".")[:2] if x.isdigit())

    own = importlib.metadata.version("setuptools")
    if version(own) >= (70, 1) or importlib.util.find_spec("wheel") is not None:
        return None
    for dist in importlib.metadata.distributions(name="setuptools"):
        if version(dist.version) >= (70, 1):
            return str(Path(dist.locate_file("")).resolve())
    pytest.skip(f"no setuptools >= 70.1 (or wheel) to build a wheel with (found {own})")


def _run(args: list[str], cwd: Path, env: dict[str, str], timeout: float) -> str:
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, f"{args} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout + proc.stderr


@pytest.mark.slow
def test_a_wheel_installed_outside_the_repo_finds_its_scenarios_and_runs(tmp_path):
    src = tmp_path / "src"
    for folder in SOURCES:
        shutil.copytree(REPO / folder, src / folder,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for file in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / file, src / file)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    build_env = dict(env)
    if (setuptools_dir := _wheel_capable_setuptools()) is not None:
        build_env["PYTHONPATH"] = setuptools_dir
    dist = tmp_path / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
          "-w", str(dist), str(src)], tmp_path, build_env, 120)
    wheel = next(dist.glob("autospec-*.whl"))
    shipped = sorted(p.name for p in scenario_dir().glob("*.toml"))
    with zipfile.ZipFile(wheel) as z:
        assert sorted(Path(n).name for n in z.namelist()
                      if n.startswith("autospec/scenarios/")) == shipped

    prefix = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(prefix)
    site = next(prefix.glob("lib/python*/site-packages"))
    (site / "_dependencies.pth").write_text("\n".join(_site_dirs()) + "\n")
    python = prefix / "bin" / "python"
    _run([str(python), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)],
         tmp_path, env, 120)
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = _run([str(python), "-c", "import autospec; print(autospec.__file__)"], work, env,
                 60)
    assert Path(where.strip()).is_relative_to(prefix), f"imported from {where.strip()}"

    autospec = str(prefix / "bin" / "autospec")
    out = _run([autospec, "show", "or_refine", "--out", "show"], work, env, 120)
    assert "scenario or_refine" in out and (work / "show" / "graph.png").exists()
    tiny = DEFAULT_SCENARIO.replace("edge_budget = 60000", "edge_budget = 256") \
        .replace("eval_episodes = 500", "eval_episodes = 16") \
        .replace("final_episodes = 500", "final_episodes = 16")
    assert tiny != DEFAULT_SCENARIO
    (work / "tiny.toml").write_text(tiny)
    _run([autospec, "run", "tiny.toml", "--out", "run", "--logger", "none"], work, env, 180)
    assert (work / "run" / "result.json").exists()
    bench = subprocess.run([autospec, "bench"], cwd=work, env=env, capture_output=True,
                           text=True, timeout=60)
    assert bench.returncode == 2 and "repo-only" in bench.stderr
