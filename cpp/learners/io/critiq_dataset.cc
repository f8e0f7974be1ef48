// critiq_train's DIR/dataset: its .npy files written and read back, checked by name.
#include "io/critiq_dataset.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <stdexcept>

#include "io/files.h"
#include "io/npy.h"

namespace critiq {

void CritiqDataset::Write(const std::string& dir) const {
  PrepareOutDir(dir, {}, true);
  WriteNpy(dir + "/student_obs.npy", obs.data(), {size(), obs_dim});
  WriteNpy(dir + "/teacher_action.npy", act.data(), {size(), act_dim});
  WriteNpy(dir + "/iteration.npy", iteration.data(), {size()});
  WriteNpy(dir + "/steps_to_go.npy", steps_to_go.data(), {size()});
  if (!label_weight.empty()) WriteNpy(dir + "/label_weight.npy", label_weight.data(), {size()});
  if (sequences) {
    WriteNpy(dir + "/sequence_start.npy", sequence_start.data(), {size()});
    WriteNpy(dir + "/labelled.npy", labelled.data(), {size()});
  }
  if (!keep_states) return;
  const auto n = static_cast<int64_t>(states.size());
  const int64_t sim_dim = n ? static_cast<int64_t>(states[0].sim.size()) : 0;
  std::vector<int32_t> context(n);
  std::vector<uint8_t> tried(n * num_options);
  std::vector<double> sim(n * sim_dim);
  for (int64_t i = 0; i < n; ++i) {
    const EnvSnapshot& s = states[i];
    context[i] = s.context;
    std::copy(s.tried.begin(), s.tried.end(), tried.begin() + i * num_options);
    std::copy(s.sim.begin(), s.sim.end(), sim.begin() + i * sim_dim);
  }
  WriteNpy(dir + "/state_pair.npy", state_pair.data(), {n});
  WriteNpy(dir + "/state_context.npy", context.data(), {n});
  WriteNpy(dir + "/state_tried.npy", tried.data(), {n, static_cast<int64_t>(num_options)});
  WriteNpy(dir + "/state_sim.npy", sim.data(), {n, sim_dim});
}

CritiqPairs ReadCritiqPairs(const std::string& dir, int obs_dim, int act_dim, bool label_weights) {
  const NpyMatrix obs = ReadNpyMatrix(dir + "/student_obs.npy");
  const NpyMatrix act = ReadNpyMatrix(dir + "/teacher_action.npy");
  auto fail = [&](const std::string& what) { throw std::invalid_argument("bc_dataset '" + dir + "': " + what); };
  if (obs.rows == 0) fail("no pairs");
  if (obs.cols != obs_dim || act.cols != act_dim || act.rows != obs.rows) {
    fail(std::to_string(obs.rows) + "x" + std::to_string(obs.cols) + " observations and " +
         std::to_string(act.rows) + "x" + std::to_string(act.cols) + " actions, this task's are " +
         std::to_string(obs_dim) + " and " + std::to_string(act_dim) + " wide");
  }
  CritiqPairs p;
  // .npy rows are pairs: as column-major (dim, pairs) matrices they are the columns.
  p.obs = Eigen::Map<const Eigen::MatrixXf>(obs.data.data(), obs_dim, obs.rows);
  p.act = Eigen::Map<const Eigen::MatrixXf>(act.data.data(), act_dim, act.rows);
  if (!label_weights) return p;
  const std::string path = dir + "/label_weight.npy";
  if (!std::filesystem::exists(path)) {
    fail("no label_weight.npy, which bc_label_weights draws by (critiq_train writes it when it weighs its "
         "labels, --label-discount < 1; --bc-uniform-pairs draws the pairs uniformly)");
  }
  const NpyMatrix w = ReadNpyMatrix(path);
  if (w.rows != obs.rows || w.cols != 1) {
    fail("label_weight.npy holds " + std::to_string(w.rows) + "x" + std::to_string(w.cols) + " values for " +
         std::to_string(obs.rows) + " pairs");
  }
  double total = 0.0;
  for (int64_t i = 0; i < w.rows; ++i) {
    const float x = w.data[i];
    if (!std::isfinite(x) || x < 0.f) fail("label_weight.npy: weight " + std::to_string(i) + " is " + std::to_string(x));
    total += x;
  }
  if (total <= 0.0) fail("label_weight.npy: every weight is 0");
  p.label_weight = w.data;
  return p;
}

std::vector<EnvSnapshot> ReadCritiqStates(const std::string& dir, int64_t sim_dim, int num_options) {
  auto fail = [&](const std::string& what) { throw std::invalid_argument("bank_dataset '" + dir + "': " + what); };
  if (!std::filesystem::exists(dir + "/state_sim.npy")) {
    fail("no state_sim.npy (critiq_train writes the states with --save-states)");
  }
  const NpyArray<int32_t> context = ReadNpy<int32_t>(dir + "/state_context.npy");
  const NpyArray<uint8_t> tried = ReadNpy<uint8_t>(dir + "/state_tried.npy");
  const NpyArray<double> sim = ReadNpy<double>(dir + "/state_sim.npy");
  if (sim.rows == 0) fail("no states");
  if (sim.cols != sim_dim || tried.cols != num_options || context.cols != 1 || tried.rows != sim.rows ||
      context.rows != sim.rows) {
    fail(std::to_string(sim.rows) + "x" + std::to_string(sim.cols) + " simulator arrays, " +
         std::to_string(tried.rows) + "x" + std::to_string(tried.cols) + " flags and " +
         std::to_string(context.rows) + " contexts; this task's states have " + std::to_string(sim_dim) +
         " simulator values and " + std::to_string(num_options) + " flags");
  }
  std::vector<EnvSnapshot> out(sim.rows);
  for (int64_t i = 0; i < sim.rows; ++i) {
    EnvSnapshot& st = out[i];
    st.sim.assign(sim.data.begin() + i * sim_dim, sim.data.begin() + (i + 1) * sim_dim);
    st.tried.assign(tried.data.begin() + i * num_options, tried.data.begin() + (i + 1) * num_options);
    st.context = context.data[i];
    for (uint8_t t : st.tried) {
      if (t > 1) fail("state " + std::to_string(i) + ": a flag of " + std::to_string(t));
    }
    if (st.context < 0 || st.context >= std::max(1, num_options)) {
      fail("state " + std::to_string(i) + ": context " + std::to_string(st.context));
    }
    for (double x : st.sim) {
      if (!std::isfinite(x)) fail("state " + std::to_string(i) + ": a non-finite simulator value");
    }
  }
  return out;
}

}  // namespace critiq
