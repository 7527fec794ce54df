"""The examples run, at a smaller size, and print what they promise."""

import re
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def test_quickstart_conserves_momenta():
    out = subprocess.run([sys.executable, str(EXAMPLES / "quickstart.py"), "--chains", "2",
                          "--ps", "2"], capture_output=True, text=True, check=True).stdout
    for name in ("dP", "dL"):
        value = float(re.search(rf"\|{name}\| / \|.0\| = (\S+)", out).group(1))
        assert value < 1e-12, out
