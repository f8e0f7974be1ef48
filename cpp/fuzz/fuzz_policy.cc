// policy.bin (and the MLP format inside it): any bytes are refused with one error or load into
// a network whose forward pass runs.
#include <stdexcept>

#include "fuzz_util.h"
#include "policy/student.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace critiq;
  const std::string path = FuzzInputFile(data, size, "policy.bin");
  try {
    const StudentNet s = LoadStudent(path);
    StudentNetPolicy policy(s);
    StudentObs obs;
    obs.x = Eigen::VectorXf::Zero(NetObsDim(s));
    std::vector<float> action(policy.action_dim());
    Rng rng(1);
    policy.ActStudent(obs, rng, action.data());
  } catch (const std::runtime_error&) {
  }
  try {
    Mlp::Load(path);
  } catch (const std::runtime_error&) {
  }
  return 0;
}
