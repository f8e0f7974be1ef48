// The contract every task in the list keeps: dimensions, finite values, determinism, bit-exact
// snapshots, a student view free of the context, option counts, and bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>

#include "env.h"
#include "mujoco_util.h"
#include "rng.h"
#include "tasks.h"

namespace critiq {
namespace {

std::vector<float> RandomAction(Rng& rng, int n) {
  std::vector<float> a(n);
  for (float& v : a) v = static_cast<float>(rng.Uniform(-1.0, 1.0));
  return a;
}

bool BitEqual(const Eigen::VectorXf& a, const Eigen::VectorXf& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), sizeof(float) * a.size()) == 0;
}

class EnvContract : public ::testing::TestWithParam<std::string> {};

TEST_P(EnvContract, DimensionsAndFiniteValues) {
  auto env = MakeEnv(GetParam(), {});
  env->Reset(3);
  TeacherObs t;
  StudentObs s;
  Rng rng(1);
  for (int step = 0; step < 60 && !env->done(); ++step) {
    env->TeacherObservation(&t);
    env->StudentObservation(&s);
    ASSERT_EQ(t.x.size(), env->teacher_obs_dim());
    ASSERT_EQ(s.x.size(), env->student_obs_dim());
    ASSERT_TRUE(t.x.allFinite());
    ASSERT_TRUE(s.x.allFinite());
    const StepResult r = env->Step(RandomAction(rng, env->action_dim()).data());
    ASSERT_TRUE(std::isfinite(r.reward));
    ASSERT_FALSE(r.diverged);
  }
  EXPECT_GT(env->horizon(), 0);
  EXPECT_GE(env->eval_horizon(), env->horizon());
}

TEST_P(EnvContract, SameSeedSameTrajectory) {
  auto a = MakeEnv(GetParam(), {});
  auto b = MakeEnv(GetParam(), {});
  a->Reset(11);
  b->Reset(11);
  EXPECT_EQ(a->context(), b->context());
  Rng ra(5), rb(5);
  StudentObs sa, sb;
  for (int step = 0; step < 50; ++step) {
    const StepResult x = a->Step(RandomAction(ra, a->action_dim()).data());
    const StepResult y = b->Step(RandomAction(rb, b->action_dim()).data());
    a->StudentObservation(&sa);
    b->StudentObservation(&sb);
    ASSERT_TRUE(BitEqual(sa.x, sb.x)) << "step " << step;
    ASSERT_EQ(x.reward, y.reward);
    if (x.done()) break;
  }
}

TEST_P(EnvContract, ContextsAreDrawnUniformlyFromTheSeed) {
  auto env = MakeEnv(GetParam(), {});
  std::vector<int> counts(env->num_options(), 0);
  for (uint64_t seed = 0; seed < 600; ++seed) {
    env->Reset(seed);
    counts[env->context()] += 1;
  }
  for (int c : counts) EXPECT_NEAR(c, 600.0 / env->num_options(), 60.0);
}

TEST_P(EnvContract, SnapshotRestoresBitForBitOver200Steps) {
  auto env = MakeEnv(GetParam(), {});
  env->set_horizon(100000);
  env->Reset(7);
  Rng rng(9);
  for (int i = 0; i < 25; ++i) env->Step(RandomAction(rng, env->action_dim()).data());
  EnvSnapshot snap;
  env->Save(&snap);
  std::vector<std::vector<float>> actions;
  std::vector<Eigen::VectorXf> first;
  std::vector<double> rewards;
  TeacherObs t;
  for (int i = 0; i < 200 && !env->done(); ++i) {
    actions.push_back(RandomAction(rng, env->action_dim()));
    rewards.push_back(env->Step(actions.back().data()).reward);
    env->TeacherObservation(&t);
    first.push_back(t.x);
  }
  ASSERT_GE(actions.size(), 150u);
  // Disturb the live state, then come back.
  for (int i = 0; i < 5 && !env->done(); ++i) env->Step(RandomAction(rng, env->action_dim()).data());
  env->Restore(snap);
  for (size_t i = 0; i < actions.size(); ++i) {
    const double r = env->Step(actions[i].data()).reward;
    env->TeacherObservation(&t);
    ASSERT_TRUE(BitEqual(t.x, first[i])) << "step " << i;
    ASSERT_EQ(r, rewards[i]);
  }
}

// Restored into another environment that has lived another history, an episode goes on exactly
// as the one it came from. On push the random actions bump the block, which turns, so that its
// quaternion is not exactly normalised: a snapshot of the qpos MuJoCo had normalised in place
// made the restored block drift apart by rounding (67 steps after the restore, measured).
TEST_P(EnvContract, SnapshotRestoresIntoAnotherEnv) {
  auto a = MakeEnv(GetParam(), {});
  auto b = MakeEnv(GetParam(), {});
  for (auto* e : {a.get(), b.get()}) e->set_horizon(100000);
  b->Reset(99);
  Rng rng(5);
  for (int i = 0; i < 7; ++i) b->Step(RandomAction(rng, b->action_dim()).data());
  int checked = 0;
  TeacherObs t;
  for (uint64_t seed = 1; seed <= 8; ++seed) {
    a->Reset(seed);
    for (int i = 0; i < 20 && !a->done(); ++i) a->Step(RandomAction(rng, a->action_dim()).data());
    if (a->done()) continue;
    EnvSnapshot snap;
    a->Save(&snap);
    std::vector<std::vector<float>> actions;
    std::vector<Eigen::VectorXf> views;
    for (int i = 0; i < 150 && !a->done(); ++i) {
      actions.push_back(RandomAction(rng, a->action_dim()));
      a->Step(actions.back().data());
      a->TeacherObservation(&t);
      views.push_back(t.x);
    }
    b->Restore(snap);
    for (size_t i = 0; i < actions.size(); ++i) {
      b->Step(actions[i].data());
      b->TeacherObservation(&t);
      ASSERT_TRUE(BitEqual(t.x, views[i])) << "seed " << seed << ", step " << i << " after the restore";
    }
    checked += static_cast<int>(actions.size());
  }
  EXPECT_GT(checked, 8);
}

TEST_P(EnvContract, StudentObservationCarriesNoContext) {
  auto env = MakeEnv(GetParam(), {});
  const int n = env->num_options();
  std::vector<Eigen::VectorXf> student(n), teacher(n);
  for (int c = 0; c < n; ++c) {
    env->ResetWithContext(21, c);
    Rng rng(4);
    for (int i = 0; i < 30; ++i) env->Step(RandomAction(rng, env->action_dim()).data());
    StudentObs s;
    TeacherObs t;
    env->StudentObservation(&s);
    env->TeacherObservation(&t);
    student[c] = s.x;
    teacher[c] = t.x;
  }
  for (int c = 1; c < n; ++c) {
    EXPECT_TRUE(BitEqual(student[c], student[0])) << "context " << c;
    EXPECT_FALSE(BitEqual(teacher[c], teacher[0])) << "context " << c;
  }
}

TEST_P(EnvContract, OptionCountBuildsTheScene) {
  const std::map<std::string, std::pair<int, int>> range = {
      {"drawer", {2, 5}}, {"push", {2, 5}}, {"nav", {2, 6}}, {"coin", {2, 6}}};
  const auto [lo, hi] = range.at(GetParam());
  for (int n : {lo, hi}) {
    EnvOptions o;
    o.options = n;
    auto env = MakeEnv(GetParam(), o);
    EXPECT_EQ(env->num_options(), n);
    env->Reset(1);
    StudentObs s;
    env->StudentObservation(&s);
    EXPECT_EQ(s.x.size(), env->student_obs_dim());
  }
  for (int bad : {lo - 1, hi + 1, -3}) {
    EnvOptions o;
    o.options = bad;
    try {
      MakeEnv(GetParam(), o);
      ADD_FAILURE() << "options=" << bad << " accepted";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("number of options"), std::string::npos) << e.what();
    }
  }
}

INSTANTIATE_TEST_SUITE_P(AllTasks, EnvContract, ::testing::ValuesIn(SearchTaskNames()),
                         [](const auto& info) { return info.param; });

// The contact gate (env.h) skips collision detection only where MuJoCo would find no contact:
// the teacher's episodes (contacts with the handles and the block), random ones, and full ahead
// from the start (into nav's west wall), gated and ungated side by side, agree on every state
// bit for bit. On drawer and nav most physics steps
// are gated and some are not (so both branches run); push, whose block has a quaternion in
// qpos, is never gated.
TEST(ContactGate, SameStatesBitForBitWithAndWithout) {
  for (const std::string task : {"drawer", "push", "nav"}) {
    auto gated = MakeEnv(task, {});
    auto plain = MakeEnv(task, {});
    auto* g = dynamic_cast<MujocoEnv*>(gated.get());
    auto* p = dynamic_cast<MujocoEnv*>(plain.get());
    ASSERT_TRUE(g && p);
    p->set_contact_gate(false);
    ASSERT_FALSE(p->contact_gate());
    EXPECT_EQ(g->contact_gate(), task != "push") << task;
    auto teacher = MakeTeacher(task, gated->num_options());
    TeacherObs t;
    Rng rng(7);
    std::vector<float> a(gated->action_dim());
    int contact_steps = 0;
    for (int episode = 0; episode < 6; ++episode) {
      gated->Reset(100 + episode);
      plain->Reset(100 + episode);
      while (!gated->done()) {
        gated->TeacherObservation(&t);
        if (episode % 3 == 0) {
          teacher->Act(t, a.data());
        } else if (episode % 3 == 1) {
          for (float& v : a) v = static_cast<float>(rng.Uniform(-1.0, 1.0));
        } else {
          std::fill(a.begin(), a.end(), 0.0f);
          a[0] = 1.0f;
        }
        const StepResult x = gated->Step(a.data());
        const StepResult y = plain->Step(a.data());
        EnvSnapshot sx, sy;
        gated->Save(&sx);
        plain->Save(&sy);
        ASSERT_EQ(sx.sim, sy.sim) << task << " episode " << episode << " step " << gated->steps();
        ASSERT_EQ(x.reward, y.reward);
        ASSERT_EQ(x.done(), y.done());
        contact_steps += p->data()->ncon > 0 ? 1 : 0;
      }
    }
    EXPECT_GT(contact_steps, 0) << task;
    EXPECT_EQ(p->gated_substeps(), 0);
    const double share = static_cast<double>(g->gated_substeps()) / static_cast<double>(g->substeps());
    if (task == "push") {
      EXPECT_EQ(share, 0.0);
    } else {
      EXPECT_GT(share, 0.5) << task;
      EXPECT_LT(share, 1.0) << task;
    }
  }
}

TEST(EnvErrors, UnknownTask) {
  try {
    MakeEnv("kitchen", {});
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()), "unknown task 'kitchen' (expected drawer, push, nav, coin, pendulum)");
  }
}

TEST(EnvErrors, MissingModelFile) {
  EnvOptions o;
  o.models_dir = "/nonexistent/models";
  try {
    MakeEnv("drawer", o);
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()),
              "cannot read model file '/nonexistent/models/drawer_search.xml'");
  }
}

TEST(EnvErrors, MalformedModelFileIsOneLineNamingTheFile) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "critiq_bad_models";
  fs::create_directories(dir);
  fs::copy_file(fs::path(DefaultModelsDir()) / "stretch.xml", dir / "stretch.xml",
                fs::copy_options::overwrite_existing);
  std::ofstream(dir / "push_block_search.xml") << "<mujoco><worldbody><body></mujoco>";
  EnvOptions o;
  o.models_dir = dir.string();
  try {
    MakeEnv("push", o);
    FAIL();
  } catch (const std::runtime_error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("push_block_search.xml"), std::string::npos) << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
  }
  fs::remove_all(dir);
}

TEST(EnvErrors, StepAfterEndThrows) {
  auto env = MakeEnv("drawer", {});
  env->set_horizon(1);
  env->Reset(0);
  const float a[4] = {0, 0, 0, 0};
  EXPECT_TRUE(env->Step(a).truncated);
  EXPECT_THROW(env->Step(a), std::logic_error);
}

TEST(EnvErrors, NonFiniteActionsAreZeroed) {
  auto a = MakeEnv("push", {});
  auto b = MakeEnv("push", {});
  a->Reset(2);
  b->Reset(2);
  const float nan_action[3] = {NAN, INFINITY, 0.5f};
  const float zero_action[3] = {0.0f, 0.0f, 0.5f};
  a->Step(nan_action);
  b->Step(zero_action);
  StudentObs sa, sb;
  a->StudentObservation(&sa);
  b->StudentObservation(&sb);
  EXPECT_TRUE(BitEqual(sa.x, sb.x));
}

}  // namespace
}  // namespace critiq
