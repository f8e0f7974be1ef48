// Hostile files: a table of corruptions, per format a user can hand in (policy.bin, the MLP
// inside it, the ReTRy checkpoint, config.json of both learners, --perturb specs, the replay
// buffer), each refused with one line that says what is wrong, and nothing written meanwhile.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>

#include "imitation/imitation_config.h"
#include "perturbation.h"
#include "policy/student.h"
#include "rl/retry.h"
#include "rl/retry_checkpoint.h"
#include "run/run_io.h"
#include "sac/replay_buffer.h"
#include "test_util.h"

namespace critiq {
namespace {

namespace fs = std::filesystem;
using Bytes = std::string;
using testutil::ReadAll;


void WriteAll(const fs::path& p, const Bytes& b) {
  std::ofstream out(p, std::ios::binary | std::ios::trunc);
  out << b;
}

template <typename T>
Bytes Poke(Bytes b, size_t offset, T v) {
  std::memcpy(&b[offset], &v, sizeof v);
  return b;
}

// The real files, made once: a policy.bin, a checkpoint, both configs.
struct Files {
  fs::path dir = fs::temp_directory_path() / "critiq_malformed_input_test";
  Bytes policy, checkpoint, replay;
  nlohmann::json retry_config, imitation_config;
  size_t mlp_start = 0;  // where the MLP format begins inside policy.bin

  Files() {
    fs::remove_all(dir);
    fs::create_directories(dir);
    StudentNet s;
    s.task = "coin";
    s.num_options = 3;
    s.norm = Normalizer::Identity(5);
    Rng rng(1);
    s.net = Mlp({5, 8, 2}, Activation::kRelu, Activation::kTanh, rng);
    SaveStudent((dir / "policy.bin").string(), s);
    policy = ReadAll(dir / "policy.bin");
    mlp_start = policy.find("CRQMLP");
    RetryConfig c;
    ApplyPreset("coin-small", &c);
    RunOptions run;
    run.progress = false;
    run.checkpoint_every_s = 0;
    run.stop_after_checkpoints = 1;
    fs::create_directories(dir / "run");
    TrainRetry(c, (dir / "run").string(), run);
    checkpoint = ReadAll(dir / "run" / "checkpoint.bin");
    retry_config = ToJson(Resolve(c));
    ImitationConfig ic;
    imitation_config = ToJson(ic);
    ReplayBuffer b(5, 2, 16);
    const float o[5] = {1, 2, 3, 4, 5}, a[2] = {0.5f, -0.5f};
    for (int i = 0; i < 10; ++i) b.Add(o, a, 1.0f, o, false, 1);
    std::ostringstream out;
    b.SaveTo(out);
    replay = out.str();
  }
};

const Files& Real() {
  static const Files f;
  return f;
}

struct Case {
  std::string format, corruption, needle;
  std::function<void()> load;  // must throw
};

void LoadPolicyBytes(const Bytes& b) {
  const fs::path p = Real().dir / "case_policy.bin";
  WriteAll(p, b);
  LoadStudent(p.string());
}

void LoadCheckpointBytes(const Bytes& b) {
  const fs::path p = Real().dir / "case_checkpoint.bin";
  WriteAll(p, b);
  ConfigFromPayload(ReadCheckpointPayload(p.string()), p.string());
}

template <typename FromJson>
void LoadConfigText(const std::string& text, FromJson from_json) {
  const fs::path p = Real().dir / "case_config.json";
  WriteAll(p, text);
  nlohmann::json j = ReadJsonFile(p.string());
  Validate(from_json(j));
}

void LoadRetryJson(const nlohmann::json& j) { LoadConfigText(j.dump(), RetryConfigFromJson); }
void LoadImitationJson(const nlohmann::json& j) { LoadConfigText(j.dump(), ImitationConfigFromJson); }

void LoadReplayBytes(const Bytes& b) {
  ReplayBuffer buf(5, 2, 16);
  std::istringstream in(b);
  buf.LoadFrom(in, "replay");
}

std::vector<Case> Cases() {
  const Files& f = Real();
  const Bytes& P = f.policy;
  const size_t task_len_at = 12, head_at = 16 + 4, view_at = 24, memory_at = 28, options_at = 32, dim_at = 36,
               mean_at = 40;
  const size_t m = f.mlp_start;  // MLP: magic 8, version 4, count 4, sizes 3 x 4, acts 8, params 8
  std::vector<Case> c = {
      {"policy.bin", "empty file", "truncated", [] { LoadPolicyBytes(""); }},
      {"policy.bin", "another format's magic", "not a policy file", [=] { LoadPolicyBytes("PK\x03\x04" + P.substr(4)); }},
      {"policy.bin", "a newer version", "unsupported format version 9", [=] { LoadPolicyBytes(Poke<uint32_t>(P, 8, 9)); }},
      {"policy.bin", "cut in half", "truncated", [=] { LoadPolicyBytes(P.substr(0, P.size() / 2)); }},
      {"policy.bin", "cut by one byte", "truncated", [=] { LoadPolicyBytes(P.substr(0, P.size() - 1)); }},
      {"policy.bin", "task name length 4 GB", "corrupt policy file (task name)",
       [=] { LoadPolicyBytes(Poke<uint32_t>(P, task_len_at, 0xFFFFFFFFu)); }},
      {"policy.bin", "unknown head", "corrupt policy file (head 7)", [=] { LoadPolicyBytes(Poke<uint32_t>(P, head_at, 7)); }},
      {"policy.bin", "unknown view", "corrupt policy file (view 7)", [=] { LoadPolicyBytes(Poke<uint32_t>(P, view_at, 7)); }},
      {"policy.bin", "unknown memory", "corrupt policy file (memory 7)",
       [=] { LoadPolicyBytes(Poke<uint32_t>(P, memory_at, 7)); }},
      {"policy.bin", "negative observation size", "corrupt policy file (shapes)",
       [=] { LoadPolicyBytes(Poke<int32_t>(P, dim_at, -5)); }},
      {"policy.bin", "observation size 2^30", "corrupt policy file (shapes)",
       [=] { LoadPolicyBytes(Poke<int32_t>(P, dim_at, 1 << 30)); }},
      {"policy.bin", "1,000 options", "corrupt policy file (shapes)",
       [=] { LoadPolicyBytes(Poke<int32_t>(P, options_at, 1000)); }},
      {"policy.bin", "NaN in the normaliser", "non-finite normaliser",
       [=] { LoadPolicyBytes(Poke<float>(P, mean_at, std::nanf(""))); }},
      {"policy.bin", "infinite inverse std", "non-finite normaliser",
       [=] { LoadPolicyBytes(Poke<float>(P, mean_at + 5 * 4, INFINITY)); }},
      {"policy.bin", "trailing garbage", "trailing bytes", [=] { LoadPolicyBytes(P + "junk"); }},
      {"MLP in policy.bin", "bad MLP magic", "not a critiq MLP file", [=] { LoadPolicyBytes(Poke<char>(P, m, 'X')); }},
      {"MLP in policy.bin", "1,000 layers", "corrupt header: 1000 layer sizes",
       [=] { LoadPolicyBytes(Poke<uint32_t>(P, m + 12, 1000)); }},
      {"MLP in policy.bin", "a layer of width 0", "layer size 0", [=] { LoadPolicyBytes(Poke<uint32_t>(P, m + 20, 0)); }},
      {"MLP in policy.bin", "layers of width 2^20 (a terabyte of weights)", "parameters",
       [=] {
         Bytes b = Poke<uint32_t>(P, m + 16, 1u << 20);
         LoadPolicyBytes(Poke<uint32_t>(b, m + 20, 1u << 20));
       }},
      {"MLP in policy.bin", "parameter count off by one", "corrupt header",
       [=] { LoadPolicyBytes(Poke<uint64_t>(P, m + 36, 0)); }},
      {"MLP in policy.bin", "unknown activation", "activation", [=] { LoadPolicyBytes(Poke<uint32_t>(P, m + 28, 9)); }},
      {"MLP in policy.bin", "NaN weight", "non-finite parameter", [=] { LoadPolicyBytes(Poke<float>(P, m + 44, std::nanf(""))); }},
      {"checkpoint.bin", "missing", "cannot read",
       [=] { ConfigFromPayload(ReadCheckpointPayload((f.dir / "nope.bin").string()), "x"); }},
      {"checkpoint.bin", "empty", "truncated", [] { LoadCheckpointBytes(""); }},
      {"checkpoint.bin", "a policy.bin instead", "not a checkpoint", [=] { LoadCheckpointBytes(P); }},
      {"checkpoint.bin", "a newer version", "format version 99", [=] { LoadCheckpointBytes(Poke<uint32_t>(f.checkpoint, 8, 99)); }},
      {"checkpoint.bin", "payload length 2^60", "truncated",
       [=] { LoadCheckpointBytes(Poke<uint64_t>(f.checkpoint, 12, 1ull << 60)); }},
      {"checkpoint.bin", "cut in the payload", "truncated",
       [=] { LoadCheckpointBytes(f.checkpoint.substr(0, f.checkpoint.size() - 100)); }},
      {"checkpoint.bin", "one flipped payload byte", "checksum mismatch",
       [=] {
         Bytes b = f.checkpoint;
         b[b.size() / 2] ^= 0x40;
         LoadCheckpointBytes(b);
       }},
      {"config.json (retry)", "not JSON", "not JSON", [] { LoadConfigText("{\"task\": ", RetryConfigFromJson); }},
      {"config.json (retry)", "NaN (not JSON)", "not JSON", [] { LoadConfigText("{\"seed\": NaN}", RetryConfigFromJson); }},
      {"config.json (retry)", "a number where a string goes", "setting 'task': not a string",
       [=] {
         nlohmann::json j = f.retry_config;
         j["task"] = 3;
         LoadRetryJson(j);
       }},
      {"config.json (retry)", "an unknown key", "unknown setting 'lr'",
       [=] {
         nlohmann::json j = f.retry_config;
         j["lr"] = 0.1;
         LoadRetryJson(j);
       }},
      {"config.json (retry)", "a missing key", "missing setting 'lanes'",
       [=] {
         nlohmann::json j = f.retry_config;
         j.erase("lanes");
         LoadRetryJson(j);
       }},
      {"config.json (retry)", "a future version", "version 99",
       [=] {
         nlohmann::json j = f.retry_config;
         j["version"] = 99;
         LoadRetryJson(j);
       }},
      {"config.json (retry)", "zero lanes", "lanes must be in 1..256",
       [=] {
         nlohmann::json j = f.retry_config;
         j["lanes"] = 0;
         LoadRetryJson(j);
       }},
      {"config.json (retry)", "an unknown choice", "unknown bank_sampling 'greedy'",
       [=] {
         nlohmann::json j = f.retry_config;
         j["bank_sampling"] = "greedy";
         LoadRetryJson(j);
       }},
      {"config.json (retry)", "a nested key of the wrong type", "sac.gamma",
       [=] {
         nlohmann::json j = f.retry_config;
         j["sac"]["gamma"] = "high";
         LoadRetryJson(j);
       }},
      {"config.json (retry)", "an array, not an object", "config", [] { LoadConfigText("[1, 2]", RetryConfigFromJson); }},
      {"config.json (imitation)", "kappa 2", "kappa", [=] {
         nlohmann::json j = f.imitation_config;
         j["kappa"] = 2.0;
         LoadImitationJson(j);
       }},
      {"config.json (imitation)", "an unknown method", "unknown method 'ppo'", [=] {
         nlohmann::json j = f.imitation_config;
         j["method"] = "ppo";
         LoadImitationJson(j);
       }},
      {"config.json (imitation)", "a negative count", "iterations", [=] {
         nlohmann::json j = f.imitation_config;
         j["iterations"] = -3;
         LoadImitationJson(j);
       }},
      {"--perturb", "an unknown key", "unknown", [] { ParsePerturbation("gravity=2", "drawer"); }},
      {"--perturb", "a key of another task", "block_mass", [] { ParsePerturbation("block_mass=2", "drawer"); }},
      {"--perturb", "a repeated key", "drawer_friction", [] { ParsePerturbation("drawer_friction=2,drawer_friction=3", "drawer"); }},
      {"--perturb", "a negative factor", "drawer_friction", [] { ParsePerturbation("drawer_friction=-1", "drawer"); }},
      {"--perturb", "nan", "obs_noise", [] { ParsePerturbation("obs_noise=nan", "nav"); }},
      {"--perturb", "inf", "obs_noise", [] { ParsePerturbation("obs_noise=inf", "nav"); }},
      {"--perturb", "no value", "obs_noise", [] { ParsePerturbation("obs_noise=", "nav"); }},
      {"--perturb", "zero block mass", "block_mass", [] { ParsePerturbation("block_mass=0", "push"); }},
      {"replay buffer", "another shape", "shape mismatch", [=] {
         ReplayBuffer other(5, 3, 16);
         std::istringstream in(f.replay);
         other.LoadFrom(in, "replay");
       }},
      {"replay buffer", "more stored than its capacity", "corrupt header",
       [=] { LoadReplayBytes(Poke<int64_t>(f.replay, 8 + 4 + 8 + 8, 1000)); }},
      {"replay buffer", "cut short", "truncated", [=] { LoadReplayBytes(f.replay.substr(0, f.replay.size() - 7)); }},
  };
  return c;
}

TEST(MalformedInput, EveryCorruptionIsRefusedWithOneLineSayingWhat) {
  const std::vector<Case> cases = Cases();
  ASSERT_GE(cases.size(), 30u);
  const std::string run_files = ReadAll(Real().dir / "run" / "config.json") + ReadAll(Real().dir / "run" / "checkpoint.bin");
  int refused = 0;
  for (const Case& c : cases) {
    try {
      c.load();
      ADD_FAILURE() << c.format << ", " << c.corruption << ": accepted";
    } catch (const std::exception& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find(c.needle), std::string::npos) << c.format << ", " << c.corruption << ": " << what;
      EXPECT_EQ(what.find('\n'), std::string::npos) << c.format << ", " << c.corruption << ": " << what;
      ++refused;
      if (std::getenv("MALFORMED_VERBOSE")) std::printf("| %s | %s | %s |\n", c.format.c_str(), c.corruption.c_str(), what.c_str());
    }
  }
  EXPECT_EQ(refused, static_cast<int>(cases.size()));
  // Loading never writes: the run folder the checkpoint came from is as it was.
  EXPECT_EQ(ReadAll(Real().dir / "run" / "config.json") + ReadAll(Real().dir / "run" / "checkpoint.bin"), run_files);
}

}  // namespace
}  // namespace critiq
