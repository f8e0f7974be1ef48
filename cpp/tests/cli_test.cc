// The binaries at their boundary: bad input gives one clear "error:" line and a non-zero exit,
// --help exits 0, and a previous run's files are never overwritten without --overwrite.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace {

struct CmdResult {
  int status;
  std::string output;  // stdout and stderr
};

CmdResult Exec(const std::string& args) {
  const std::string cmd = std::string(CRITIQ_BUILD_DIR) + "/" + args + " 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  std::string out;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
  const int st = pclose(p);
  return {WIFEXITED(st) ? WEXITSTATUS(st) : -1, out};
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
  for (const char* bin : {"evaluate", "bench_sim", "critiq_train"}) {
    const CmdResult r = Exec(std::string(bin) + " --help");
    EXPECT_EQ(r.status, 0) << bin;
    EXPECT_NE(r.output.find("--"), std::string::npos) << bin;
  }
}

}  // namespace
