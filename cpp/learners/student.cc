// Normalisation and the policy.bin format.
#include "student.h"

#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "run_io.h"

namespace critiq {
namespace {

constexpr char kMagic[8] = {'C', 'R', 'Q', 'P', 'O', 'L', '\0', '\1'};
constexpr uint32_t kVersion = 1;

template <typename T>
void Put(std::ostream& out, const T& v) {
  out.write(reinterpret_cast<const char*>(&v), sizeof(T));
}

template <typename T>
void Get(std::istream& in, T* v, const std::string& path) {
  in.read(reinterpret_cast<char*>(v), sizeof(T));
  if (!in) throw std::runtime_error("'" + path + "': truncated policy file");
}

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

void Normalizer::Apply(const float* in, float* out) const {
  for (int i = 0; i < mean.size(); ++i) out[i] = (in[i] - mean[i]) * inv_std[i];
}

Eigen::MatrixXf Normalizer::Apply(const Eigen::MatrixXf& x) const {
  return ((x.colwise() - mean).array().colwise() * inv_std.array()).matrix();
}

void SaveStudent(const std::string& path, const StudentNet& s) {
  std::ostringstream out;
  out.write(kMagic, sizeof(kMagic));
  Put(out, kVersion);
  Put(out, static_cast<uint32_t>(s.task.size()));
  out.write(s.task.data(), s.task.size());
  Put(out, static_cast<uint32_t>(s.head));
  Put(out, static_cast<int32_t>(s.num_options));
  Put(out, static_cast<int32_t>(s.norm.mean.size()));
  out.write(reinterpret_cast<const char*>(s.norm.mean.data()), sizeof(float) * s.norm.mean.size());
  out.write(reinterpret_cast<const char*>(s.norm.inv_std.data()),
            sizeof(float) * s.norm.inv_std.size());
  s.net.SaveTo(out);
  WriteFileAtomic(path, out.str());
}

StudentNet LoadStudent(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read policy file '" + path + "'");
  char magic[8];
  in.read(magic, sizeof(magic));
  if (!in || std::memcmp(magic, kMagic, sizeof(kMagic)) != 0) {
    throw std::runtime_error("'" + path + "' is not a policy file (bad magic)");
  }
  uint32_t version = 0, name_len = 0;
  Get(in, &version, path);
  if (version != kVersion) {
    throw std::runtime_error("'" + path + "': unsupported policy file version " +
                             std::to_string(version));
  }
  Get(in, &name_len, path);
  if (name_len > 64) throw std::runtime_error("'" + path + "': corrupt policy file (task name)");
  StudentNet s;
  s.task.resize(name_len);
  in.read(s.task.data(), name_len);
  uint32_t head = 0;
  Get(in, &head, path);
  if (head > 1) throw std::runtime_error("'" + path + "': corrupt policy file (head " + std::to_string(head) + ")");
  s.head = static_cast<PolicyHead>(head);
  int32_t options = 0, dim = 0;
  Get(in, &options, path);
  Get(in, &dim, path);
  if (!in || dim <= 0 || dim > 100000 || options < 0 || options > 64) {
    throw std::runtime_error("'" + path + "': corrupt policy file (shapes)");
  }
  s.num_options = options;
  s.norm.mean.resize(dim);
  s.norm.inv_std.resize(dim);
  in.read(reinterpret_cast<char*>(s.norm.mean.data()), sizeof(float) * dim);
  in.read(reinterpret_cast<char*>(s.norm.inv_std.data()), sizeof(float) * dim);
  if (!in) throw std::runtime_error("'" + path + "': truncated policy file");
  s.net = Mlp::LoadFrom(in, path);
  if (s.head == PolicyHead::kTanhGaussian && s.net.output_dim() % 2 != 0) {
    throw std::runtime_error("'" + path + "': a tanh-Gaussian head needs an even output size");
  }
  if (s.net.input_dim() != dim) {
    throw std::runtime_error("'" + path + "': network input " + std::to_string(s.net.input_dim()) +
                             " does not match the normaliser's " + std::to_string(dim));
  }
  return s;
}

}  // namespace critiq
