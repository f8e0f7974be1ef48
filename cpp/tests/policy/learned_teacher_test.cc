// Learned teachers: policy.bin's view, the teacher-view network as a task's Teacher and as a
// policy, and the refusals of a file that is not a teacher for this run.
#include "policy/learned_teacher.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "rng.h"
#include "tasks.h"
#include "test_util.h"

namespace critiq {
namespace {

namespace fs = std::filesystem;

StudentNet RandomNet(const Env& env, View view, uint64_t seed) {
  Rng rng(seed);
  StudentNet s;
  s.task = env.name();
  s.num_options = env.num_options();
  s.view = view;
  s.head = PolicyHead::kTanhGaussian;
  s.norm = Normalizer::Identity(env.obs_dim(view));
  s.net = Mlp({env.obs_dim(view), 16, 2 * env.action_dim()}, Activation::kRelu, Activation::kNone, rng);
  return s;
}

TEST(LearnedTeacherTest, PolicyFileKeepsTheViewAndReadsVersion1AsAStudent) {
  const fs::path dir = testutil::FreshDir("learned_teacher_file");
  std::unique_ptr<Env> env = MakeEnv("coin", {});
  const StudentNet teacher = RandomNet(*env, View::kTeacher, 1);
  SaveStudent((dir / "teacher.bin").string(), teacher);
  const StudentNet back = LoadStudent((dir / "teacher.bin").string());
  EXPECT_EQ(back.view, View::kTeacher);
  EXPECT_EQ(back.net.GetParams(), teacher.net.GetParams());

  // Version 1 (no view): the same bytes with version 1 and the view's and the memory's (version
  // 3's) 4 bytes each cut.
  const StudentNet student = RandomNet(*env, View::kStudent, 2);
  SaveStudent((dir / "v2.bin").string(), student);
  std::string v1 = testutil::ReadAll(dir / "v2.bin");
  const size_t view_at = 8 + 4 + 4 + student.task.size() + 4;
  ASSERT_EQ(v1[8], 3);
  v1[8] = 1;
  v1.erase(view_at, 8);
  std::ofstream(dir / "v1.bin", std::ios::binary) << v1;
  const StudentNet old = LoadStudent((dir / "v1.bin").string());
  EXPECT_EQ(old.view, View::kStudent);
  EXPECT_EQ(old.net.GetParams(), student.net.GetParams());

  // A view that is neither is refused by name.
  std::string bad = testutil::ReadAll(dir / "v2.bin");
  bad[view_at] = 7;
  std::ofstream(dir / "bad.bin", std::ios::binary) << bad;
  try {
    LoadStudent((dir / "bad.bin").string());
    FAIL() << "a view of 7 loaded";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("view 7"), std::string::npos) << e.what();
  }
}

// The teacher reads the context: its action is the network's at the teacher observation, and the
// policy made of it acts so at every state, where the same network as a student reads the flags.
TEST(LearnedTeacherTest, ActsAsItsNetworkOnTheTeachersView) {
  std::unique_ptr<Env> env = MakeEnv("coin", {});
  const StudentNet net = RandomNet(*env, View::kTeacher, 3);
  const LearnedTeacher teacher(net);
  const std::unique_ptr<Policy> as_teacher = MakeNetPolicy(net);
  StudentNet same_as_student = net;
  same_as_student.view = View::kStudent;
  const std::unique_ptr<Policy> as_student = MakeNetPolicy(same_as_student);
  InferWorkspace ws = net.net.MakeWorkspace();
  std::vector<float> x(net.net.input_dim()), y(net.net.output_dim());
  const int na = env->action_dim();
  std::vector<float> a(na), b(na), c(na), want(na);
  Rng rng(0);
  int differ = 0;
  for (uint64_t seed = 0; seed < 20; ++seed) {
    env->Reset(seed);
    for (int t = 0; t < 5 && !env->done(); ++t) {
      TeacherObs tobs;
      env->TeacherObservation(&tobs);
      NetAction(net, tobs.x.data(), x.data(), y.data(), &ws, want.data());
      teacher.Act(tobs, a.data());
      as_teacher->Act(*env, rng, b.data());
      as_student->Act(*env, rng, c.data());
      for (int i = 0; i < na; ++i) {
        EXPECT_EQ(a[i], want[i]);
        EXPECT_EQ(b[i], want[i]);
        differ += c[i] != want[i];
      }
      env->Step(a.data());
    }
  }
  EXPECT_GT(differ, 0) << "the student view gave the teacher view's actions everywhere";
}

TEST(LearnedTeacherTest, RefusesAFileThatIsNotATeacherForThisRunByName) {
  const fs::path dir = testutil::FreshDir("learned_teacher_refusals");
  std::unique_ptr<Env> coin = MakeEnv("coin", {});
  EnvOptions five;
  five.options = 5;
  std::unique_ptr<Env> coin5 = MakeEnv("coin", five);
  SaveStudent((dir / "student.bin").string(), RandomNet(*coin, View::kStudent, 4));
  SaveStudent((dir / "teacher.bin").string(), RandomNet(*coin, View::kTeacher, 5));
  auto refusal = [&](const std::string& file, const std::string& task, const Env& env) -> std::string {
    try {
      MakeRunTeacher((dir / file).string(), task, env);
    } catch (const std::exception& e) {
      return e.what();
    }
    return "";
  };
  const std::string student = refusal("student.bin", "coin", *coin);
  EXPECT_NE(student.find("student.bin' is a student"), std::string::npos) << student;
  const std::string task = refusal("teacher.bin", "drawer", *coin);
  EXPECT_NE(task.find("was trained on coin, not drawer"), std::string::npos) << task;
  const std::string options = refusal("teacher.bin", "coin", *coin5);
  EXPECT_NE(options.find("3 options, not 5"), std::string::npos) << options;
  EXPECT_EQ(refusal("teacher.bin", "coin", *coin), "");
  const std::string missing = refusal("none.bin", "coin", *coin);
  EXPECT_NE(missing.find("none.bin"), std::string::npos) << missing;
  // No file: the task's scripted controller.
  EXPECT_NE(dynamic_cast<const Teacher*>(MakeRunTeacher("", "coin", *coin).get()), nullptr);
}

}  // namespace
}  // namespace critiq
