"""One import name: the wheel installs `possjax` only (envs/ and experiments/ inside it as possjax.envs and
possjax.experiments), with its configs and MJCF assets, and its CLI trains from a folder outside the checkout.

The wheel test builds from a copy of the sources with the installed setuptools (no build isolation, no
index: nothing is downloaded) into a venv that sees this interpreter's packages; `-m "not packaging"`
deselects it.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# The folder of the checkout -> its folder in the wheel.
INSTALLED_AS = {"possjax": "possjax", "envs": "possjax/envs", "experiments": "possjax/experiments"}
OLD_IMPORT = re.compile(r"(?:^|\n)\s*(?:from|import)\s+(envs|experiments)\b")


def test_code_imports_envs_and_experiments_by_their_possjax_names():
    """`import envs` or `from experiments.plot import ...` from the checkout's root would load the same files a
    second time under another name (a second env registry); installed, those names do not exist."""
    offenders = []
    for path in sorted(ROOT.rglob("*.py")) + sorted(ROOT.rglob("*.ipynb")):
        if ".git" in path.parts or "outputs" in path.parts or "multirun" in path.parts:
            continue
        text = path.read_text()
        if path.suffix == ".ipynb":
            text = "\n".join("".join(cell["source"]) for cell in json.loads(text)["cells"] if cell["cell_type"] == "code")
        offenders += [f"{path.relative_to(ROOT)}: {m.group(0).strip()}" for m in OLD_IMPORT.finditer(text)]
    assert not offenders, "write possjax.envs / possjax.experiments:\n" + "\n".join(offenders)


def _wheel_backend() -> str:
    """The folder holding the setuptools that will build the wheel (the one this interpreter imports)."""
    try:
        import setuptools
    except ImportError:
        pytest.skip("building the wheel needs setuptools (pip install -e '.[test]')")
    major, minor = (int(p) for p in setuptools.__version__.split(".")[:2])
    if (major, minor) < (70, 1):  # older setuptools builds wheels only with the `wheel` package
        pytest.importorskip("wheel", reason=f"setuptools {setuptools.__version__} needs `wheel` (pip install -e '.[test]')")
    return str(Path(setuptools.__file__).parent.parent)


def _run(cmd, cwd, env, timeout=300):
    out = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, f"{cmd} failed:\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out.stdout


@pytest.mark.packaging
def test_wheel_holds_possjax_only_and_trains_outside_the_checkout(tmp_path):
    backend = _wheel_backend()
    src = tmp_path / "src"  # a clean copy: no build/ or egg-info left in the checkout, none reused from it
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for folder in INSTALLED_AS:
        shutil.copytree(ROOT / folder, src / folder, ignore=shutil.ignore_patterns("__pycache__"))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
          "-w", tmp_path / "dist", src], tmp_path, {**env, "PYTHONPATH": backend})
    (wheel,) = (tmp_path / "dist").glob("possjax-*.whl")

    files = set(zipfile.ZipFile(wheel).namelist())
    assert {f.split("/")[0] for f in files} == {"possjax", wheel.name.split("-py")[0] + ".dist-info"}
    expected = {f"{INSTALLED_AS[folder]}/{p.relative_to(ROOT / folder).as_posix()}"
                for folder in INSTALLED_AS for p in (ROOT / folder).rglob("*")
                if p.suffix in (".py", ".yaml", ".xml") and "__pycache__" not in p.parts}
    assert {"possjax/experiments/conf/config.yaml", "possjax/experiments/conf/algo/dqn.yaml",
            "possjax/envs/assets/hopper.xml"} <= expected
    assert not expected - files, f"the wheel lacks {sorted(expected - files)} (a new subpackage must be listed in pyproject.toml)"

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", "--system-site-packages", venv], tmp_path, env)
    python = venv / "bin" / "python"
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp_path, env).strip())
    _run([python, "-m", "pip", "install", "--no-deps", "--no-index", "-q", wheel], tmp_path, env)  # the system's pip
    installed = {p.name for p in site.iterdir()} - {"__pycache__"}
    assert installed == {"possjax", wheel.name.split("-py")[0] + ".dist-info"}, installed

    work = tmp_path / "work"  # outside any checkout
    work.mkdir()
    where = _run([python, "-c", "import possjax.envs, possjax.experiments, possjax.config as c; "
                  "print(possjax.envs.__file__, possjax.experiments.__file__, c.CONFIG_DIR)"], work, env)
    assert all(p.startswith(str(site)) for p in where.split()), where

    run_dir = work / "run"
    tiny = ["env=cartpole", "algo=dqn", "num_seeds=1", "total_steps=400", "log_every=200", "eval_every=0",
            "checkpoint_every=0", "algo.learning_starts=100", "algo.buffer_size=400", "algo.batch_size=32",
            "compile_cache=null", f"hydra.run.dir={run_dir}"]
    out = _run([venv / "bin" / "possjax-run", *tiny], work, env)
    assert "cartpole/dqn" in out and (run_dir / "summary.json").is_file()
    assert "env-steps/s" in _run([venv / "bin" / "possjax-table", run_dir], work, env)
    composed = _run([python, "-m", "possjax.experiments.run", "--cfg", "job", "env=hopper", "algo=onestep"], work, env)
    assert "name: hopper" in composed and "name: onestep" in composed
