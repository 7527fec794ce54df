"""The wheel's precompiled kernels (buildtools/avimd_backend.py): Numba's in-tree caches follow
a source's contents, not its path or time; an installed wheel's caches cover the default job; a
failed precompile leaves the wheel as setuptools built it."""

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import zipfile
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _env(*paths):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(map(str, paths)), NUMBA_DEBUG_CACHE="1")
    env.pop("NUMBA_CACHE_DIR", None)  # Numba's in-tree cache, what an installed wheel uses
    return env


def _backend():
    spec = importlib.util.spec_from_file_location(
        "avimd_backend", ROOT / "buildtools" / "avimd_backend.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_in_tree_cache_follows_the_source_contents_not_its_path_or_time(tmp_path):
    built, moved = tmp_path / "built" / "cachedpkg", tmp_path / "moved" / "cachedpkg"
    built.mkdir(parents=True)
    (built / "__init__.py").write_text(
        "from numba import njit\n\n@njit(cache=True)\ndef add_one(x):\n    return x + 1\n")
    probe = ("import cachedpkg; assert cachedpkg.add_one(2) == 3; "
             "print('hits', sum(cachedpkg.add_one.stats.cache_hits.values()))")
    first = subprocess.run([sys.executable, "-c", probe], env=_env(built.parent),
                           cwd=tmp_path, capture_output=True, text=True, check=True)
    assert "hits 0" in first.stdout and "data saved" in first.stdout
    shutil.copytree(built.parent, moved.parent)  # new path; then another time stamp
    os.utime(moved / "__init__.py", (1e9, 1e9))
    second = subprocess.run([sys.executable, "-c", probe], env=_env(moved.parent),
                            cwd=tmp_path, capture_output=True, text=True, check=True)
    assert "hits 1" in second.stdout and "data saved" not in second.stdout
    with open(moved / "__init__.py", "a") as f:
        f.write("# changed\n")
    third = subprocess.run([sys.executable, "-c", probe], env=_env(moved.parent),
                           cwd=tmp_path, capture_output=True, text=True, check=True)
    assert "hits 0" in third.stdout and "data saved" in third.stdout


def _installed_from_wheel():
    """avimd's distribution as pip installed it, unless editable. Only an installed one has
    ``direct_url.json``: the ``avimd.egg-info`` a build leaves in the checkout (found first from
    the checkout's root) does not."""
    for dist in metadata.distributions(name="avimd"):
        url = dist.read_text("direct_url.json")
        if url:
            return None if json.loads(url).get("dir_info", {}).get("editable") else dist
    return None


def test_installed_wheel_caches_cover_the_default_job(tmp_path):
    dist = _installed_from_wheel()
    if dist is None:
        pytest.skip("avimd is not installed from a wheel here (an editable install or none): "
                    "only `pip install .` builds the precompiled caches")
    site = tmp_path / "site"
    files = [f for f in dist.files if f.parts[0] in ("avimd", "potentials")
             and f.suffix != ".pyc"]
    caches = [f for f in files if f.suffix == ".nbc"]
    assert caches, "the installed wheel carries no compiled kernels (see its build's warning)"
    for f in files:  # the wheel's own files, as its RECORD lists them
        (site / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(dist.locate_file(f), site / f)
    run = subprocess.run([sys.executable, "-m", "avimd", "run", "--quiet", "--duration", "0.12"],
                         env=dict(_env(site), AVIMD_COMPILE_AHEAD="0"), cwd=tmp_path,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "data loaded" in run.stdout and str(site) in run.stdout
    assert "data saved" not in run.stdout, [line for line in run.stdout.splitlines()
                                            if "data saved" in line]


def _tiny_wheel(path, main):
    """A real (if minimal) wheel of a package named avimd whose ``python -m avimd`` runs
    ``main``."""
    info = "avimd-0.1.0.dist-info"
    members = {"avimd/__init__.py": "", "avimd/__main__.py": main,
               f"{info}/METADATA": "Metadata-Version: 2.1\nName: avimd\nVersion: 0.1.0\n",
               f"{info}/WHEEL": "Wheel-Version: 1.0\nGenerator: test\nRoot-Is-Purelib: true\n"
                                "Tag: py3-none-any\n"}
    members[f"{info}/RECORD"] = "".join(f"{name},,\n" for name in members) + f"{info}/RECORD,,\n"
    with zipfile.ZipFile(path, "w") as zf:
        for name, text in members.items():
            zf.writestr(name, text)


@pytest.mark.parametrize("main, warning", [
    ("import sys\nprint('no such job', file=sys.stderr)\nsys.exit(3)\n",
     "the default job failed in the build (exit 3); kernels not precompiled:\nno such job"),
    ("print('ran')\n", "the default job wrote no cache files")])
def test_failed_or_empty_precompile_warns_and_leaves_the_wheel(tmp_path, capsys, main, warning):
    wheel = tmp_path / "avimd-0.1.0-py3-none-any.whl"
    _tiny_wheel(wheel, main)
    before = wheel.read_bytes()
    _backend()._precompile(wheel)
    assert warning in capsys.readouterr().err
    assert wheel.read_bytes() == before


def test_wheel_build_asks_for_the_runtime_dependencies():
    declared = [r for r in metadata.requires("avimd") if "extra ==" not in r]
    assert _backend().runtime_requirements(ROOT / "setup.cfg") == declared
