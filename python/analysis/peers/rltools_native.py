"""RLtools' own native SAC benchmark on Pendulum, built from its headers, for side-by-side speed
figures against bench_sac at RLtools' shapes (critiq-bench-peers --native).

The benchmark is RLtools' src/rl/environments/pendulum/sac/cpu/training.h in BENCHMARK mode
(rl-tools/rl-tools, MIT licence, Copyright (c) 2023 Jonas Eschmann; its loop configuration is
copied below): 10,000 env steps, batch 100, actor and critics 3 layers of 64 (two hidden),
100 warm-up steps, OpenBLAS, -Ofast -march=native, as its CMakeLists.txt builds the
rl_environments_pendulum_sac_benchmark target. The headers come from RLtools' Python package
(rltools, whose wheel ships them under rltools/external/rl_tools/include): the one installed in
this Python, else the wheel of RLTOOLS_VERSION downloaded with pip into the cache folder.

    python -m critiq_retry.peers.rltools_native [--cache build/peers] [--build-only]

Builds once per header set and compiler flags (the binary's name carries their hash), then runs
it and prints one JSON line: env_steps_per_s (10,000 over the loop's own time, warm-up
included), seconds, headers (the RLtools commit they name), compiler. Needs g++ and Debian's
libopenblas-dev.
"""
import argparse
import glob
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile

from critiq_retry import build_dir

RLTOOLS_VERSION = "2.2.1"
STEPS = 10000
CXX_FLAGS = ["-std=c++17", "-Ofast", "-march=native", "-DBENCHMARK", "-DRL_TOOLS_DISABLE_HDF5",
         "-DRL_TOOLS_DISABLE_TENSORBOARD", "-DRL_TOOLS_BACKEND_ENABLE_OPENBLAS"]
LIBS = ["-lopenblas", "-lpthread"]

# RLtools' training.h (BENCHMARK branch) and training.cpp, as in its repository.
SOURCE = r"""
#define RL_TOOLS_NN_DISABLE_GENERIC_FORWARD_BACKWARD
#include <rl_tools/operations/cpu_mux.h>
#include <rl_tools/nn/optimizers/adam/instance/operations_generic.h>
#include <rl_tools/nn/operations_cpu_mux.h>
#include <rl_tools/nn/layers/sample_and_squash/operations_generic.h>
#include <rl_tools/rl/environments/pendulum/operations_cpu.h>
#include <rl_tools/nn_models/mlp/operations_generic.h>
#include <rl_tools/nn_models/sequential/operations_generic.h>
#include <rl_tools/nn_models/random_uniform/operations_generic.h>
#include <rl_tools/nn/optimizers/adam/operations_generic.h>
#include <rl_tools/rl/algorithms/sac/loop/core/config.h>
#include <rl_tools/rl/loop/steps/timing/config.h>
#include <rl_tools/rl/algorithms/sac/loop/core/operations_generic.h>
#include <rl_tools/rl/loop/steps/timing/operations_cpu.h>
#include <chrono>
#include <cstdio>

namespace rlt = rl_tools;
using TEST_USE_CASE = rlt::numeric_types::UseCase<rlt::numeric_types::categories::Accumulator, float>;
using TYPE_POLICY = rlt::numeric_types::Policy<float, TEST_USE_CASE>;
using DEVICE = rlt::devices::DEVICE_FACTORY<>;
using RNG = DEVICE::SPEC::RANDOM::ENGINE<>;
using T_DEFAULT = float;
using TI = typename DEVICE::index_t;
using PENDULUM_SPEC = rlt::rl::environments::pendulum::Specification<T_DEFAULT, TI, rlt::rl::environments::pendulum::DefaultParameters<T_DEFAULT>>;
using ENVIRONMENT = rlt::rl::environments::Pendulum<PENDULUM_SPEC>;
struct LOOP_CORE_PARAMETERS: rlt::rl::algorithms::sac::loop::core::DefaultParameters<TYPE_POLICY, TI, ENVIRONMENT>{
    struct SAC_PARAMETERS: rlt::rl::algorithms::sac::DefaultParameters<TYPE_POLICY, TI, ENVIRONMENT::ACTION_DIM>{
        static constexpr TI ACTOR_BATCH_SIZE = 100;
        static constexpr TI CRITIC_BATCH_SIZE = 100;
    };
    static constexpr TI STEP_LIMIT = 10000;
    static constexpr TI ACTOR_NUM_LAYERS = 3;
    static constexpr TI ACTOR_HIDDEN_DIM = 64;
    static constexpr TI CRITIC_NUM_LAYERS = 3;
    static constexpr TI CRITIC_HIDDEN_DIM = 64;
};
using LOOP_CORE_CONFIG = rlt::rl::algorithms::sac::loop::core::Config<TYPE_POLICY, TI, RNG, ENVIRONMENT, LOOP_CORE_PARAMETERS>;
using LOOP_CONFIG = rlt::rl::loop::steps::timing::Config<LOOP_CORE_CONFIG>;
using LOOP_STATE = LOOP_CONFIG::State<LOOP_CONFIG>;

int main() {
    DEVICE device;
    LOOP_STATE ts;
    rlt::malloc(device, ts);
    rlt::init(device, ts, 0);
    const auto start = std::chrono::steady_clock::now();
    while (!rlt::step(device, ts)) {
    }
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::printf("{\"loop_steps\": %lld, \"seconds\": %.6f}\n", static_cast<long long>(ts.step), s);
    rlt::free(device, ts);
    return 0;
}
"""


def headers(cache):
    """RLtools' include folder: the installed rltools package's, else the wheel's in `cache`."""
    try:
        import rltools  # noqa: F401
        inc = os.path.join(os.path.dirname(rltools.__file__), "external", "rl_tools", "include")
        if os.path.isdir(inc):
            return inc
    except ImportError:
        pass
    root = os.path.join(cache, f"rltools-{RLTOOLS_VERSION}")
    inc = os.path.join(root, "rltools", "external", "rl_tools", "include")
    if not os.path.isdir(inc):
        with tempfile.TemporaryDirectory() as tmp:
            r = subprocess.run([sys.executable, "-m", "pip", "download", f"rltools=={RLTOOLS_VERSION}", "--no-deps",
                                "--only-binary", ":all:", "-d", tmp, "-q"], capture_output=True, text=True)
            wheels = glob.glob(os.path.join(tmp, "rltools-*.whl"))
            if r.returncode != 0 or not wheels:
                raise RuntimeError(f"cannot download RLtools {RLTOOLS_VERSION}'s wheel: {r.stderr.strip()[-300:]}")
            with zipfile.ZipFile(wheels[0]) as z:
                z.extractall(root + ".part")
        shutil.rmtree(root, ignore_errors=True)
        os.rename(root + ".part", root)
    return inc


def commit_of(inc):
    with open(os.path.join(inc, "rl_tools", "version.h")) as f:
        m = re.search(r"RL_TOOLS_COMMIT_HASH ([0-9a-f]{40})", f.read())
    return m.group(1) if m else "unknown"


def build(cache):
    """The benchmark binary (built unless there), and the RLtools commit of its headers."""
    inc = headers(cache)
    cxx = shutil.which("g++") or shutil.which("c++")
    if cxx is None:
        raise RuntimeError("no C++ compiler (apt-get install g++)")
    version = subprocess.run([cxx, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    key = hashlib.sha256("\n".join([SOURCE, inc, commit_of(inc), version, *CXX_FLAGS]).encode()).hexdigest()[:12]
    binary = os.path.join(cache, f"rltools_pendulum_sac_benchmark-{key}")
    if not os.path.exists(binary):
        os.makedirs(cache, exist_ok=True)
        src = binary + ".cc"
        with open(src, "w") as f:
            f.write(SOURCE)
        r = subprocess.run([cxx, *CXX_FLAGS, "-I", inc, src, "-o", binary + ".part", *LIBS], capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"building RLtools' benchmark failed (needs libopenblas-dev):\n{r.stderr[-2000:]}")
        os.rename(binary + ".part", binary)
    return binary, commit_of(inc), version


def run(binary):
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    r = subprocess.run([binary], capture_output=True, text=True, env=env)
    if r.returncode != 0:
        raise RuntimeError(f"{binary} failed: {r.stderr.strip()[-500:]}")
    out = json.loads(r.stdout.strip().splitlines()[-1])
    return {"env_steps_per_s": out["loop_steps"] / out["seconds"], "steps": out["loop_steps"], "seconds": out["seconds"]}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cache", default=os.path.join(build_dir(), "peers"), help="where the headers and binary go")
    p.add_argument("--build-only", action="store_true", help="build the benchmark, print its path, and exit")
    args = p.parse_args(argv)
    try:
        binary, commit, compiler = build(args.cache)
        if args.build_only:
            print(binary)
            return 0
        print(json.dumps({"peer": "rltools-native", **run(binary), "headers": commit, "compiler": compiler}))
    except (RuntimeError, OSError, ValueError) as e:
        sys.stderr.write(f"error: {e}\n")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
