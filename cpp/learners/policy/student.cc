// Normalisation and the policy.bin format.
#include "policy/student.h"

#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "io/binary_io.h"

namespace critiq {
namespace {

constexpr char kMagic[8] = {'C', 'R', 'Q', 'P', 'O', 'L', '\0', '\1'};
constexpr uint32_t kVersion = 3;  // 2: the view; 3: the memory

}  // namespace

Normalizer Normalizer::Fit(const Eigen::MatrixXf& x, int flags) {
  const int dim = static_cast<int>(x.rows());
  Normalizer n = Identity(dim);
  const int features = dim - flags;
  if (x.cols() == 0) return n;
  for (int i = 0; i < features; ++i) {
    const float mean = x.row(i).mean();
    const float var = (x.row(i).array() - mean).square().mean();
    n.mean[i] = mean;
    n.inv_std[i] = 1.0f / std::max(std::sqrt(var), 1e-2f);
  }
  return n;
}

Normalizer Normalizer::Identity(int dim) {
  Normalizer n;
  n.mean = Eigen::VectorXf::Zero(dim);
  n.inv_std = Eigen::VectorXf::Ones(dim);
  return n;
}

void Normalizer::Apply(const float* in, float* out) const { ApplyHead(in, static_cast<int>(mean.size()), out); }

void Normalizer::ApplyHead(const float* in, int n, float* out) const {
  for (int i = 0; i < n; ++i) out[i] = (in[i] - mean[i]) * inv_std[i];
}

Eigen::MatrixXf Normalizer::Apply(const Eigen::MatrixXf& x) const {
  return ((x.colwise() - mean).array().colwise() * inv_std.array()).matrix();
}

void Normalizer::ApplyInPlace(Eigen::MatrixXf* x) const {
  *x = ((x->colwise() - mean).array().colwise() * inv_std.array()).matrix();
}

void Normalizer::Put(BinaryWriter& w) const {
  w.PutVec(std::vector<float>(mean.data(), mean.data() + mean.size()));
  w.PutVec(std::vector<float>(inv_std.data(), inv_std.data() + inv_std.size()));
}

void Normalizer::Get(BinaryReader& r, int dim) {
  std::vector<float> m, s;
  r.GetVec(&m, 1 << 20);
  r.GetVec(&s, 1 << 20);
  if (m.size() != static_cast<size_t>(dim) || s.size() != m.size()) r.Fail("normaliser size");
  mean = Eigen::Map<Eigen::VectorXf>(m.data(), dim);
  inv_std = Eigen::Map<Eigen::VectorXf>(s.data(), dim);
}

int64_t StudentNet::NumParams() const {
  return (memory == Memory::kGru ? gru.NumParams() : 0) + net.NumParams();
}

std::vector<float> StudentNet::GetParams() const {
  if (memory != Memory::kGru) return net.GetParams();
  std::vector<float> p = gru.GetParams();
  const std::vector<float> m = net.GetParams();
  p.insert(p.end(), m.begin(), m.end());
  return p;
}

void StudentNet::SetParams(const std::vector<float>& params) {
  if (memory != Memory::kGru) return net.SetParams(params);
  if (static_cast<int64_t>(params.size()) != NumParams()) {
    throw std::invalid_argument("StudentNet::SetParams: " + std::to_string(params.size()) + " values for " +
                                std::to_string(NumParams()) + " parameters");
  }
  const auto split = params.begin() + gru.NumParams();
  gru.SetParams(std::vector<float>(params.begin(), split));
  net.SetParams(std::vector<float>(split, params.end()));
}

void SaveStudent(const std::string& path, const StudentNet& s) {
  std::ostringstream out;
  BinaryWriter w(out);
  w.PutMagic(kMagic);
  w.Put(kVersion);
  w.Put(static_cast<uint32_t>(s.task.size()));
  w.PutArray(s.task.data(), s.task.size());
  w.Put(static_cast<uint32_t>(s.head));
  w.Put(static_cast<uint32_t>(s.view));
  w.Put(static_cast<uint32_t>(s.memory));
  w.Put(static_cast<int32_t>(s.num_options));
  w.Put(static_cast<int32_t>(s.norm.mean.size()));
  w.PutArray(s.norm.mean.data(), s.norm.mean.size());
  w.PutArray(s.norm.inv_std.data(), s.norm.inv_std.size());
  if (s.memory == Memory::kGru) s.gru.SaveTo(out);
  s.net.SaveTo(out);
  w.Check("policy file '" + path + "'");
  WriteFileAtomic(path, out.str());
}

StudentNet LoadStudent(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read policy file '" + path + "'");
  BinaryReader r(in, "'" + path + "': ");
  r.set_truncated_message("truncated policy file");
  r.ExpectMagic(kMagic, "not a policy file");
  const uint32_t version = r.ExpectVersion(kVersion, 1);
  const auto name_len = r.Get<uint32_t>();
  if (name_len > 64) r.Fail("corrupt policy file (task name)");
  StudentNet s;
  s.task.resize(name_len);
  r.GetArray(s.task.data(), name_len);
  const auto head = r.Get<uint32_t>();
  if (head > 1) r.Fail("corrupt policy file (head " + std::to_string(head) + ")");
  s.head = static_cast<PolicyHead>(head);
  if (version >= 2) {
    const auto view = r.Get<uint32_t>();
    if (view > 1) r.Fail("corrupt policy file (view " + std::to_string(view) + ")");
    s.view = static_cast<View>(view);
  }
  if (version >= 3) {
    const auto memory = r.Get<uint32_t>();
    if (memory > 2) r.Fail("corrupt policy file (memory " + std::to_string(memory) + ")");
    s.memory = static_cast<Memory>(memory);
    if (s.memory != Memory::kFlags && s.view == View::kTeacher) r.Fail("a teacher-view network has no memory setting");
  }
  const auto options = r.Get<int32_t>(), dim = r.Get<int32_t>();
  if (dim <= 0 || dim > 100000 || options < 0 || options > 64) r.Fail("corrupt policy file (shapes)");
  s.num_options = options;
  s.norm.mean.resize(dim);
  s.norm.inv_std.resize(dim);
  r.GetArray(s.norm.mean.data(), dim);
  r.GetArray(s.norm.inv_std.data(), dim);
  if (!s.norm.mean.allFinite() || !s.norm.inv_std.allFinite()) r.Fail("corrupt policy file (non-finite normaliser)");
  if (s.memory == Memory::kGru) {
    s.gru = Gru::LoadFrom(in, path);
    if (s.gru.input_dim() != dim) {
      r.Fail("GRU input " + std::to_string(s.gru.input_dim()) + " does not match the normaliser's " +
             std::to_string(dim));
    }
  }
  s.net = Mlp::LoadFrom(in, path);
  if (s.head == PolicyHead::kTanhGaussian && s.net.output_dim() % 2 != 0) {
    r.Fail("a tanh-Gaussian head needs an even output size");
  }
  const int net_in = s.memory == Memory::kGru ? s.gru.hidden_dim() : dim;
  if (s.net.input_dim() != net_in) {
    r.Fail("network input " + std::to_string(s.net.input_dim()) + " does not match the " +
           (s.memory == Memory::kGru ? "GRU's state " : "normaliser's ") + std::to_string(net_in));
  }
  r.ExpectEof("the network");
  return s;
}

}  // namespace critiq
