"""One import name: the wheel installs `possjax` only (envs/ and experiments/ inside it as possjax.envs and
possjax.experiments), with its configs and MJCF assets, and its CLI trains from a folder outside the checkout.

The wheel test builds from a copy of the sources with this interpreter's setuptools (its PEP 517 backend called
directly: no build isolation, no index, no pip needed), installs the wheel into a new venv with no index (nothing
is downloaded) and trains from it; `-m "not packaging"` deselects it.

The new venv must see the packages of the interpreter running the tests (jax, brax, mujoco, ...), wherever they
live: a plain or system interpreter, a venv, a `uv venv` or a conda env. `python -m venv --system-site-packages`
does not give that: from inside a venv it exposes the BASE interpreter's site-packages, not the venv's, so the
wheel would find no jax there. So the venv is made without pip and without system site packages, and a .pth file
in its own site-packages (`PARENT_PTH`) adds this interpreter's site dirs (`site.getsitepackages()`, the user
site if enabled, sysconfig's purelib and platlib) after it, processing their .pth files as `site` would. Nothing
in that depends on how this interpreter was made: only on its site dirs, which every kind of Python has.

Two things keep the checkout's possjax from shadowing the wheel's: the new venv's own site-packages comes first
on its sys.path (the parent dirs are appended after it), and the parent's `__editable__*possjax*` .pth files
(the finder or path entry of `pip install -e .`) are skipped. `possjax.envs.__file__` etc. are checked to lie in
the new venv.

The wheel goes in with this interpreter's pip (seen through the .pth) or, where there is none (a `uv venv`
holds no pip), with `uv pip` if uv is on PATH; pip, run in the new venv, does not uninstall the parent's
editable possjax: it is outside that environment.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import site
import subprocess
import sys
import sysconfig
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


PARENT_PTH = "_possjax_test_parent_site.pth"  # the one file in the new venv's site-packages that is not the wheel's


def _parent_site_dirs() -> list[str]:
    """This interpreter's site dirs, in the order its own sys.path has them: the user site if it is enabled, then
    those of its prefix (a venv's own, plus the base's only if it was made with --system-site-packages), then
    sysconfig's purelib/platlib (the same dirs, unless a distribution moved them)."""
    dirs = [site.getusersitepackages()] if site.ENABLE_USER_SITE else []
    dirs += site.getsitepackages() + [sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    seen, out = set(), []
    for d in dirs:
        if os.path.isdir(d) and os.path.realpath(d) not in seen:
            seen.add(os.path.realpath(d))
            out.append(os.path.abspath(d))
    return out


def _parent_pth(dirs: list[str]) -> str:
    """One `import` line, which site executes at start-up once the venv's own site dir is on sys.path: append each
    dir and process its .pth files as site.addsitedir would, except the parent's editable possjax. (The code runs
    in a fresh namespace: in site's exec of a .pth line, nested scopes would not see the names it imports.)"""
    code = ("import os, site, sys\n"
            f"for d in {dirs!r}:\n"
            "    if os.path.isdir(d):\n"
            "        if d not in sys.path:\n"
            "            sys.path.append(d)\n"
            "        for n in sorted(os.listdir(d)):\n"
            "            if n.endswith('.pth') and not (n.startswith('__editable__') and 'possjax' in n.lower()):\n"
            "                site.addpackage(d, n, None)\n")
    return f"import sys; exec({code!r}, {{}})\n"


def _installer(python: Path, wheel: Path, env) -> list:
    """The command that installs the wheel into the venv of `python`, with no index and no dependencies: this
    interpreter's pip, which that venv sees, or uv's where there is no pip (a `uv venv` has none)."""
    pip = subprocess.run([python, "-m", "pip", "--version"], cwd=python.parent, env=env, capture_output=True, timeout=60)
    if pip.returncode == 0:
        return [python, "-m", "pip", "install", "--no-deps", "--no-index", "-q", wheel]
    uv = shutil.which("uv")
    if uv is not None:
        return [uv, "pip", "install", "--python", python, "--no-deps", "--no-index", "-q", wheel]
    pytest.skip("installing the wheel needs pip or uv in this environment")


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
    build = "import sys, setuptools.build_meta as b; b.build_wheel(sys.argv[1])"  # as pip wheel --no-build-isolation
    _run([sys.executable, "-c", build, tmp_path / "dist"], src, {**env, "PYTHONPATH": backend})
    (wheel,) = (tmp_path / "dist").glob("possjax-*.whl")

    files = set(zipfile.ZipFile(wheel).namelist())
    assert {f.split("/")[0] for f in files} == {"possjax", wheel.name.split("-py")[0] + ".dist-info"}
    expected = {f"{INSTALLED_AS[folder]}/{p.relative_to(ROOT / folder).as_posix()}"
                for folder in INSTALLED_AS for p in (ROOT / folder).rglob("*")
                if p.suffix in (".py", ".yaml", ".xml") and "__pycache__" not in p.parts}
    assert {"possjax/experiments/conf/config.yaml", "possjax/envs/assets/hopper.xml"} <= expected
    assert {"possjax/conf/run.yaml", "possjax/conf/algo/dqn.yaml", "possjax/conf/env/cartpole.yaml"} <= files
    assert not expected - files, f"the wheel lacks {sorted(expected - files)} (a new subpackage must be listed in pyproject.toml)"

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], tmp_path, env)
    python = venv / "bin" / "python"
    site_dir = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp_path, env).strip())
    parents = _parent_site_dirs()
    (site_dir / PARENT_PTH).write_text(_parent_pth(parents))
    # The new venv's sys.path: its own site dir first, then this interpreter's, with no error from a .pth file; and
    # it imports this interpreter's jax, not another one (a base interpreter's) or none.
    out = subprocess.run([python, "-c", "import json, sys, jax; print(json.dumps([sys.path, jax.__file__]))"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "Error processing" not in out.stderr, out.stderr[-3000:]
    path, seen = json.loads(out.stdout.splitlines()[-1])
    assert all(d in path and path.index(d) > path.index(str(site_dir)) for d in parents), (path, parents)
    ours = importlib.util.find_spec("jax").origin
    assert os.path.realpath(seen) == os.path.realpath(ours), (seen, ours)
    _run(_installer(python, wheel, env), tmp_path, env)
    installed = {p.name for p in site_dir.iterdir()} - {"__pycache__", PARENT_PTH}
    assert installed == {"possjax", wheel.name.split("-py")[0] + ".dist-info"}, installed

    work = tmp_path / "work"  # outside any checkout
    work.mkdir()
    where = _run([python, "-c", "import possjax.envs, possjax.experiments, possjax.config as c; "
                  "print(possjax.envs.__file__, possjax.experiments.__file__, c.CONFIG_DIR)"], work, env)
    assert all(p.startswith(str(site_dir)) for p in where.split()), where
    # the library composes its own defaults, without the experiments' presets unless they are imported
    groups = _run([python, "-c", "import possjax; print(sorted(possjax.compose_config([])))"], work, env)
    assert "'algo'" in groups and "'protocol'" not in groups, groups

    run_dir = work / "run"
    tiny = ["env=cartpole", "algo=dqn", "num_seeds=1", "total_steps=400", "log_every=200", "eval_every=0",
            "checkpoint_every=0", "algo.learning_starts=100", "algo.buffer_size=400", "algo.batch_size=32",
            "compile_cache=null", f"hydra.run.dir={run_dir}"]
    out = _run([venv / "bin" / "possjax-run", *tiny], work, env)
    assert "cartpole/dqn" in out and (run_dir / "summary.json").is_file()
    assert "env-steps/s" in _run([venv / "bin" / "possjax-table", run_dir], work, env)
    assert "possjax cartpole: return" in _run([venv / "bin" / "possjax-eval", run_dir, "--episodes", "2"], work, env)
    composed = _run([python, "-m", "possjax.experiments.run", "--cfg", "job", "env=hopper", "algo=onestep"], work, env)
    assert "name: hopper" in composed and "name: onestep" in composed
