"""Two processes saving different signatures of one cached function at once leave a cache that
loads each signature's own code (potentials/_cache_lock.py; numba issue #4807)."""

import os
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("fcntl")

#: Each process compiles one signature of this function and saves it to the cache.
MODULE = """
from numba import njit


@njit(cache=True)
def plus_one(x):
    return x + 1
"""

#: One process of the race. The hooks force the interleaving that breaks Numba's unlocked
#: save: both read the empty index before either writes it (a barrier), the float process
#: writes the index last, the int process the data file last. Under the lock the second
#: process cannot start its save until the first has finished: the first waits out a short
#: timeout at each hook and the saves run one after the other (without the lock every wait
#: ends when the other process gets there, however slow the machine).
CHILD = """
import os, sys, time
sys.path.insert(0, sys.argv[1])
marks, role = sys.argv[2], sys.argv[3]
if sys.argv[4] == "lock":
    import potentials  # installs the cache lock
import numba.core.caching as caching

WAIT = 1.5 if sys.argv[4] == "lock" else 120.0


def mark(name):
    open(os.path.join(marks, name), "w").close()


def wait(name):
    end = time.monotonic() + WAIT
    while not os.path.exists(os.path.join(marks, name)) and time.monotonic() < end:
        time.sleep(0.01)


cls = caching.IndexDataCacheFile
save, load_index, save_index, save_data = cls.save, cls._load_index, cls._save_index, \\
    cls._save_data
saving = []


def hooked_save(self, key, data):
    saving.append(True)
    return save(self, key, data)


def hooked_load_index(self):
    out = load_index(self)
    if saving:  # the read of a save: both read before either writes
        mark(role + "_read")
        wait(("float" if role == "int" else "int") + "_read")
    return out


def hooked_save_index(self, overloads):
    if role == "float":  # the float index is written last
        wait("int_index")
        time.sleep(0.2)
    save_index(self, overloads)
    mark(role + "_index")


def hooked_save_data(self, name, data):
    if role == "int":  # the int data are written last
        wait("float_data")
        time.sleep(0.2)
    save_data(self, name, data)
    mark(role + "_data")


cls.save, cls._load_index, cls._save_index, cls._save_data = hooked_save, hooked_load_index, \\
    hooked_save_index, hooked_save_data
from racy import plus_one
print(plus_one(1) if role == "int" else plus_one(1.5))
"""

#: A third process loads both signatures from the cache.
READER = """
import sys
sys.path.insert(0, sys.argv[1])
import potentials
from racy import plus_one
print(plus_one(1), plus_one(1.5), sorted(str(s) for s in plus_one.stats.cache_hits))
"""


def _race(tmp_path, lock):
    code = tmp_path / f"code_{lock}"
    marks = tmp_path / f"marks_{lock}"
    code.mkdir()
    marks.mkdir()
    (code / "racy.py").write_text(textwrap.dedent(MODULE))
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    cwd = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # potentials importable
    children = [subprocess.Popen([sys.executable, "-c", CHILD, str(code), str(marks), role, lock],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                 env=env, cwd=cwd)
                for role in ("int", "float")]
    outs = [c.communicate(timeout=120) for c in children]
    assert [c.returncode for c in children] == [0, 0], outs
    assert [o.split()[-1] for o, _ in outs] == ["2", "2.5"]
    return subprocess.run([sys.executable, "-c", READER, str(code)], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=120)


def test_concurrent_saves_of_two_signatures_keep_each_signatures_code(tmp_path):
    reader = _race(tmp_path, "lock")
    assert reader.returncode == 0, reader.stderr
    assert reader.stdout.split()[:2] == ["2", "2.5"]
    hits = reader.stdout.partition("[")[2]
    # both came from the cache, each its own
    assert "(int64,)" in hits and "(float64,)" in hits


def test_without_the_lock_the_race_mixes_them_up(tmp_path):
    """The same race on Numba's own save: the index names the float signature and the data
    file holds the int code (what the test above guards against; if Numba fixes its save this
    starts failing, and the lock can go)."""
    reader = _race(tmp_path, "nolock")
    # (Numba 0.68: the float call runs the int code and prints 2)
    assert reader.returncode != 0 or reader.stdout.split()[:2] != ["2", "2.5"], reader.stdout


def test_a_save_inside_a_load_of_the_same_process_does_not_wait_on_itself(tmp_path):
    """flock locks belong to each open file: a nested save (an unpickled cache entry importing
    a module that compiles) would wait forever on the load's own lock; it runs under it."""
    from potentials._cache_lock import locked

    with locked(str(tmp_path), False):
        with locked(str(tmp_path), True):
            pass
    # released: another process can take it exclusively at once
    probe = ("import fcntl, os, sys; fd = os.open(sys.argv[1], os.O_RDWR); "
             "fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)")
    done = subprocess.run([sys.executable, "-c", probe,
                           str(tmp_path / "avimd-numba-cache.lock")], timeout=60)
    assert done.returncode == 0
