"""critiq_retry: the Python side of the CritiQ / ReTRy engine (its source is python/analysis/).

    import critiq_retry.policy, critiq_retry.live
    p = critiq_retry.policy.Policy("RUN/policy.bin")     # the student in numpy
    r = critiq_retry.live.read("RUN")                     # a run's live.bin, while it runs

The command-line tools are console entry points (critiq-sweep, critiq-report, critiq-watch,
critiq-tensorboard, ...; pyproject.toml lists them) and `python -m critiq_retry.<module>`. They
run the binaries of <repo>/build, or of the folder the environment variable CRITIQ_BUILD names.
"""
import os

# The repository (the package is installed editable from it): build/, results/, docs/ are here.
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BUILD_ENV = "CRITIQ_BUILD"


def build_dir():
    """Where the binaries are: $CRITIQ_BUILD when set, else <repo>/build."""
    return os.environ.get(BUILD_ENV) or os.path.join(ROOT, "build")


BUILD_HELP = f"where the binaries are (default: ${BUILD_ENV}, else <repo>/build)"
