import os
import sys

import pytest

from critiq_retry import ROOT, build_dir, runs

# The binaries the tests run: <repo>/build, or $CRITIQ_BUILD (the tools under test use the same).
BUILD = build_dir()
SWEEP = [sys.executable, "-m", "critiq_retry.sweep"]  # the runner, as a user starts it


def needs(*binaries):
    """Skips a test when one of these binaries is not built."""
    missing = [b for b in binaries if not os.path.exists(os.path.join(BUILD, b))]
    return pytest.mark.skipif(bool(missing), reason=f"build/{', '.join(missing)} not built")


needs_build = needs(*runs.TRAINERS)
