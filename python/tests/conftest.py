from critiq_retry import ROOT, build_dir

# The binaries the tests run: <repo>/build, or $CRITIQ_BUILD (the tools under test use the same).
BUILD = build_dir()
