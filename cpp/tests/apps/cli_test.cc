// The binaries at their boundary: bad input gives one clear "error:" line and a non-zero exit,
// --help exits 0, and a previous run's files are never overwritten without --overwrite.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "test_util.h"

namespace {

struct CmdResult {
  int status;
  std::string output;  // stdout and stderr
};

CmdResult Exec(const std::string& args) {
  const auto r = critiq::testutil::Shell(std::string(CRITIQ_BUILD_DIR) + "/" + args + " 2>&1");
  return {r.status, r.output};
}

// Fails unless the command exits non-zero with exactly one line, starting "error:", containing
// `needle`.
void ExpectError(const std::string& args, const std::string& needle) {
  const CmdResult r = Exec(args);
  EXPECT_NE(r.status, 0) << args;
  EXPECT_EQ(r.output.rfind("error: ", 0), 0u) << args << "\n" << r.output;
  EXPECT_NE(r.output.find(needle), std::string::npos) << args << "\n" << r.output;
  EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << args << "\n" << r.output;
}

TEST(CliTest, EvaluateBadInput) {
  ExpectError("evaluate --task kitchen", "kitchen");
  ExpectError("evaluate --task drawer --options 9", "number of options must be in 2..5");
  ExpectError("evaluate --task nav --options 1", "number of options must be in 2..6");
  ExpectError("evaluate --task drawer --models /nonexistent", "cannot read model file");
  ExpectError("evaluate --task drawer --bogus 3", "--bogus");
  ExpectError("evaluate --task drawer --episodes abc", "episodes");
  ExpectError("evaluate --policy /nonexistent/policy.bin", "cannot read policy file");
  ExpectError("evaluate --policy /etc/hostname", "bad magic");
}

TEST(CliTest, MalformedModelFile) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "critiq_cli_bad_models";
  fs::create_directories(dir);
  fs::copy_file(fs::path(CRITIQ_MODELS_DIR) / "stretch.xml", dir / "stretch.xml",
                fs::copy_options::overwrite_existing);
  std::ofstream(dir / "navigation_search.xml") << "<mujoco><worldbody><geom type=\"sphere\"/>";
  ExpectError("evaluate --task nav --models " + dir.string(), "navigation_search.xml");
  fs::remove_all(dir);
}

TEST(CliTest, CritiqTrainBadInput) {
  ExpectError("critiq_train --task drawer --method gail --out /tmp/critiq_cli_x", "unknown method");
  ExpectError("critiq_train --task drawer --method critiq --kappa 1.5 --out /tmp/critiq_cli_x",
              "kappa must be in (0, 1)");
  ExpectError("critiq_train --task drawer --method critiq --kappa 0 --out /tmp/critiq_cli_x",
              "kappa must be in (0, 1)");
  ExpectError("critiq_train --task drawer --method bc", "--out");
}

TEST(CliTest, CorruptPolicyFile) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "critiq_cli_policy";
  fs::remove_all(dir);
  const CmdResult r = Exec("critiq_train --task coin --method bc --hidden 16 --bc-steps 50 "
                     "--val-episodes 2 --eval-episodes 2 --quiet --out " + dir.string());
  ASSERT_EQ(r.status, 0) << r.output;
  std::ifstream in(dir / "policy.bin", std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string bytes = ss.str();
  std::ofstream(dir / "cut.bin", std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  ExpectError("evaluate --policy " + (dir / "cut.bin").string(), "truncated");
  const CmdResult ok = Exec("evaluate --policy " + (dir / "policy.bin").string() + " --episodes 3 --quiet");
  EXPECT_EQ(ok.status, 0) << ok.output;
  fs::remove_all(dir);
}

TEST(CliTest, NothingOverwrittenWithoutOverwrite) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "critiq_cli_overwrite";
  fs::remove_all(dir);
  const std::string train = "critiq_train --task coin --method bc --hidden 16 --bc-steps 50 "
                            "--val-episodes 2 --eval-episodes 2 --quiet --out " + dir.string();
  ASSERT_EQ(Exec(train).status, 0);
  std::ifstream f(dir / "final.json");
  std::stringstream before;
  before << f.rdbuf();
  ExpectError(train + " --seed 5", "--overwrite");
  ExpectError("evaluate --task coin --episodes 2 --out " + dir.string(), "--overwrite");
  std::ifstream g(dir / "final.json");
  std::stringstream after;
  after << g.rdbuf();
  EXPECT_EQ(before.str(), after.str());
  EXPECT_EQ(Exec(train + " --seed 5 --overwrite").status, 0);
  fs::remove_all(dir);
}

TEST(CliTest, HelpExitsZero) {
  for (const char* bin : {"evaluate", "bench_sim", "bench_mlp", "bench_sac", "critiq_train", "retry_train"}) {
    const CmdResult r = Exec(std::string(bin) + " --help");
    EXPECT_EQ(r.status, 0) << bin;
    EXPECT_NE(r.output.find("--"), std::string::npos) << bin;
  }
}

// --help types each value (INT, FLOAT, the choices), shows floats as written (0.05, not the
// 0.0500000007 of a float's double), no default on a required flag, no CLI11 "{false}".
TEST(CliTest, HelpIsTyped) {
  auto line = [](const std::string& help, const std::string& flag) {
    const size_t at = help.find("  " + flag + " ");
    return at == std::string::npos ? std::string() : help.substr(at, help.find('\n', at) - at);
  };
  const std::string retry = Exec("retry_train --help").output;
  EXPECT_NE(line(retry, "--steps").find("--steps INT"), std::string::npos) << retry;
  EXPECT_NE(line(retry, "--gamma").find("--gamma FLOAT"), std::string::npos) << retry;
  EXPECT_NE(line(retry, "--bank-sampling").find("{uniform,by_level}"), std::string::npos) << retry;
  EXPECT_NE(line(retry, "--hidden").find("INT,..."), std::string::npos) << retry;
  EXPECT_NE(line(retry, "--norm-min-std").find("(default 0.05)"), std::string::npos) << retry;
  EXPECT_NE(retry.find("--task {drawer,push,nav,coin,pendulum}"), std::string::npos) << retry;
  EXPECT_EQ(retry.find("0000000"), std::string::npos) << retry;
  EXPECT_EQ(retry.find("{false}"), std::string::npos) << retry;
  EXPECT_EQ(retry.find(" TEXT:"), std::string::npos) << retry;
  const std::string method = line(retry, "--method");
  EXPECT_NE(method.find("required"), std::string::npos) << method;
  EXPECT_EQ(method.find("default"), std::string::npos) << method;
  const std::string critiq = Exec("critiq_train --help").output;
  EXPECT_NE(critiq.find("--method {bc,dagger,critiq}"), std::string::npos) << critiq;
  EXPECT_NE(line(Exec("evaluate --help").output, "--episodes").find("--episodes INT"), std::string::npos);
}

// Every missing required flag is named at once.
TEST(CliTest, MissingRequiredFlagsAreNamedTogether) {
  ExpectError("retry_train", "--task, --method and --out are required");
  ExpectError("critiq_train --task coin", "--method and --out are required");
  ExpectError("retry_train --task coin --method sac", "--out is required");
}

// A budget that ends inside the warm-up would make no update: refused before anything runs.
TEST(CliTest, RetryBudgetWithoutUpdatesIsRefused) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "critiq_cli_no_updates";
  fs::remove_all(dir);
  ExpectError("retry_train --task coin --method retry --steps 10 --rounds 1 --out " + dir.string(),
              "a budget of 10 steps makes no update");
  ExpectError("retry_train --task coin --method sac --steps 600 --rounds 1 --warmup 600 --out " + dir.string(),
              "raise --steps or lower --warmup");
  EXPECT_FALSE(fs::exists(dir));
}

// A --teacher file the run would refuse is refused before the run makes its folder.
TEST(CliTest, BadTeacherFileIsRefusedBeforeTheFolderIsMade) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "critiq_cli_bad_teacher";
  fs::remove_all(dir);
  ExpectError("critiq_train --task coin --method critiq --teacher /nonexistent/policy.bin --out " + dir.string(),
              "cannot read policy file");
  ExpectError("retry_train --task coin --method retry --teacher /etc/hostname --out " + dir.string(), "bad magic");
  EXPECT_FALSE(fs::exists(dir));
}

nlohmann::json ReadJson(const std::filesystem::path& path) {
  std::ifstream in(path);
  return nlohmann::json::parse(in);
}

// --render writes the PNG frames of the first episode (and its MP4 when ffmpeg is on PATH)
// without changing the evaluation's numbers.
TEST(CliTest, EvaluateRendersFrames) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "critiq_cli_render";
  fs::remove_all(dir);
  const std::string eval = "evaluate --task drawer --episodes 1 --quiet";
  const CmdResult r = Exec(eval + " --render " + (dir / "frames").string() + " --out " +
                           (dir / "with").string());
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_TRUE(fs::exists(dir / "frames/episode_000/frame_0000.png"));
  int frames = 0;
  for (const auto& e : fs::directory_iterator(dir / "frames/episode_000")) frames += e.is_regular_file();
  EXPECT_GT(frames, 10);  // the reset frame and one per step
  if (std::system("command -v ffmpeg >/dev/null 2>&1") == 0) {
    EXPECT_GT(fs::file_size(dir / "frames/episode_000.mp4"), 1000u) << r.output;
  } else {
    EXPECT_NE(r.output.find("ffmpeg is not on PATH"), std::string::npos) << r.output;
  }
  ASSERT_EQ(Exec(eval + " --out " + (dir / "without").string()).status, 0);
  nlohmann::json with = ReadJson(dir / "with/final.json"), without = ReadJson(dir / "without/final.json");
  with.erase("wall_time_s");
  without.erase("wall_time_s");
  EXPECT_EQ(with, without);

  ExpectError(eval + " --render " + (dir / "frames").string(), "--overwrite");
  ExpectError("evaluate --task coin --episodes 1 --render " + (dir / "coin").string(), "no MuJoCo scene");
  fs::remove_all(dir);
}

TEST(CliTest, EvaluatePerturb) {
  ExpectError("evaluate --task drawer --perturb wind=2", "unknown key 'wind'");
  ExpectError("evaluate --task drawer --perturb block_mass=2", "block_mass does not apply to drawer");
  ExpectError("evaluate --task push --perturb block_mass=-1", "block_mass must be > 0");
  ExpectError("evaluate --task nav --perturb obs_noise=abc", "obs_noise must be a number");
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "critiq_cli_perturb";
  fs::remove_all(dir);
  const CmdResult r = Exec("evaluate --task drawer --episodes 2 --quiet --perturb "
                           "drawer_friction=1.5,obs_noise=0.001 --out " + dir.string());
  ASSERT_EQ(r.status, 0) << r.output;
  const nlohmann::json j = ReadJson(dir / "final.json");
  EXPECT_EQ(j["perturb"], nlohmann::json({{"drawer_friction", 1.5}, {"obs_noise", 0.001}}));
  fs::remove_all(dir);
}

// A tiny ReTRy run on Coin Search (about a second).
std::string RetryTrain(const std::string& out) {
  return "retry_train --task coin --method retry --steps 1500 --rounds 3 --warmup 300 --batch 32 "
         "--hidden 16,16 --teacher-episodes 10 --teacher-rollouts 5 --val-episodes 4 "
         "--eval-episodes 4 --quiet --out " + out;
}

std::string Slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

TEST(CliTest, RetryTrainBadInput) {
  const std::string base = "retry_train --task coin --out /tmp/critiq_cli_retry_x ";
  ExpectError(base + "--method ppo", "unknown method 'ppo'");
  ExpectError(base + "--method sac --steps abc", "--steps");
  ExpectError(base + "--method sac --steps -5", "steps must be >= 0, got -5");
  // Sizes that would allocate more than any machine has are refused before anything runs.
  ExpectError(base + "--method sac --buffer 10000000000000", "buffer must be in 1..100000000");
  ExpectError(base + "--method sac --gamma 1.5", "gamma must be in [0, 1]");
  ExpectError(base + "--method sac --tau nan", "tau");
  ExpectError(base + "--method retry --reset-share 2", "reset_share must be in [0, 1]");
  ExpectError(base + "--method sac --hidden 64,0", "hidden entries must be in 1..65536");
  ExpectError(base + "--method sac --actor-lr -1", "actor_lr must be > 0");
  ExpectError(base + "--method sac --bank-sampling greedy", "unknown bank_sampling 'greedy'");
  ExpectError(base + "--method sac --preset paperr", "unknown preset 'paperr'");
  ExpectError(base + "--method sac --threads 0", "threads");
  ExpectError("retry_train --task kitchen --method sac --out /tmp/critiq_cli_retry_x", "kitchen");
  ExpectError("retry_train --task pendulum --method retry --out /tmp/critiq_cli_retry_x",
              "pendulum has no success condition");
  ExpectError("retry_train --task coin --method sac", "--out is required");
  ExpectError("retry_train --resume /nonexistent/run", "no checkpoint to resume");
  ExpectError("retry_train --resume /tmp --task coin", "--task cannot be combined with --resume");
  // A hidden test hook is named too; the stop hooks pass the check (and meet the checkpoint's).
  ExpectError("retry_train --resume /tmp --inject-nan-every 3", "--inject-nan-every cannot be combined with --resume");
  ExpectError("retry_train --resume /nonexistent/run --stop-after-checkpoints 1", "no checkpoint to resume");
  ExpectError("retry_train --resume /nonexistent/run --request-stop-at 100", "no checkpoint to resume");
  ExpectError("retry_train --task coin --method sac --out /tmp/x --extend-rounds 5", "--extend-rounds needs --resume DIR");
  ExpectError("retry_train --resume /tmp --extend-rounds 0", "--extend-rounds");
}

TEST(CliTest, RetryTrainPolicyEvaluatesAndNothingIsOverwritten) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "critiq_cli_retry_policy";
  fs::remove_all(dir);
  const CmdResult r = Exec(RetryTrain(dir.string()));
  ASSERT_EQ(r.status, 0) << r.output;
  for (const char* f : {"config.json", "metrics.csv", "final.json", "policy.bin"}) {
    EXPECT_TRUE(fs::exists(dir / f)) << f;
  }
  const CmdResult ev = Exec("evaluate --policy " + (dir / "policy.bin").string() + " --episodes 3 --quiet");
  EXPECT_EQ(ev.status, 0) << ev.output;
  EXPECT_NE(ev.output.find("coin"), std::string::npos) << ev.output;
  const std::string before = Slurp(dir / "final.json");
  ExpectError(RetryTrain(dir.string()) + " --seed 4", "--overwrite");
  EXPECT_EQ(Slurp(dir / "final.json"), before);
  EXPECT_EQ(Exec(RetryTrain(dir.string()) + " --seed 4 --overwrite").status, 0);
  fs::remove_all(dir);
}

TEST(CliTest, RetryTrainPendulumSacPolicyEvaluates) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "critiq_cli_retry_pendulum";
  fs::remove_all(dir);
  const CmdResult r = Exec("retry_train --task pendulum --method sac --steps 600 --rounds 2 "
                           "--warmup 100 --lanes 1 --chunk 1 --batch 32 --hidden 16,16 "
                           "--val-episodes 2 --eval-episodes 2 --quiet --out " + dir.string());
  ASSERT_EQ(r.status, 0) << r.output;
  const CmdResult ev = Exec("evaluate --policy " + (dir / "policy.bin").string() + " --episodes 2 --quiet");
  EXPECT_EQ(ev.status, 0) << ev.output;
  EXPECT_NE(ev.output.find("pendulum"), std::string::npos) << ev.output;
  fs::remove_all(dir);
}

// Interrupted after its first checkpoint, then resumed: the same final.json (wall times aside)
// and policy.bin as an uninterrupted run. A truncated checkpoint is refused by name.
TEST(CliTest, RetryTrainResumeIsBitIdenticalAndTruncatedCheckpointRefused) {
  namespace fs = std::filesystem;
  const fs::path full = fs::temp_directory_path() / "critiq_cli_retry_full";
  const fs::path cut = fs::temp_directory_path() / "critiq_cli_retry_cut";
  fs::remove_all(full);
  fs::remove_all(cut);
  ASSERT_EQ(Exec(RetryTrain(full.string())).status, 0);
  const CmdResult stop = Exec(RetryTrain(cut.string()) + " --checkpoint-every-s 0 --stop-after-checkpoints 1");
  ASSERT_EQ(stop.status, 0) << stop.output;
  ASSERT_TRUE(fs::exists(cut / "checkpoint.bin"));
  const std::string ckpt = Slurp(cut / "checkpoint.bin");
  const CmdResult resumed = Exec("retry_train --resume " + cut.string() + " --threads 2 --quiet");
  ASSERT_EQ(resumed.status, 0) << resumed.output;
  auto final_json = [&](const fs::path& d) {
    nlohmann::json j = nlohmann::json::parse(Slurp(d / "final.json"));
    for (const char* k : {"wall_time_s", "train_wall_time_s", "train_steps_per_s"}) j.erase(k);
    return j;
  };
  EXPECT_EQ(final_json(cut), final_json(full));
  EXPECT_EQ(Slurp(cut / "policy.bin"), Slurp(full / "policy.bin"));
  std::ofstream(cut / "checkpoint.bin", std::ios::binary) << ckpt.substr(0, ckpt.size() * 2 / 3);
  ExpectError("retry_train --resume " + cut.string(), "is truncated");
  fs::remove_all(full);
  fs::remove_all(cut);
}

TEST(CliTest, RetryTrainSurvivesNanUpdates) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "critiq_cli_retry_nan";
  fs::remove_all(dir);
  const CmdResult r = Exec(RetryTrain(dir.string()) + " --inject-nan-every 10");
  ASSERT_EQ(r.status, 0) << r.output;
  const nlohmann::json j = nlohmann::json::parse(Slurp(dir / "final.json"));
  EXPECT_GE(j["skipped_updates"].get<int>(), 100);
  EXPECT_TRUE(std::isfinite(j["mean_return"].get<double>()));
  EXPECT_NE(Slurp(dir / "metrics.csv").find("faults/skipped_updates"), std::string::npos);
  ExpectError(RetryTrain(dir.string()) + " --overwrite --inject-nan-every 1", "non-finite");
  fs::remove_all(dir);
}

}  // namespace
