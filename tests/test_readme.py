"""The README's Python examples run as written, in order, in one session (a reader pasting them
one after another), and do what their comments say.

Only file names that stand for the reader's own files are replaced (``protein.pdb`` by the
villin PDB that OpenMM ships); every replacement must still match the README, so an edit there
that this test does not know fails here instead of going stale."""

import re
import textwrap
from pathlib import Path

import numpy as np
import pytest

README = Path(__file__).resolve().parent.parent / "README.md"


def readme_blocks():
    """The README's ```python blocks (indented ones, inside a list item, dedented)."""
    text = README.read_text()
    return [textwrap.dedent(body) for indent, body in
            re.findall(r"^( *)```python\n(.*?)^\1```", text, re.S | re.M)]


def test_readme_examples_run_as_written(tmp_path, monkeypatch, capsys):
    import openmm.app

    villin = str(Path(openmm.app.__file__).parent / "data" / "test.pdb")
    blocks = readme_blocks()
    assert len(blocks) >= 8
    replaced = {"protein.pdb": repr(villin)[1:-1]}
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "readme"}
    seen = set()
    for i, code in enumerate(blocks):
        for old, new in replaced.items():
            if old in code:
                seen.add(old)
                code = code.replace(old, new)
        path = tmp_path / f"readme_block_{i}.py"  # a file: Numba's cache=True needs one
        path.write_text(code)
        exec(compile(code, str(path), "exec"), namespace)
        if i == 0:  # "print(sim.linear_momentum() - p0)  # ~1e-16"
            sim, p0 = namespace["sim"], namespace["p0"]
            scale = np.abs(sim.get_atoms().get_momenta()).sum()
            assert np.abs(sim.linear_momentum() - p0).max() < 1e-13 * scale
            assert sim.time == pytest.approx(10_000 * namespace["units"].fs)
    assert seen == set(replaced)  # each replacement still names something in the README
    ns = namespace
    # the last blocks: a relaxed cell (no stress left), a run written and continued
    assert {"FrechetCellFilter", "AVI", "dyn"} <= set(ns)
    for name in ("run.traj", "run.h5md", "run.npz"):
        assert (tmp_path / name).stat().st_size > 0, name
    dyn = ns["dyn"]
    assert dyn.nsteps == 1000 and dyn.sim.time == pytest.approx(1000 * 60 * ns["units"].fs)
    out = capsys.readouterr().out
    assert "Time[ps]" in out  # the AVI's log went to stdout (logfile="-")
