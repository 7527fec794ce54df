"""Numba cache files of the packages go when any of their sources changes (numba does not
track calls across files: potentials/_cache_guard.py)."""

import hashlib
import os

from potentials import _cache_guard


def _layout(root):
    for pkg in _cache_guard.PACKAGES:
        (root / pkg / "__pycache__").mkdir(parents=True)
        (root / pkg / "mod.py").write_text("x = 1\n")
        for name in ("mod.f-1.py311.nbi", "mod.f-1.py311.1.nbc", "mod.cpython-311.pyc"):
            (root / pkg / "__pycache__" / name).write_text("cached")


def _user_cache(cache_root, source_dir):
    path = os.path.abspath(source_dir)
    folder = cache_root / "_".join([os.path.basename(path),
                                    hashlib.sha1(path.encode()).hexdigest()])
    folder.mkdir(parents=True)
    (folder / "mod.f-1.py311.nbi").write_text("cached")
    return folder


def _check(root):
    _cache_guard._checked.discard(root)
    return _cache_guard.check(root)


def test_caches_are_dropped_when_a_source_changes_and_kept_otherwise(tmp_path, monkeypatch):
    root = tmp_path / "src"
    _layout(root)
    user = tmp_path / "numba-cache"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(user))
    ours = _user_cache(user, root / "potentials")
    other = _user_cache(user, tmp_path / "another_project")
    # no stamp yet: every cache file of the packages goes, other files stay
    assert _check(root) == 5
    assert not list(root.rglob("*.nbi")) and not list(root.rglob("*.nbc"))
    assert len(list(root.rglob("*.pyc"))) == 2 and not list(ours.glob("*.nbi"))
    assert list(other.glob("*.nbi"))  # another project's cache is not ours to delete
    # sources unchanged: the fresh caches survive the next process
    (root / "avimd" / "__pycache__" / "mod.f-1.py311.nbi").write_text("cached")
    assert _check(root) == 0
    assert (root / "avimd" / "__pycache__" / "mod.f-1.py311.nbi").exists()
    # one source edited: the caches of both packages go
    (root / "potentials" / "mod.py").write_text("x = 2\n")
    assert _check(root) == 1
    assert not list(root.rglob("*.nbi"))
    # and only once per process
    (root / "avimd" / "__pycache__" / "mod.f-1.py311.nbi").write_text("cached")
    (root / "potentials" / "mod.py").write_text("x = 3\n")
    assert _cache_guard.check(root) == 0


def test_a_source_checkout_also_drops_the_benchmarks_caches(tmp_path):
    # benchmarks/dispatch.py inlines the loop's drift and kick into its own cached copies
    root = tmp_path / "src"
    _layout(root)
    (root / "benchmarks" / "__pycache__").mkdir(parents=True)
    (root / "benchmarks" / "dispatch.py").write_text("y = 1\n")
    stale = root / "benchmarks" / "__pycache__" / "dispatch._events-1.py311.nbi"
    stale.write_text("cached")
    _check(root)
    assert stale.exists()  # not a checkout of avimd: not ours
    (root / "setup.cfg").write_text("[metadata]\nname = avimd\n")
    (root / "avimd" / "mod.py").write_text("x = 5\n")
    _check(root)
    assert not stale.exists()
