// The ReTRy / SAC loop: a pure function of the seed whatever the thread count, a resumed run
// bit-identical to an uninterrupted one, truncated checkpoints refused, the reset bank built
// from successful teacher rollouts, NaN updates counted and survived, and (slow) ReTRy learning
// to search every box of Coin Search.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <functional>
#include <fstream>
#include <limits>
#include <numeric>
#include <sstream>

#include "imitation/imitation.h"
#include "eval/evaluation.h"
#include "io/npy.h"
#include "policy/learned_teacher.h"
#include "policy/student.h"
#include "rl/retry.h"
#include "test_util.h"

namespace critiq {
namespace {

namespace fs = std::filesystem;

RetryConfig CoinConfig(const std::string& method) {
  RetryConfig c;
  ApplyPreset("coin-small", &c);
  c.method = ParseEnum<RetryMethod>(method, "method");
  return c;
}

RunOptions Quiet() {
  RunOptions r;
  r.progress = false;
  return r;
}

// What Validate says of a config it refuses ("" when it takes it).
std::string Refusal(const RetryConfig& bad) {
  try {
    Validate(bad);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

using testutil::FreshDir;
using testutil::ReadAll;
using testutil::FinalWithoutTimes;

// steps and rounds 0 mean the task's recommended budget, a round per 20,000 steps, and gamma 0
// the task's discount; config.json records the resolved values.
TEST(RetryTest, RecommendedBudgetsResolvePerTaskAndMethod) {
  RetryConfig c;
  EXPECT_EQ(c.steps, 0);
  EXPECT_EQ(c.sac.gamma, 0.f);
  EXPECT_EQ(c.bank_sampling, BankSampling::kByLevel);
  c.task = "drawer";
  EXPECT_EQ(Resolve(c).steps, 600000);
  EXPECT_EQ(Resolve(c).rounds, 30);
  EXPECT_EQ(Resolve(c).sac.gamma, 0.99f);
  EXPECT_EQ(Resolve(c).stop_success, 0.95);  // an end once validation holds 0.95 for 3 rounds
  EXPECT_EQ(Resolve(c).stop_rounds, 3);
  RetryConfig drawer_sac = c;
  drawer_sac.method = RetryMethod::kSac;
  EXPECT_EQ(Resolve(drawer_sac).steps, 600000);
  EXPECT_EQ(Resolve(drawer_sac).stop_success, 0.0);  // SAC: no early end
  // ReTRy on nav has its own budget; SAC there the task's RL budget, no early end.
  c.task = "nav";
  EXPECT_EQ(Resolve(c).steps, 2000000);
  EXPECT_EQ(Resolve(c).rounds, 100);
  EXPECT_EQ(Resolve(c).stop_success, 0.95);
  EXPECT_EQ(Resolve(c).sac.gamma, 0.995f);
  EXPECT_EQ(ToJson(Resolve(c))["sac"]["gamma"], 0.995f);
  RetryConfig sac = c;
  sac.method = RetryMethod::kSac;
  EXPECT_EQ(Resolve(sac).steps, 1000000);
  EXPECT_EQ(Resolve(sac).rounds, 50);
  EXPECT_EQ(Resolve(sac).stop_success, 0.0);
  // What a flag or preset sets stays.
  c.sac.gamma = 0.9f;
  EXPECT_EQ(Resolve(c).sac.gamma, 0.9f);
  c.steps = 5000;
  c.stop_success = 0.0;
  EXPECT_EQ(Resolve(c).rounds, 1);
  EXPECT_EQ(Resolve(c).stop_success, 0.0);
  c.rounds = 4;
  EXPECT_EQ(Resolve(c).rounds, 4);
  EXPECT_EQ(ToJson(Resolve(c))["steps"], 5000);
  ApplyPreset("head-start-64", &c);
  EXPECT_EQ(Resolve(c).steps, 300000);
  EXPECT_EQ(Resolve(c).stop_success, 0.0);
}

TEST(RetryTest, ConfigRoundTripsThroughJsonAndValidates) {
  RetryConfig c = CoinConfig("retry");
  c.sac.hidden = {7, 9, 11};
  c.sac.gamma = 0.97f;
  c.reset_share = 0.35;
  EXPECT_EQ(ToJson(RetryConfigFromJson(ToJson(c))), ToJson(c));
  EXPECT_TRUE(ToJson(c)["sac"]["q_max"].is_null());  // no clip
  c.sac.q_max = 10.f;
  EXPECT_EQ(RetryConfigFromJson(ToJson(c)).sac.q_max, 10.f);
  // A version-1 config.json (no version, a thread count, settings added later missing) loads
  // with the values those older runs used.
  nlohmann::json old = ToJson(c);
  old.erase("version");
  old["threads"] = 2;
  old["sac"].erase("q_max");  // runs from before the clip existed
  EXPECT_TRUE(std::isinf(RetryConfigFromJson(old).sac.q_max));
  c.bank_sampling = BankSampling::kByLevel;
  EXPECT_EQ(RetryConfigFromJson(ToJson(c)).bank_sampling, BankSampling::kByLevel);
  for (const char* k : {"bank_sampling", "n_step", "bank_replace", "student_from_initial"}) old.erase(k);
  const RetryConfig migrated = RetryConfigFromJson(old);
  EXPECT_EQ(migrated.bank_sampling, BankSampling::kUniform);
  EXPECT_EQ(migrated.n_step, 1);
  EXPECT_EQ(migrated.bank_replace, BankReplace::kReservoir);
  EXPECT_FALSE(migrated.student_from_initial);
  // The current version refuses a missing, unknown or mistyped setting by name.
  auto refused = [](nlohmann::json j, const std::string& needle) {
    try {
      RetryConfigFromJson(j);
      ADD_FAILURE() << needle;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  nlohmann::json j = ToJson(c);
  j.erase("steps");
  refused(j, "missing setting 'steps'");
  j = ToJson(c);
  j["stpes"] = 5;
  refused(j, "unknown setting 'stpes'");
  j = ToJson(c);
  j["method"] = "ppo";
  refused(j, "unknown method 'ppo'");
  j = ToJson(c);
  j["bank_sampling"] = "greedy";
  refused(j, "unknown bank_sampling 'greedy'");
  j = ToJson(c);
  j["sac"]["gamma"] = "high";
  refused(j, "sac.gamma");
  j = ToJson(c);
  j["version"] = 99;
  refused(j, "version 99");
  auto bad = [](auto edit, const std::string& needle) {
    RetryConfig b = CoinConfig("retry");
    edit(b);
    try {
      Validate(b);
      ADD_FAILURE() << needle;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  bad([](RetryConfig& b) { b.task = "pendulum"; }, "pendulum has no success condition");
  bad([](RetryConfig& b) { b.reset_share = 1.5; }, "reset_share");
  bad([](RetryConfig& b) { b.sac.gamma = 1.5f; }, "gamma");
  bad([](RetryConfig& b) { b.sac.tau = 0.f; }, "tau");
  bad([](RetryConfig& b) { b.steps = -1; }, "steps must be >= 0");
  bad([](RetryConfig& b) { b.rounds = 5000; }, "rounds must be in 1..steps");
  bad([](RetryConfig& b) { b.sac.actor_lr = std::nanf(""); }, "actor_lr must be > 0");
  bad([](RetryConfig& b) { b.options = 9; }, "number of options must be in 2..6");
}

TEST(RetryTest, PureFunctionOfTheSeedWhateverTheThreads) {
  RetryConfig c = CoinConfig("retry");
  const RetryResult a = TrainRetry(c, "", Quiet());
  RunOptions two = Quiet();
  two.threads = 2;
  const RetryResult b = TrainRetry(c, "", two);
  EXPECT_EQ(a.student.net.GetParams(), b.student.net.GetParams());
  ASSERT_EQ(a.rows.size(), 3u);
  ASSERT_EQ(b.rows.size(), 3u);
  for (size_t i = 0; i < a.rows.size(); ++i) {
    EXPECT_EQ(a.rows[i].loss_critic, b.rows[i].loss_critic);
    EXPECT_EQ(a.rows[i].bank_size, b.rows[i].bank_size);
    EXPECT_EQ(a.rows[i].val_success, b.rows[i].val_success);
  }
  EXPECT_EQ(a.test.success_rate, b.test.success_rate);
  EXPECT_EQ(a.env_steps, 3000);
  EXPECT_EQ(a.updates, 2500);
  // A different seed is a different run, and so is sampling the banks by level.
  c.bank_sampling = BankSampling::kByLevel;
  EXPECT_NE(TrainRetry(c, "", Quiet()).student.net.GetParams(), a.student.net.GetParams());
  c.bank_sampling = BankSampling::kUniform;
  c.seed = 2;
  EXPECT_NE(TrainRetry(c, "", Quiet()).student.net.GetParams(), a.student.net.GetParams());
}

TEST(RetryTest, BankGrowsFromSuccessfulTeacherRollouts) {
  const RetryResult r = TrainRetry(CoinConfig("retry"), "", Quiet());
  ASSERT_EQ(r.rows.size(), 3u);
  EXPECT_GT(r.rows[0].bank_size, 100);  // 20 teacher episodes of ~10 states each
  EXPECT_GT(r.rows[0].teacher_success, 0.5);  // the teacher recovers from student states
  EXPECT_GE(r.rows[1].bank_size, r.rows[0].bank_size);
  EXPECT_LE(r.rows.back().bank_size, 300);
  EXPECT_EQ(r.rows.back().student_states, 200);
  EXPECT_GT(r.rows[1].train_bank_starts, 0.5);  // 80% of episodes start from the bank
  EXPECT_GT(r.teacher_env_steps, 0);
  const RetryResult s = TrainRetry(CoinConfig("sac"), "", Quiet());
  EXPECT_EQ(s.rows.back().bank_size, 0);
  EXPECT_EQ(s.rows.back().train_bank_starts, 0.0);
  EXPECT_EQ(s.teacher_env_steps, 0);
}

TEST(RetryTest, ResumedRunIsBitIdenticalToAnUninterruptedOne) {
  // Method "nstep" is ReTRy with 3-step returns, whose open ring entries cross the checkpoint;
  // "by_level" samples the banks by level, whose counts a resumed run rebuilds.
  // "context": asymmetric critics, whose contexts come back from the checkpoint's buffer.
  // "bursts": random bursts, which a checkpoint may cut in the middle (7 steps, 3 lanes).
  // "teacher": a learned teacher's SAC (the teacher's view, random starts, hindsight episodes
  // that a checkpoint cuts in the middle).
  // "gru" and "sac-gru": a recurrent actor (its window store, the lanes' states and histories,
  // the banks' histories).
  for (const std::string method :
       {"retry", "sac", "nstep", "by_level", "context", "bursts", "teacher", "gru", "sac-gru"}) {
    const fs::path full = FreshDir("critiq_retry_full_" + method);
    const fs::path cut = FreshDir("critiq_retry_cut_" + method);
    RetryConfig c = CoinConfig(method == "sac" || method == "teacher" || method == "sac-gru" ? "sac" : "retry");
    if (method == "gru" || method == "sac-gru") c.memory = Memory::kGru, c.gru_hidden = 16, c.n_step = 3;
    if (method == "teacher") c.view = View::kTeacher, c.start_burst_steps = 5, c.hindsight = true, c.switch_share = 0.3;
    if (method == "nstep") c.n_step = 3;
    if (method == "by_level") c.bank_sampling = BankSampling::kByLevel;
    if (method == "context") c.critic_context = true;
    if (method == "bursts") c.burst_prob = 0.2, c.burst_steps = 7;
    TrainRetry(c, full.string(), Quiet());
    RunOptions stop = Quiet();
    stop.checkpoint_every_s = 0;
    stop.stop_after_checkpoints = 1;
    EXPECT_TRUE(TrainRetry(c, cut.string(), stop).stopped);
    EXPECT_TRUE(fs::exists(cut / "checkpoint.bin"));
    EXPECT_FALSE(fs::exists(cut / "final.json"));
    // A kill in the middle of the next checkpoint leaves a partial temporary file behind.
    std::ofstream(cut / "checkpoint.bin.tmp.4242") << "partial";
    RunOptions resume = Quiet();
    resume.resume = true;
    resume.threads = 2;  // execution only
    RetryConfig ignored;  // the checkpoint's config is used
    const RetryResult r = TrainRetry(ignored, cut.string(), resume);
    EXPECT_FALSE(r.stopped);
    EXPECT_EQ(r.config.task, "coin");
    EXPECT_EQ(FinalWithoutTimes(cut), FinalWithoutTimes(full)) << method;
    EXPECT_EQ(ReadAll(cut / "policy.bin"), ReadAll(full / "policy.bin")) << method;
    EXPECT_FALSE(fs::exists(cut / "checkpoint.bin.tmp.4242"));
    EXPECT_FALSE(fs::exists(cut / "checkpoint.bin"));  // removed once the run completed
    // metrics.csv has every round once.
    const std::string csv = ReadAll(cut / "metrics.csv");
    EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 4) << csv;
    fs::remove_all(full);
    fs::remove_all(cut);
  }
}

// ---- The head start (critiq+retry): the actor from a CritiQ student, critics first, a BC term.

// A coin CritiQ student (64 x 64) and its dataset, trained once per test (ctest runs each test in
// a process of its own, side by side: the folder is the test's).
const fs::path& CoinStudent() {
  static const fs::path dir = [] {
    const fs::path d =
        FreshDir(std::string("critiq_head_start_student_") + testing::UnitTest::GetInstance()->current_test_info()->name());
    ImitationConfig c;
    ApplyPreset("coin-small", &c);
    c.iterations = 2;
    TrainImitation(c, d.string(), Quiet());
    return d;
  }();
  return dir;
}

RetryConfig HeadStartConfig() {
  RetryConfig c = CoinConfig("retry");
  c.sac.hidden = {64, 64};  // the student's
  c.sac.critic_hidden = {16, 16};
  c.init_policy = (CoinStudent() / "policy.bin").string();
  c.bc_dataset = (CoinStudent() / "dataset").string();
  c.bc_weight = 1.f;
  c.bc_decay_updates = 1000;
  c.critic_warmup = 300;
  c.sac.init_alpha = 0.01f;
  return c;
}

// Until its first actor update the actor acts as the student (the same action on any
// observation, up to rounding), with the log std asked for; the critics have their own sizes.
TEST(RetryTest, HeadStartActorActsAsTheStudentUntilItMoves) {
  RetryConfig c = HeadStartConfig();
  c.critic_warmup = 1000000;  // the actor never moves
  c.init_log_std = -1.5f;
  const RetryResult r = TrainRetry(c, "", Quiet());
  EXPECT_GT(r.updates, 0);
  const StudentNet student = LoadStudent(c.init_policy);
  ASSERT_EQ(r.student.head, PolicyHead::kTanhGaussian);
  EXPECT_EQ(r.student.norm.mean, student.norm.mean);
  EXPECT_EQ(r.student.norm.inv_std, student.norm.inv_std);
  StudentNetPolicy ours(r.student), theirs(student);
  Rng rng(3);
  StudentObs obs;
  obs.x.resize(student.net.input_dim());
  std::vector<float> a(ours.action_dim()), b(theirs.action_dim());
  ASSERT_EQ(a.size(), b.size());
  for (int k = 0; k < 200; ++k) {
    for (int i = 0; i < obs.x.size(); ++i) obs.x[i] = static_cast<float>(rng.Uniform(-2, 2));
    ours.ActStudent(obs, rng, a.data());
    theirs.ActStudent(obs, rng, b.data());
    for (size_t i = 0; i < a.size(); ++i) EXPECT_NEAR(a[i], b[i], 1e-5f);
  }
  const DenseLayer& out = r.student.net.layer(r.student.net.num_layers() - 1);
  const int act = ours.action_dim();
  EXPECT_TRUE((out.b.tail(act).array() == -1.5f).all());
  EXPECT_TRUE((out.w.bottomRows(act).array() == 0.f).all());
}

// --init-bc-steps: an actor of another size than the student learns CritiQ's data before RL
// (the normaliser fitted on it), and holds its log std where asked.
TEST(RetryTest, HeadStartFitsAnActorOfAnySizeToTheDataset) {
  RetryConfig c = CoinConfig("retry");
  c.sac.hidden = {32, 32};
  c.bc_dataset = (CoinStudent() / "dataset").string();
  c.init_bc_steps = 1500;
  c.init_log_std = -1.5f;
  c.critic_warmup = 1000000;  // the actor never moves after the fit
  const RetryResult r = TrainRetry(c, "", Quiet());
  const NpyMatrix obs = ReadNpyMatrix(c.bc_dataset + "/student_obs.npy");
  const NpyMatrix act = ReadNpyMatrix(c.bc_dataset + "/teacher_action.npy");
  StudentNetPolicy policy(r.student);
  StudentObs o;
  o.x.resize(obs.cols);
  std::vector<float> a(act.cols);
  Rng rng(1);
  double fit = 0.0, zero = 0.0;
  for (int64_t i = 0; i < obs.rows; ++i) {
    for (int64_t j = 0; j < obs.cols; ++j) o.x[j] = obs.data[i * obs.cols + j];
    policy.ActStudent(o, rng, a.data());
    for (int64_t j = 0; j < act.cols; ++j) {
      const double t = act.data[i * act.cols + j];
      fit += (a[j] - t) * (a[j] - t);
      zero += t * t;
    }
  }
  EXPECT_LT(fit, 0.3 * zero) << "MSE " << fit / (obs.rows * act.cols) << ", of zero actions " << zero / (obs.rows * act.cols);
  const DenseLayer& out = r.student.net.layer(r.student.net.num_layers() - 1);
  EXPECT_TRUE((out.b.tail(act.cols).array() == -1.5f).all());
  EXPECT_NE(r.student.norm.inv_std, Normalizer::Identity(static_cast<int>(obs.cols)).inv_std);  // fitted on the data
}

// --bc-label-weights: the fit (and the BC term) draw the pairs by dataset/label_weight.npy. On a
// dataset whose labels say A everywhere but at one pair, which says B and carries all the
// weight, the weighted fit acts B there and the uniform one A; a dataset without the weights
// is refused by name.
TEST(RetryTest, HeadStartDrawsTheDatasetsPairsByTheirLabelWeights) {
  const fs::path dir = FreshDir("critiq_bc_label_weights");
  const NpyMatrix obs = ReadNpyMatrix((CoinStudent() / "dataset" / "student_obs.npy").string());
  const NpyMatrix act = ReadNpyMatrix((CoinStudent() / "dataset" / "teacher_action.npy").string());
  const int64_t n = obs.rows, k = n / 2;
  std::vector<float> labels(act.data.size(), 0.5f), weight(n, 0.f);
  for (int64_t j = 0; j < act.cols; ++j) labels[k * act.cols + j] = -0.5f;
  weight[k] = 1.f;
  WriteNpy((dir / "student_obs.npy").string(), obs.data.data(), {n, obs.cols});
  WriteNpy((dir / "teacher_action.npy").string(), labels.data(), {n, act.cols});
  RetryConfig c = CoinConfig("retry");
  c.sac.hidden = {32, 32};
  c.bc_dataset = dir.string();
  c.init_bc_steps = 500;
  c.critic_warmup = 1000000;  // the actor never moves after the fit
  c.steps = 600;
  c.rounds = 1;
  c.bc_label_weights = true;
  try {
    TrainRetry(c, "", Quiet());
    ADD_FAILURE() << "a dataset without label_weight.npy was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("no label_weight.npy"), std::string::npos) << e.what();
  }
  WriteNpy((dir / "label_weight.npy").string(), weight.data(), {n});
  auto action_at_k = [&](bool weighted) {
    c.bc_label_weights = weighted;
    const RetryResult r = TrainRetry(c, "", Quiet());
    StudentNetPolicy policy(r.student);
    StudentObs o;
    o.x = Eigen::Map<const Eigen::VectorXf>(obs.data.data() + k * obs.cols, obs.cols);
    std::vector<float> a(act.cols);
    Rng rng(1);
    policy.ActStudent(o, rng, a.data());
    return a;
  };
  for (float x : action_at_k(true)) EXPECT_LT(x, -0.3f);
  for (float x : action_at_k(false)) EXPECT_GT(x, 0.3f);
  fs::remove_all(dir);
  // A version-5 config.json (before the choice) reads as uniform draws.
  nlohmann::json j = ToJson(c);
  j["version"] = 5;
  j.erase("bc_label_weights");
  EXPECT_FALSE(RetryConfigFromJson(j).bc_label_weights);
  ApplyPreset("head-start-64", &c);
  EXPECT_TRUE(c.bc_label_weights);
}

// The run is refused with an error that contains `needle`.
void ExpectRefused(const RetryConfig& c, const std::string& needle) {
  try {
    TrainRetry(c, "", Quiet());
    ADD_FAILURE() << "accepted; wanted " << needle;
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

TEST(RetryTest, HeadStartRefusesAPolicyOrDatasetThatDoesNotFit) {
  RetryConfig c = HeadStartConfig();
  c.sac.hidden = {32, 32};
  ExpectRefused(c, "run with --hidden 64,64");
  c = HeadStartConfig();
  c.options = 4;
  ExpectRefused(c, "trained with 3 options, this run has 4");
  c = HeadStartConfig();
  c.init_policy = "/nonexistent/policy.bin";
  ExpectRefused(c, "/nonexistent/policy.bin");
  c = HeadStartConfig();
  c.bc_dataset = "/nonexistent";
  ExpectRefused(c, "/nonexistent/student_obs.npy");
  const fs::path bad = FreshDir("critiq_head_start_bad_dataset");
  const float x[6] = {0, 1, 2, 3, 4, 5};
  WriteNpy(bad / "student_obs.npy", x, {2, 3});
  WriteNpy(bad / "teacher_action.npy", x, {2, 3});
  c.bc_dataset = bad.string();
  ExpectRefused(c, "observations and 2x3 actions");
  c = HeadStartConfig();
  c.bc_dataset = "";
  EXPECT_THROW(Validate(c), std::invalid_argument);  // bc_weight without a dataset
  c.bc_weight = 0.f;
  c.init_bc_steps = 10;
  EXPECT_THROW(Validate(c), std::invalid_argument);  // the fit without a dataset
  fs::remove_all(bad);
}

// The dataset fit, critic warm-up, the BC schedule and its batches continue across a checkpoint
// bit for bit.
TEST(RetryTest, HeadStartResumesBitForBit) {
  const fs::path full = FreshDir("critiq_head_start_full");
  const fs::path cut = FreshDir("critiq_head_start_cut");
  RetryConfig c = HeadStartConfig();
  c.init_bc_steps = 200;  // not repeated on resume
  TrainRetry(c, full.string(), Quiet());
  RunOptions stop = Quiet();
  stop.checkpoint_every_s = 0;
  stop.stop_after_checkpoints = 1;
  EXPECT_TRUE(TrainRetry(c, cut.string(), stop).stopped);
  RunOptions resume = Quiet();
  resume.resume = true;
  TrainRetry(RetryConfig(), cut.string(), resume);
  EXPECT_EQ(FinalWithoutTimes(cut), FinalWithoutTimes(full));
  EXPECT_EQ(ReadAll(cut / "policy.bin"), ReadAll(full / "policy.bin"));
  fs::remove_all(full);
  fs::remove_all(cut);
}

// --stop-success ends a run once validation has held the target for --stop-rounds rounds; the
// rounds before are the full run's.
TEST(RetryTest, StopSuccessEndsTheRunWhenValidationHoldsTheTarget) {
  RetryConfig c = HeadStartConfig();  // validation succeeds after a few rounds
  c.steps = 9000;
  c.rounds = 9;
  const RetryResult full = TrainRetry(c, "", Quiet());
  // The target: the lower success of the first two rounds in a row that both had some, so that
  // the run with it ends at the second of them.
  double target = 0.0;
  int end = 0;
  for (size_t i = 1; i < full.rows.size() && end == 0; ++i) {
    const double low = std::min(full.rows[i - 1].val_success, full.rows[i].val_success);
    if (low > 0.0) {
      target = low;
      end = full.rows[i].round;
    }
  }
  if (end == 0) {
    // No two rounds in a row with successes on this build (another compiler rounds otherwise):
    // then a target the run never holds changes nothing; TargetHeld's own test covers the rule.
    c.stop_success = 1e-9;
    c.stop_rounds = 2;
    const RetryResult same = TrainRetry(c, "", Quiet());
    ASSERT_EQ(same.rows.size(), full.rows.size());
    EXPECT_EQ(same.rows.back().updates, full.rows.back().updates);
    EXPECT_EQ(same.test.success_rate, full.test.success_rate);
    return;
  }
  ASSERT_LT(end, c.rounds);
  c.stop_success = target;
  c.stop_rounds = 2;
  const RetryResult early = TrainRetry(c, "", Quiet());
  ASSERT_EQ(static_cast<int>(early.rows.size()), end);
  for (int i = 0; i + 1 < end; ++i) {
    EXPECT_EQ(early.rows[i].val_success, full.rows[i].val_success);
    EXPECT_EQ(early.rows[i].updates, full.rows[i].updates);
    EXPECT_EQ(early.rows[i].bank_size, full.rows[i].bank_size);
  }
  EXPECT_EQ(early.rows.back().teacher_rollouts, 0);  // the last round skips the teacher phase
  EXPECT_EQ(early.env_steps, static_cast<int64_t>(end) * 1000);
}

// Among the rounds at the best validation success the test takes the one with the highest
// validation return, or with --best-ties latest the last of them; training is the same either way.
// A version-4 config.json (before the choice) reads as by return.
TEST(RetryTest, BestTiesPickAmongTheRoundsAtTheBestValidation) {
  RetryConfig c = HeadStartConfig();  // validation succeeds after a few rounds (6 episodes: ties)
  c.steps = 6000;
  c.rounds = 6;
  const RetryResult by_return = TrainRetry(c, "", Quiet());
  c.best_ties = BestTies::kLatest;
  const RetryResult latest = TrainRetry(c, "", Quiet());
  ASSERT_EQ(by_return.rows.size(), latest.rows.size());
  double best = -1.0;
  for (size_t i = 0; i < latest.rows.size(); ++i) {
    EXPECT_EQ(latest.rows[i].val_success, by_return.rows[i].val_success);
    EXPECT_EQ(latest.rows[i].val_return, by_return.rows[i].val_return);
    best = std::max(best, latest.rows[i].val_success);
  }
  int last_at_best = 0, highest_return = 0;
  double top_return = -std::numeric_limits<double>::infinity();
  for (const RetryRow& r : latest.rows) {
    if (r.val_success != best) continue;
    last_at_best = r.round;
    if (r.val_return > top_return) top_return = r.val_return, highest_return = r.round;
  }
  EXPECT_EQ(latest.best_round, last_at_best);
  EXPECT_EQ(by_return.best_round, highest_return);
  nlohmann::json j = ToJson(c);
  j["version"] = 4;
  j.erase("best_ties");
  j.erase("bc_label_weights");
  EXPECT_EQ(RetryConfigFromJson(j).best_ties, BestTies::kReturn);
}

// Random bursts take uniform actions in the student's episodes: the run changes, and a config
// from before them (version 6) reads as a run without any.
TEST(RetryTest, RandomBurstsChangeTheRunAndVersion6ReadsWithout) {
  RetryConfig c = CoinConfig("retry");
  const RetryResult plain = TrainRetry(c, "", Quiet());
  c.burst_prob = 0.05;
  const RetryResult bursts = TrainRetry(c, "", Quiet());
  ASSERT_EQ(plain.rows.size(), bursts.rows.size());
  EXPECT_NE(plain.rows.back().train_return, bursts.rows.back().train_return);
  nlohmann::json j = ToJson(c);
  j["version"] = 6;
  j.erase("burst_prob");
  j.erase("burst_steps");
  const RetryConfig old = RetryConfigFromJson(j);
  EXPECT_EQ(old.burst_prob, 0.0);
  EXPECT_EQ(ToJson(old), ToJson(CoinConfig("retry")));
}

// A learned teacher's settings: they change the run, SAC alone trains on the teacher's view,
// hindsight needs it, and a version-8 config reads as a student's run from the scripted teacher.
TEST(RetryTest, TeacherViewSettingsAreCheckedAndVersion8ReadsWithout) {
  RetryConfig c = CoinConfig("sac");
  const RetryResult student = TrainRetry(c, "", Quiet());
  c.view = View::kTeacher;
  const RetryResult teacher = TrainRetry(c, "", Quiet());
  EXPECT_EQ(teacher.student.view, View::kTeacher);
  EXPECT_EQ(student.student.view, View::kStudent);
  c.hindsight = true;
  const RetryResult hindsight = TrainRetry(c, "", Quiet());
  c.start_burst_steps = 10;
  const RetryResult bursts = TrainRetry(c, "", Quiet());
  c.switch_share = 0.5;
  const RetryResult switched = TrainRetry(c, "", Quiet());
  EXPECT_NE(student.rows.back().loss_critic, teacher.rows.back().loss_critic);
  EXPECT_NE(teacher.rows.back().loss_critic, hindsight.rows.back().loss_critic);
  EXPECT_NE(hindsight.rows.back().loss_critic, bursts.rows.back().loss_critic);
  EXPECT_NE(bursts.rows.back().loss_critic, switched.rows.back().loss_critic);
  RetryConfig retry_teacher = CoinConfig("retry");
  retry_teacher.view = View::kTeacher;
  EXPECT_NE(Refusal(retry_teacher).find("view teacher trains a teacher, by method sac"), std::string::npos);
  RetryConfig hindsight_student = CoinConfig("sac");
  hindsight_student.hindsight = true;
  EXPECT_NE(Refusal(hindsight_student).find("view teacher only"), std::string::npos);
  RetryConfig switch_student = CoinConfig("sac");
  switch_student.switch_share = 0.5;
  EXPECT_NE(Refusal(switch_student).find("switch_share starts a teacher's episodes: view teacher only"),
            std::string::npos);
  RetryConfig sac_with_teacher = CoinConfig("sac");
  sac_with_teacher.teacher = "teacher.bin";
  EXPECT_NE(Refusal(sac_with_teacher).find("teacher needs method retry"), std::string::npos);
  nlohmann::json j = ToJson(CoinConfig("retry"));
  j["version"] = 8;
  for (const char* k : {"view", "teacher", "start_burst_steps", "hindsight", "switch_share"}) j.erase(k);
  EXPECT_EQ(ToJson(RetryConfigFromJson(j)), ToJson(CoinConfig("retry")));
}

// Shaping: teacher view only, on a task with a potential, it changes the run; a version-9
// config reads without.
TEST(RetryTest, ShapingIsATeachersOnTasksWithAPotentialAndVersion9ReadsWithout) {
  RetryConfig student = CoinConfig("sac");
  student.shaping = 10;
  EXPECT_NE(Refusal(student).find("shaping rewards nearing the hidden goal: view teacher only"), std::string::npos);
  RetryConfig coin = CoinConfig("sac");
  coin.view = View::kTeacher;
  coin.shaping = 10;
  EXPECT_NE(Refusal(coin).find("shaping: coin has no potential (push and nav have)"), std::string::npos);
  RetryConfig push;
  push.task = "push";
  push.method = RetryMethod::kSac;
  push.view = View::kTeacher;
  push.shaping = 100;
  EXPECT_EQ(Refusal(push), "");
  nlohmann::json j = ToJson(CoinConfig("retry"));
  j["version"] = 9;
  j.erase("shaping");
  EXPECT_EQ(ToJson(RetryConfigFromJson(j)), ToJson(CoinConfig("retry")));
}

// --bank-dataset: critiq_train's saved states (--save-states) join the initial bank after the
// teacher episodes and change the run; a dataset without states (before the run folder gets a
// file) or of another option count, and SAC, are refused by name; a version-7 config reads
// without.
TEST(RetryTest, BankDatasetSeedsTheInitialBankAndVersion7ReadsWithout) {
  const fs::path student = FreshDir("critiq_bank_dataset_student");
  ImitationConfig ic;
  ApplyPreset("coin-small", &ic);
  ic.iterations = 1;
  ic.save_states = true;
  TrainImitation(ic, student.string(), Quiet());
  const std::string dataset = (student / "dataset").string();
  const int64_t n = ReadNpy<double>(dataset + "/state_sim.npy").rows;
  ASSERT_GT(n, 50);
  RetryConfig c = CoinConfig("retry");
  c.bank_size = 100000;  // every state held
  c.teacher_rollouts = 0;  // the bank is the initial one throughout
  const RetryResult plain = TrainRetry(c, "", Quiet());
  c.bank_dataset = dataset;
  const RetryResult seeded = TrainRetry(c, "", Quiet());
  ASSERT_EQ(seeded.rows.size(), plain.rows.size());
  EXPECT_GT(plain.rows[0].bank_size, 100);
  EXPECT_EQ(seeded.rows[0].bank_size, plain.rows[0].bank_size + n);
  EXPECT_EQ(seeded.rows.back().bank_size, seeded.rows[0].bank_size);
  EXPECT_NE(seeded.student.net.GetParams(), plain.student.net.GetParams());

  RetryConfig r = c;
  r.bank_dataset = (student / "nowhere").string();
  ExpectRefused(r, "no state_sim.npy (critiq_train writes the states with --save-states)");
  const fs::path out = FreshDir("critiq_bank_dataset_refused");
  EXPECT_THROW(TrainRetry(r, out.string(), Quiet()), std::invalid_argument);
  EXPECT_FALSE(fs::exists(out / "config.json"));  // refused before the folder gets anything
  fs::remove_all(out);
  r = c;
  r.options = 4;
  ExpectRefused(r, "this task's states have");
  r = c;
  r.method = RetryMethod::kSac;
  ExpectRefused(r, "bank_dataset needs method retry");

  nlohmann::json j = ToJson(CoinConfig("retry"));
  j["version"] = 7;
  j.erase("bank_dataset");
  EXPECT_EQ(ToJson(RetryConfigFromJson(j)), ToJson(CoinConfig("retry")));
  fs::remove_all(student);
}

// A version-2 config.json (before the head start) reads as a run without one.
TEST(RetryTest, Version2ConfigReadsWithoutAHeadStart) {
  const RetryConfig c = CoinConfig("retry");
  nlohmann::json j = ToJson(c);
  j["version"] = 2;
  for (const char* k : {"init_policy", "init_log_std", "init_bc_steps", "init_bc_lr", "critic_warmup", "bc_dataset", "bc_weight",
                        "bc_decay_updates", "stop_success", "stop_rounds", "critic_context", "bc_pre_tanh",
                        "best_ties", "bc_label_weights"}) {
    ASSERT_TRUE(j.contains(k)) << k;
    j.erase(k);
  }
  j["sac"].erase("critic_hidden");
  // Resolved: version 2 ran without a stop rule, what the default (-1, the task's) gives on coin.
  EXPECT_EQ(ToJson(Resolve(RetryConfigFromJson(j))), ToJson(Resolve(c)));
}

// A version-3 config.json (before asymmetric critics) reads as a run whose critics see no
// context and whose BC term compares actions; the critics' option changes the run.
TEST(RetryTest, Version3ConfigReadsWithSymmetricCritics) {
  RetryConfig c = CoinConfig("retry");
  nlohmann::json j = ToJson(c);
  j["version"] = 3;
  for (const char* k : {"critic_context", "bc_pre_tanh", "best_ties", "bc_label_weights"}) {
    ASSERT_TRUE(j.contains(k)) << k;
    j.erase(k);
  }
  EXPECT_EQ(ToJson(RetryConfigFromJson(j)), ToJson(c));  // the defaults: what version 3 ran
  c.steps = 2000;
  c.rounds = 1;
  const RetryResult plain = TrainRetry(c, "", Quiet());
  c.critic_context = true;
  const RetryResult asym = TrainRetry(c, "", Quiet());
  EXPECT_NE(plain.student.net.GetParams(), asym.student.net.GetParams());
  EXPECT_EQ(plain.env_steps, asym.env_steps);
}

// A run stopped at its first checkpoint and extended to 5 rounds gives the numbers of a run
// started with 5 rounds (of the same size); extending to no more rounds than done is refused.
TEST(RetryTest, ExtendedRunMatchesOneStartedWithTheLargerBudget) {
  const fs::path longer = FreshDir("critiq_retry_longer");
  const fs::path cut = FreshDir("critiq_retry_extend");
  RetryConfig c = CoinConfig("retry");
  RetryConfig c5 = c;
  c5.rounds = 5;
  c5.steps = c.steps / c.rounds * 5;
  TrainRetry(c5, longer.string(), Quiet());
  RunOptions stop = Quiet();
  stop.checkpoint_every_s = 0;
  stop.stop_after_checkpoints = 1;
  ASSERT_TRUE(TrainRetry(c, cut.string(), stop).stopped);
  RunOptions extend = Quiet();
  extend.resume = true;
  extend.extend_rounds = 1;  // the checkpoint has done round 1 already
  EXPECT_THROW(TrainRetry(c, cut.string(), extend), std::invalid_argument);
  extend.extend_rounds = 5;
  const RetryResult r = TrainRetry(c, cut.string(), extend);
  EXPECT_EQ(r.config.rounds, 5);
  EXPECT_EQ(r.env_steps, c5.steps);
  EXPECT_EQ(FinalWithoutTimes(cut), FinalWithoutTimes(longer));
  EXPECT_EQ(ReadAll(cut / "policy.bin"), ReadAll(longer / "policy.bin"));
  EXPECT_EQ(nlohmann::json::parse(ReadAll(cut / "config.json")),
            nlohmann::json::parse(ReadAll(longer / "config.json")));
  // Steps that are not whole rounds cannot be extended.
  const fs::path odd = FreshDir("critiq_retry_odd");
  RetryConfig c_odd = c;
  c_odd.steps = 3001;
  ASSERT_TRUE(TrainRetry(c_odd, odd.string(), stop).stopped);
  EXPECT_THROW(TrainRetry(c_odd, odd.string(), extend), std::invalid_argument);
  fs::remove_all(longer);
  fs::remove_all(cut);
  fs::remove_all(odd);
}

TEST(RetryTest, TruncatedOrCorruptCheckpointIsRefused) {
  const fs::path dir = FreshDir("critiq_retry_trunc");
  RunOptions stop = Quiet();
  stop.checkpoint_every_s = 0;
  stop.stop_after_checkpoints = 1;
  ASSERT_TRUE(TrainRetry(CoinConfig("retry"), dir.string(), stop).stopped);
  const std::string bytes = ReadAll(dir / "checkpoint.bin");
  RunOptions resume = Quiet();
  resume.resume = true;
  auto expect_refused = [&](const std::string& content, const std::string& needle) {
    std::ofstream(dir / "checkpoint.bin", std::ios::binary | std::ios::trunc) << content;
    try {
      TrainRetry(RetryConfig(), dir.string(), resume);
      ADD_FAILURE() << needle;
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
      EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos);
    }
  };
  expect_refused(bytes.substr(0, bytes.size() - 1000), "is truncated");
  expect_refused(bytes.substr(0, 12), "is truncated");
  std::string flipped = bytes;
  flipped[bytes.size() / 2] ^= 0x5A;
  expect_refused(flipped, "checksum mismatch");
  expect_refused("not a checkpoint at all", "bad magic");
  fs::remove(dir / "checkpoint.bin");
  expect_refused("", "");  // no file: "no checkpoint to resume"
  fs::remove_all(dir);
}

TEST(RetryTest, NanUpdatesAreSkippedCountedAndSurvived) {
  RunOptions run = Quiet();
  run.inject_nan_every = 7;
  const RetryResult r = TrainRetry(CoinConfig("retry"), "", run);
  const int64_t skipped = r.rows.back().skipped_updates;
  EXPECT_NEAR(skipped, 2500 / 7, 2);
  EXPECT_EQ(r.updates + skipped, 2500);
  const std::vector<float> p = r.student.net.GetParams();
  for (float v : p) ASSERT_TRUE(std::isfinite(v));
  EXPECT_TRUE(std::isfinite(r.test.mean_return));
  run.inject_nan_every = 1;  // every update: the run stops with a clear message
  try {
    TrainRetry(CoinConfig("retry"), "", run);
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("non-finite"), std::string::npos) << e.what();
  }
}

TEST(RetryTest, RunFolderHasTheEvaluateFieldsAndALoadablePolicy) {
  const fs::path dir = FreshDir("critiq_retry_folder");
  const RetryResult r = TrainRetry(CoinConfig("retry"), dir.string(), Quiet());
  for (const char* f : {"config.json", "metrics.csv", "final.json", "policy.bin"}) {
    EXPECT_TRUE(fs::exists(dir / f)) << f;
  }
  const nlohmann::json j = nlohmann::json::parse(ReadAll(dir / "final.json"));
  for (const char* k : {"success_rate", "mean_return", "explored_histogram", "exploration_level",
                        "episodes", "train_env_steps", "teacher_env_steps", "best_round"}) {
    EXPECT_TRUE(j.contains(k)) << k;
  }
  EXPECT_EQ(j["episodes"], 10);
  const StudentNet s = LoadStudent((dir / "policy.bin").string());
  EXPECT_EQ(s.head, PolicyHead::kTanhGaussian);
  EXPECT_EQ(s.net.GetParams(), r.student.net.GetParams());
  EXPECT_EQ(RetryConfigFromJson(nlohmann::json::parse(ReadAll(dir / "config.json"))).task, "coin");
  const std::string csv = ReadAll(dir / "metrics.csv");
  for (const char* col : {"loss/critic", "loss/actor", "sac/alpha", "bank/size", "eval/val_success",
                          "eval/val_exploration_level", "faults/skipped_updates"}) {
    EXPECT_NE(csv.find(col), std::string::npos) << col;
  }
  fs::remove_all(dir);
}

// Memory gru: the run's policy.bin is a GRU student of the features alone (no flags), whose
// success on the test episodes is final.json's; the settings it cannot take are refused, and a
// version-11 config reads as flags.
TEST(RetryTest, GruActorSavesAStudentWithoutFlags) {
  const fs::path dir = FreshDir("critiq_retry_gru");
  RetryConfig c = CoinConfig("retry");
  c.memory = Memory::kGru;
  c.gru_hidden = 16;
  const RetryResult r = TrainRetry(c, dir.string(), Quiet());
  const StudentNet s = LoadStudent((dir / "policy.bin").string());
  EXPECT_EQ(s.memory, Memory::kGru);
  EXPECT_EQ(s.head, PolicyHead::kTanhGaussian);
  EXPECT_EQ(s.gru.hidden_dim(), 16);
  EnvOptions eo;
  eo.student_flags = false;
  std::unique_ptr<Env> env = MakeEnv("coin", eo);
  EXPECT_EQ(s.gru.input_dim(), env->student_obs_dim());
  EXPECT_EQ(s.GetParams(), r.student.GetParams());
  const std::unique_ptr<Policy> policy = MakeNetPolicy(s);
  EvalOptions test;
  test.episodes = c.eval_episodes;
  test.seed = c.eval_seed;
  const EvalResult e = Evaluate(*env, *policy, test);
  EXPECT_EQ(e.success_rate, r.test.success_rate);
  EXPECT_EQ(e.mean_return, r.test.mean_return);
  fs::remove_all(dir);

  for (const auto& [set, needle] : std::vector<std::pair<std::function<void(RetryConfig*)>, std::string>>{
           {[](RetryConfig* x) { x->memory = Memory::kNone; }, "memory none"},
           {[](RetryConfig* x) { x->init_policy = "p.bin"; }, "memory gru: not with init_policy"},
           {[](RetryConfig* x) { x->bank_dataset = "states"; }, "memory gru: not with bank_dataset"}}) {
    RetryConfig bad = c;
    set(&bad);
    EXPECT_NE(Refusal(bad).find(needle), std::string::npos) << Refusal(bad);
  }
  nlohmann::json j = ToJson(CoinConfig("retry"));
  j["version"] = 11;
  for (const char* k : {"memory", "gru_hidden", "bptt", "burn_in", "seq_batch", "seq_buffer"}) j.erase(k);
  EXPECT_EQ(ToJson(RetryConfigFromJson(j)), ToJson(CoinConfig("retry")));
}

// --save-rounds writes each round's actor as validated, the best one as policy.bin, and changes
// nothing else; imitation runs refuse it.
TEST(RetryTest, SaveRoundsWritesEveryRoundsActorAndChangesNothingElse) {
  const fs::path plain = FreshDir("critiq_retry_rounds_plain"), saved = FreshDir("critiq_retry_rounds_saved");
  const RetryConfig c = CoinConfig("retry");
  TrainRetry(c, plain.string(), Quiet());
  RunOptions run = Quiet();
  run.save_rounds = true;
  const RetryResult r = TrainRetry(c, saved.string(), run);
  EXPECT_FALSE(fs::exists(plain / "rounds"));
  for (int k = 1; k <= c.rounds; ++k) {
    const fs::path f = saved / "rounds" / ("round_00" + std::to_string(k) + ".bin");
    ASSERT_TRUE(fs::exists(f)) << f;
    EXPECT_EQ(LoadStudent(f.string()).task, "coin");
  }
  EXPECT_FALSE(fs::exists(saved / "rounds" / ("round_00" + std::to_string(c.rounds + 1) + ".bin")));
  EXPECT_EQ(ReadAll(saved / "rounds" / ("round_00" + std::to_string(r.best_round) + ".bin")),
            ReadAll(saved / "policy.bin"));
  EXPECT_EQ(ReadAll(saved / "policy.bin"), ReadAll(plain / "policy.bin"));
  EXPECT_EQ(FinalWithoutTimes(saved), FinalWithoutTimes(plain));
  fs::remove_all(plain);
  fs::remove_all(saved);
  ImitationConfig ic;
  ic.task = "coin";
  EXPECT_THROW(TrainImitation(ic, "", run), std::invalid_argument);
}

// Coin Search with three boxes: the student must learn to try the boxes in turn.
RetryConfig CoinLearning(const std::string& method, uint64_t seed) {
  RetryConfig c;
  c.n_step = 1;
  c.task = "coin";
  c.method = ParseEnum<RetryMethod>(method, "method");
  c.seed = seed;
  c.bank_sampling = BankSampling::kUniform;  // the paper's draws (the 5-box test sets by_level)
  c.steps = 60000;
  c.rounds = 6;
  c.lanes = 2;
  c.chunk = 50;
  c.warmup = 2000;
  c.batch = 128;
  c.sac.hidden = {64, 64};
  c.sac.actor_lr = c.sac.critic_lr = c.sac.alpha_lr = 1e-3f;
  c.teacher_episodes = 100;
  c.teacher_rollouts = 100;
  c.val_episodes = 30;
  c.eval_episodes = 100;
  return c;
}

// Learning checks hold on any x86-64 machine: every seed they use must clear its bar with room
// (the seeds' numbers on this machine are in the comments; another CPU rounds differently).
void Report(const char* what, uint64_t seed, const RetryResult& r) {
  std::printf("%s seed %llu: success %.2f, exploration %d, successes by options tried:", what,
              static_cast<unsigned long long>(seed), r.test.success_rate, r.test.exploration_level);
  for (int k : r.test.successes_by_tried) std::printf(" %d", k);
  std::printf("\n");
}

// --validate-searcher: training is unchanged (every round's actor the same bytes), and each
// round's validation success is the lower of the actor's from the task's initial states and
// its success as the realizable searcher on the same episodes (recomputed here from the saved
// round's actor: four seed streams of the run's validation seed); the student's view and a
// task without options are refused; a version-10 config reads without.
TEST(RetryTest, ValidateSearcherTakesTheLowerOfTheTwoSuccesses) {
  RetryConfig c = CoinLearning("sac", 0);  // the slow test's coin teacher, trained for longer there
  c.view = View::kTeacher;
  c.hindsight = true;
  c.switch_share = 0.3;
  c.steps = 10000;
  c.rounds = 2;
  c.warmup = 5000;
  c.n_step = 5;
  RunOptions run = Quiet();
  run.save_rounds = true;
  const fs::path plain = FreshDir("critiq_validate_plain"), searched = FreshDir("critiq_validate_searcher");
  const RetryResult a = TrainRetry(c, plain.string(), run);
  c.validate_searcher = true;
  const RetryResult b = TrainRetry(c, searched.string(), run);
  ASSERT_EQ(a.rows.size(), b.rows.size());
  EnvOptions eo;
  eo.options = c.options;
  eo.horizon = c.horizon;
  std::vector<std::unique_ptr<Env>> envs;
  envs.push_back(MakeEnv("coin", eo));
  WorkerPool pool(1);
  std::vector<int> order(envs[0]->num_options());
  std::iota(order.begin(), order.end(), 0);
  const uint64_t val_seed = Rng::Stream(c.seed, 0x5EED).Next();
  bool differ = false;
  for (size_t k = 0; k < a.rows.size(); ++k) {
    char name[32];
    std::snprintf(name, sizeof name, "round_%03zu.bin", k + 1);
    ASSERT_EQ(ReadAll(plain / "rounds" / name), ReadAll(searched / "rounds" / name)) << name;
    const StudentNet net = LoadStudent((plain / "rounds" / name).string());
    const LearnedTeacher teacher(net);
    const GroupedEval initial =
        EvaluateInGroups(pool, envs, [&] { return MakeNetPolicy(net); }, c.val_episodes, 4, val_seed);
    const GroupedEval searcher = EvaluateInGroups(
        pool, envs, [&] { return std::make_unique<SearcherPolicy>(teacher, order); },
        c.val_episodes, 4, val_seed);
    std::printf("round %zu: %.2f from the initial states, %.2f as the searcher\n", k + 1, initial.success_rate,
                searcher.success_rate);
    EXPECT_EQ(a.rows[k].val_success, initial.success_rate) << name;
    EXPECT_EQ(b.rows[k].val_success, std::min(initial.success_rate, searcher.success_rate)) << name;
    differ = differ || initial.success_rate != searcher.success_rate;
  }
  EXPECT_TRUE(differ) << "the two validations never differed: the test shows nothing";
  fs::remove_all(plain);
  fs::remove_all(searched);

  RetryConfig student = CoinConfig("sac");
  student.validate_searcher = true;
  EXPECT_NE(Refusal(student).find("validate_searcher runs the actor as a teacher: view teacher only"),
            std::string::npos);
  RetryConfig pendulum;
  pendulum.task = "pendulum";
  pendulum.method = RetryMethod::kSac;
  pendulum.view = View::kTeacher;
  pendulum.validate_searcher = true;
  EXPECT_NE(Refusal(pendulum).find("validate_searcher: pendulum has no options to search"), std::string::npos);
  nlohmann::json j = ToJson(CoinConfig("retry"));
  j["version"] = 10;
  j.erase("validate_searcher");
  EXPECT_EQ(ToJson(RetryConfigFromJson(j)), ToJson(CoinConfig("retry")));
}

class RetryCoinSeeds : public ::testing::TestWithParam<uint64_t> {};

TEST_P(RetryCoinSeeds, RetryLearnsToSearchThreeBoxes) {
  const RetryResult r = TrainRetry(CoinLearning("retry", GetParam()), "", Quiet());
  Report("3 boxes", GetParam(), r);
  // Here: 1.00 with 39 of 100 found at the third box, on seeds 0, 1, 2.
  EXPECT_GE(r.test.success_rate, 0.8);
  EXPECT_EQ(r.test.exploration_level, 3);
  // Coins behind the third box tried are found too (a third of the episodes need it).
  EXPECT_GE(r.test.successes_by_tried[3], 15);
}

INSTANTIATE_TEST_SUITE_P(RetrySlow, RetryCoinSeeds, ::testing::Values(0, 1, 2));

// Learned teachers on Coin Search: SAC on the teacher's view with hindsight episodes learns a
// teacher on every seed, from the task's starts and from random ones (plain SAC, without
// hindsight, left one box it never found on seeds 2 and 4 of 0-4 here: 0.32 and 0.61), and a
// CritiQ student taught by it learns the whole search. Here: teachers 1.00 on seeds 0, 1, 2
// (1.00 from random starts), their CritiQ students 1.00.
TEST(RetrySlow, LearnedTeacherTeachesCritiqTheSearch) {
  for (uint64_t seed = 0; seed < 3; ++seed) {
    RetryConfig c = CoinLearning("sac", seed);
    c.view = View::kTeacher;
    c.hindsight = true;
    c.steps = 30000;
    c.rounds = 3;
    c.warmup = 5000;
    c.n_step = 5;
    const fs::path dir = FreshDir("learned_teacher_" + std::to_string(seed));
    const RetryResult teacher = TrainRetry(c, dir.string(), Quiet());
    Report("teacher", seed, teacher);
    EXPECT_GE(teacher.test.success_rate, 0.95) << "seed " << seed;
    EXPECT_EQ(teacher.test.exploration_level, 1) << "it goes to the coin's box";
    std::unique_ptr<Env> env = MakeEnv("coin", {});
    const StudentNet net = LoadStudent((dir / "policy.bin").string());
    const std::unique_ptr<Policy> policy = MakeNetPolicy(net);
    EvalOptions random_starts;
    random_starts.episodes = 100;
    random_starts.seed = 12345;
    random_starts.random_start_steps = 10;
    const EvalResult from_anywhere = Evaluate(*env, *policy, random_starts);
    std::printf("teacher seed %llu from random starts: %.2f\n", static_cast<unsigned long long>(seed),
                from_anywhere.success_rate);
    EXPECT_GE(from_anywhere.success_rate, 0.9) << "seed " << seed;

    ImitationConfig ic;
    ApplyPreset("coin-small", &ic);
    ic.seed = seed;
    ic.teacher = (dir / "policy.bin").string();
    const ImitationResult student = TrainImitation(ic, "", Quiet());
    std::printf("critiq from it, seed %llu: %.2f, exploration %d, %lld of %lld teacher rollouts failed\n",
                static_cast<unsigned long long>(seed), student.test.success_rate, student.test.exploration_level,
                static_cast<long long>(student.rows.back().teacher_failed),
                static_cast<long long>(student.rows.back().teacher_rollouts));
    EXPECT_GE(student.test.success_rate, 0.9) << "seed " << seed;
    EXPECT_EQ(student.test.exploration_level, 3);
    EXPECT_GT(student.rows.back().teacher_rollouts, 0);
    fs::remove_all(dir);
  }
}

// With five boxes the last level (four boxes tried) is a sliver of the bank; drawing the level
// first lets the student learn it (docs/results.md). A statistic over five seeds, since a seed
// can settle on searching four of the five boxes: on the AVX-512 build with its own kernels
// (session 24) seeds 0-5 gave 1.00 / 0.71 / 1.00 / 1.00 / 1.00 / 1.00, seed 1 never trying the
// fifth box (validation 0.87 from round 4 on, also at 240,000 steps); its x86-64-v3 build gives
// 1.00 on seeds 0-4, with 49 / 49 / 38 / 42 / 34 of 100 found at the fourth or fifth box.
TEST(RetrySlow, SamplingByLevelLearnsToSearchFiveBoxes) {
  int full = 0;
  double sum = 0.0;
  for (uint64_t seed = 0; seed < 5; ++seed) {
    RetryConfig c = CoinLearning("retry", seed);
    c.options = 5;
    // 100,000 steps were the budget's edge: 0.92 / 0.83 / 1.00 on a Xeon, and 0.51 on seed 0 of
    // an AMD EPYC (exploration 3, still learning at its last round). 160,000 leaves room.
    c.steps = 160000;
    c.rounds = 16;
    c.bank_sampling = BankSampling::kByLevel;
    RunOptions run = Quiet();
    run.threads = 2;  // the numbers do not depend on it
    const RetryResult r = TrainRetry(c, "", run);
    Report("5 boxes", seed, r);
    sum += r.test.success_rate;
    // A seed that learns the search: most episodes, and coins behind the fourth and fifth box.
    if (r.test.success_rate >= 0.8 && r.test.successes_by_tried[4] + r.test.successes_by_tried[5] >= 20) ++full;
    EXPECT_GE(r.test.exploration_level, 4) << "seed " << seed;
  }
  EXPECT_GE(full, 3);
  EXPECT_GE(sum / 5, 0.8);
}


}  // namespace
}  // namespace critiq
