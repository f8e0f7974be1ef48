// policy.bin's students by memory (flags, gru, none): the file round trip, a recurrent student's
// state through an episode, the refusals, and BC training a GRU student on sequences.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "eval/evaluation.h"
#include "eval/rollout.h"
#include "imitation/dataset.h"
#include "imitation/student_trainer.h"
#include "policy/student.h"
#include "tasks.h"
#include "test_util.h"

namespace critiq {
namespace {

namespace fs = std::filesystem;

std::unique_ptr<Env> Coin(bool flags) {
  EnvOptions eo;
  eo.student_flags = flags;
  return MakeEnv("coin", eo);
}

// A GRU student for coin without flags, random weights.
StudentNet RandomGruStudent(uint64_t seed) {
  Rng rng(seed);
  StudentNet s;
  s.task = "coin";
  s.num_options = 3;
  s.memory = Memory::kGru;
  s.norm = Normalizer::Identity(2);
  s.norm.mean << 0.1f, -0.2f;
  s.norm.inv_std << 2.f, 0.5f;
  s.gru = Gru(2, 8, rng);
  s.net = Mlp({8, 16, 2}, Activation::kRelu, Activation::kTanh, rng);
  return s;
}

// The actions a policy takes over one episode of `seed` (a zero action steps on).
std::vector<float> EpisodeActions(Env& env, Policy& policy, uint64_t seed) {
  env.Reset(seed);
  policy.Reset();
  Rng rng(0);
  std::vector<float> out;
  std::vector<float> a(env.action_dim());
  Rollout(env, a.data(), [&](const Env& e, float* act) { policy.Act(e, rng, act); },
          [&](const Env&, const float* act, const StepResult&) { out.insert(out.end(), act, act + env.action_dim()); });
  return out;
}

TEST(StudentTest, TheStudentViewWithoutFlagsIsTheFeatures) {
  auto with = Coin(true), without = Coin(false);
  EXPECT_EQ(with->student_obs_dim(), 5);
  EXPECT_EQ(without->student_obs_dim(), 2);
  EXPECT_EQ(without->teacher_obs_dim(), with->teacher_obs_dim());
  with->Reset(7);
  without->Reset(7);
  const float a[2] = {-1.f, 0.f};
  for (int t = 0; t < 12; ++t) {
    with->Step(a);
    without->Step(a);
  }
  StudentObs x, y;
  with->StudentObservation(&x);
  without->StudentObservation(&y);
  ASSERT_EQ(y.x.size(), 2);
  EXPECT_TRUE(y.x == x.x.head(2));
  EXPECT_GT(x.x.tail(3).sum(), 0.f) << "the left box is open by now";
}

TEST(StudentTest, GruStudentRoundTripsAndCarriesItsStateThroughTheEpisode) {
  const fs::path dir = testutil::FreshDir("critiq_student_test");
  const StudentNet s = RandomGruStudent(3);
  SaveStudent((dir / "policy.bin").string(), s);
  const StudentNet loaded = LoadStudent((dir / "policy.bin").string());
  EXPECT_EQ(loaded.memory, Memory::kGru);
  EXPECT_EQ(loaded.GetParams(), s.GetParams());
  EXPECT_EQ(loaded.NumParams(), s.gru.NumParams() + s.net.NumParams());
  auto env = Coin(false);
  StudentNetPolicy a(s), b(loaded);
  const std::vector<float> first = EpisodeActions(*env, a, 11);
  EXPECT_EQ(EpisodeActions(*env, b, 11), first);
  EXPECT_EQ(EpisodeActions(*env, a, 11), first) << "Reset forgets the last episode";
  // Without Reset the state of the last episode goes on, and the actions differ.
  env->Reset(11);
  Rng rng(0);
  std::vector<float> act(2), carried;
  Rollout(*env, act.data(), [&](const Env& e, float* x) { a.Act(e, rng, x); },
          [&](const Env&, const float* x, const StepResult&) { carried.insert(carried.end(), x, x + 2); });
  EXPECT_NE(carried, first);
  // Evaluate resets the policy at every episode: the same policy twice, the same numbers.
  EvalOptions eo;
  eo.episodes = 6;
  eo.seed = 5;
  const EvalResult r1 = Evaluate(*env, a, eo), r2 = Evaluate(*env, a, eo);
  EXPECT_EQ(r1.mean_return, r2.mean_return);
  fs::remove_all(dir);
}

TEST(StudentTest, MemoryIsRecordedAndAVersion2FileReadsAsFlags) {
  const fs::path dir = testutil::FreshDir("critiq_student_memory");
  Rng rng(1);
  StudentNet s;
  s.task = "coin";
  s.num_options = 3;
  s.memory = Memory::kNone;
  s.norm = Normalizer::Identity(2);
  s.net = Mlp({2, 8, 2}, Activation::kRelu, Activation::kTanh, rng);
  SaveStudent((dir / "none.bin").string(), s);
  EXPECT_EQ(LoadStudent((dir / "none.bin").string()).memory, Memory::kNone);
  // Version 2: the same bytes without the memory word.
  s.memory = Memory::kFlags;
  s.norm = Normalizer::Identity(5);
  s.net = Mlp({5, 8, 2}, Activation::kRelu, Activation::kTanh, rng);
  SaveStudent((dir / "v3.bin").string(), s);
  std::string bytes = testutil::ReadAll(dir / "v3.bin");
  const size_t version_at = 8, memory_at = 8 + 4 + 4 + 4 + 4 + 4;  // magic, version, name length, "coin", head, view
  bytes[version_at] = 2;
  bytes.erase(memory_at, 4);
  std::ofstream(dir / "v2.bin", std::ios::binary) << bytes;
  const StudentNet old = LoadStudent((dir / "v2.bin").string());
  EXPECT_EQ(old.memory, Memory::kFlags);
  EXPECT_EQ(old.GetParams(), s.GetParams());
  fs::remove_all(dir);
}

// Each refusal names its reason.
void ExpectRefused(const fs::path& path, const std::string& bytes, const std::string& why) {
  std::ofstream(path, std::ios::binary) << bytes;
  try {
    LoadStudent(path.string());
    ADD_FAILURE() << "loaded: " << why;
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(why), std::string::npos) << e.what();
  }
}

TEST(StudentTest, BadRecurrentFilesAreRefusedByName) {
  const fs::path dir = testutil::FreshDir("critiq_student_bad");
  StudentNet s = RandomGruStudent(4);
  SaveStudent((dir / "good.bin").string(), s);
  const std::string good = testutil::ReadAll(dir / "good.bin");
  const size_t memory_at = 8 + 4 + 4 + 4 + 4 + 4;
  std::string bad = good;
  bad[memory_at] = 3;
  ExpectRefused(dir / "memory.bin", bad, "memory 3");
  ExpectRefused(dir / "short.bin", good.substr(0, good.size() - 40), "truncated");
  bad = good;
  bad.replace(bad.find("CRQGRU"), 6, "CRQXXX");
  ExpectRefused(dir / "magic.bin", bad, "not a critiq GRU");
  // The GRU reads 3 inputs where the normaliser has 2.
  Rng rng(2);
  s.gru = Gru(3, 8, rng);
  SaveStudent((dir / "shape.bin").string(), s);
  ExpectRefused(dir / "shape2.bin", testutil::ReadAll(dir / "shape.bin"), "does not match the normaliser's 2");
  s = RandomGruStudent(4);
  s.net = Mlp({9, 2}, Activation::kRelu, Activation::kTanh, rng);
  SaveStudent((dir / "net.bin").string(), s);
  ExpectRefused(dir / "net2.bin", testutil::ReadAll(dir / "net.bin"), "the GRU's state 8");
  s = RandomGruStudent(4);
  s.view = View::kTeacher;
  SaveStudent((dir / "teacher.bin").string(), s);
  ExpectRefused(dir / "teacher2.bin", testutil::ReadAll(dir / "teacher.bin"), "a teacher-view network has no memory");
  fs::remove_all(dir);
}

// The realizable searcher's episodes on coin (it reads the flags), kept as the student without
// flags sees them: whole teacher rollouts, in step order.
Dataset SearcherDemos(int episodes, uint64_t seed) {
  auto env = Coin(true);
  std::unique_ptr<Teacher> teacher = MakeTeacher("coin", 3);
  SearcherPolicy searcher(*teacher, {1, 0, 2});  // up, left, then right: back through the start
  Dataset d;
  d.sequences = true;
  d.obs_dim = 2;
  d.act_dim = 2;
  d.num_options = 3;
  std::vector<float> a(2);
  Rng rng(0);
  for (int e = 0; e < episodes; ++e) {
    env->Reset(Rng::Stream(seed, e).Next());
    d.BeginSequence();
    const int64_t first = d.size();
    Rollout(*env, a.data(),
            [&](const Env& en, float* act) {
              StudentObs o;
              en.StudentObservation(&o);
              searcher.Act(en, rng, act);
              d.Add(o.x.data(), act);
            },
            [](const Env&, const float*, const StepResult&) {});
    d.EndRollout(first);
  }
  return d;
}

// BC of the searcher (up, left, then right: the way from left to right crosses the start, where
// only the episode's history says whether to go up or on): the GRU student learns the search
// from whole sequences on every seed, which the memoryless student of the same features cannot.
TEST(StudentSlow, BcTrainsAGruStudentToSearchWithoutFlags) {
  for (uint64_t seed : {0, 1, 2}) {
    const Dataset demos = SearcherDemos(100, 100 + seed);
    double success[2];
    for (Memory memory : {Memory::kGru, Memory::kNone}) {
      ImitationConfig c;
      c.task = "coin";
      c.method = ImitationMethod::kBc;
      c.memory = memory;
      c.hidden = {64};
      c.gru_hidden = 32;
      c = Resolve(c);
      StudentNet s;
      s.norm = Normalizer::Fit(Eigen::Map<const Eigen::MatrixXf>(demos.obs.data(), 2, demos.size()), 0);
      StudentTrainer trainer(c, 2, 2, &s, [] {});
      Rng rng(seed);
      trainer.Build(rng, "coin", 3);
      const double loss = trainer.Train(demos, Eigen::MatrixXf(), 6000, false, 0.f, 1.f, rng);
      auto env = Coin(false);
      StudentNetPolicy policy(s);
      EvalOptions eo;
      eo.episodes = 100;
      eo.seed = 12345;
      success[memory == Memory::kGru ? 0 : 1] = Evaluate(*env, policy, eo).success_rate;
      std::printf("seed %llu memory %s: loss %.4f success %.2f\n", static_cast<unsigned long long>(seed),
                  NameOf(memory), loss, success[memory == Memory::kGru ? 0 : 1]);
    }
    // Measured: GRU 0.94 / 0.88 / 0.96 (0.91 / 0.90 on seeds 3 and 4), none 0.00 / 0.24 / 0.00.
    EXPECT_GE(success[0], 0.75) << "seed " << seed;
    EXPECT_GE(success[0] - success[1], 0.5) << "seed " << seed;
  }
}

}  // namespace
}  // namespace critiq
