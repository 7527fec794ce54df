"""avimd's build backend: setuptools' own, with the default job's compiled kernels in the wheel.

Numba compiles avimd's kernels when a run first needs them and keeps the machine code in each
source folder's ``__pycache__`` (its in-tree cache: ``*.nbi`` index and ``*.nbc`` data files,
keyed by the source file's contents, Numba's version and the CPU). A fresh install's first
``avimd run`` therefore spent about 20 s compiling before it finished. :func:`build_wheel`
builds the wheel with setuptools, runs the embedded default job for a fraction of a picosecond on
the wheel's unpacked files (``python -m avimd run``, in the build environment, with its two
compiling processes), and packs the cache files that run wrote into the wheel (``wheel pack``,
which writes the RECORD). ``pip install .`` then compiles once, in the build, and an install on the
machine that built it starts warm.

The caches are only a head start, never trusted blindly: Numba loads an entry only where the
source's SHA-256, its own version and the CPU match, and :mod:`potentials._cache_guard` drops them
when any source of the packages differs, so a wheel moved to another machine or installed beside
another Numba compiles as before. The step never fails a build: when the run fails or takes
longer than ``AVIMD_PRECOMPILE_TIMEOUT`` seconds (default 900) the wheel is left as setuptools
built it, with a warning. ``AVIMD_PRECOMPILE=0`` skips it (a wheel meant for other machines).
Editable installs and sdists are setuptools' own, and so are their build requirements; a
wheel's build also asks for avimd's own dependencies (``install_requires`` of ``setup.cfg``,
read from it), which the default job imports.
"""

import configparser
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

from setuptools import build_meta as _setuptools
from setuptools.build_meta import (  # every other hook is setuptools' own
    build_editable, build_sdist, get_requires_for_build_editable, get_requires_for_build_sdist,
    prepare_metadata_for_build_editable, prepare_metadata_for_build_wheel)

__all__ = ["build_wheel", "build_editable", "build_sdist", "get_requires_for_build_editable",
           "get_requires_for_build_sdist", "get_requires_for_build_wheel",
           "prepare_metadata_for_build_editable", "prepare_metadata_for_build_wheel"]

PACKAGES = ("avimd", "potentials")
#: the default job's span in the build [ps]: past its first samples (every 60 fs), so the
#: sampling, the report and every subsystem's kernel compile
DURATION_PS = "0.3"
CACHE_PATTERNS = ("*.nbi", "*.nbc", "avimd-sources.sha256")


def _precompiling():
    return os.environ.get("AVIMD_PRECOMPILE", "1") != "0"


def runtime_requirements(setup_cfg="setup.cfg"):
    """avimd's ``install_requires`` as ``setup.cfg`` lists them."""
    config = configparser.ConfigParser()
    config.read(setup_cfg)
    return [r.strip() for r in config.get("options", "install_requires").splitlines()
            if r.strip()]


def get_requires_for_build_wheel(config_settings=None):
    own = _setuptools.get_requires_for_build_wheel(config_settings)
    return own + runtime_requirements() if _precompiling() else own


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    name = _setuptools.build_wheel(wheel_directory, config_settings, metadata_directory)
    if _precompiling():
        try:
            _precompile(Path(wheel_directory) / name)
        except (OSError, subprocess.SubprocessError, zipfile.BadZipFile) as exc:
            _warn(f"kernels not precompiled ({exc}); the first run compiles them")
    return name


def _warn(message):
    print(f"avimd build: {message}", file=sys.stderr, flush=True)


def cache_files(root):
    """The Numba cache files (and the cache guard's stamp) under the packages of ``root``."""
    return sorted(p for pkg in PACKAGES for pattern in CACHE_PATTERNS
                  for p in (Path(root) / pkg).rglob(f"__pycache__/{pattern}"))


def _precompile(wheel):
    if importlib.util.find_spec("wheel") is None:  # a build without isolation, say
        _warn("the `wheel` package is missing; kernels not precompiled")
        return
    with tempfile.TemporaryDirectory(prefix="avimd-precompile-") as tmp:
        unpacked, scratch, packed = (Path(tmp) / d for d in ("unpacked", "scratch", "packed"))
        for d in (unpacked, scratch, packed):
            d.mkdir()
        with zipfile.ZipFile(wheel) as zf:
            zf.extractall(unpacked)
        env = dict(os.environ)
        env.pop("NUMBA_CACHE_DIR", None)  # the in-tree cache, beside the wheel's sources
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(unpacked),
                                                          env.get("PYTHONPATH")]))
        timeout = float(os.environ.get("AVIMD_PRECOMPILE_TIMEOUT", "900"))
        start = time.perf_counter()
        run = subprocess.run([sys.executable, "-m", "avimd", "run", "--quiet",
                              "--duration", DURATION_PS], cwd=scratch, env=env,
                             capture_output=True, text=True, timeout=timeout)
        if run.returncode != 0:
            _warn(f"the default job failed in the build (exit {run.returncode}); kernels not "
                  f"precompiled:\n{run.stderr[-2000:]}")
            return
        caches = cache_files(unpacked)
        if not any(p.suffix == ".nbc" for p in caches):
            _warn("the default job wrote no cache files; kernels not precompiled")
            return
        kept = set(caches)
        for pkg in PACKAGES:  # only the caches: pip byte-compiles the sources itself
            for p in (unpacked / pkg).rglob("__pycache__/*"):
                if p not in kept:
                    p.unlink()
        subprocess.run([sys.executable, "-m", "wheel", "pack", str(unpacked), "-d",
                        str(packed)], check=True, capture_output=True, text=True)
        (new,) = packed.iterdir()
        if new.name != wheel.name:
            raise OSError(f"wheel pack wrote {new.name}, not {wheel.name}")
        shutil.move(str(new), str(wheel))
        size = sum(p.stat().st_size for p in caches) / 2**20
        _warn(f"precompiled the default job's kernels in {time.perf_counter() - start:.0f} s: "
              f"{len(caches)} cache files, {size:.1f} MiB, in the wheel")
