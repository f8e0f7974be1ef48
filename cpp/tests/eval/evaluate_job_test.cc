// build/evaluate's job: the searcher (the realizable ceiling) reads only what the student may
// know and solves every task in its natural order; orders are checked; final.json and the trace
// are written, and nothing a previous run wrote is overwritten unless asked.
#include "eval/evaluate_job.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "policy/learned_teacher.h"
#include "tasks.h"

namespace critiq {
namespace {

namespace fs = std::filesystem;

TEST(SearchOrder, PermutationsParseAndAnythingElseIsRefused) {
  EXPECT_EQ(ParseSearchOrder("2,0,1", 3), (std::vector<int>{2, 0, 1}));
  for (const char* bad : {"0,1", "0,1,1", "0,1,3", "0,1,x", "0,,1,2", "-1,0,1", "0,1,2,"}) {
    EXPECT_THROW(ParseSearchOrder(bad, 3), std::runtime_error) << bad;
  }
}

// Two episodes alike in everything but the hidden context: the searcher acts the same in both
// until one of them finds its goal (it cannot see the context), while the teacher does not.
TEST(Searcher, CannotSeeTheContext) {
  for (const char* task : {"coin", "drawer"}) {
    auto a = MakeEnv(task, {}), b = MakeEnv(task, {});
    auto teacher = MakeTeacher(task, a->num_options());
    auto searcher = MakeNamedPolicy("searcher:2,0,1", *a, *teacher);
    ASSERT_TRUE(searcher);
    a->ResetWithContext(5, 0);
    b->ResetWithContext(5, 1);
    Rng ra(1), rb(1);
    std::vector<float> ua(a->action_dim()), ub(b->action_dim());
    int steps = 0;
    for (; !a->done() && !b->done(); ++steps) {
      searcher->Act(*a, ra, ua.data());
      searcher->Act(*b, rb, ub.data());
      ASSERT_EQ(ua, ub) << task << " step " << steps;
      a->Step(ua.data());
      b->Step(ub.data());
    }
    EXPECT_GT(steps, 10) << task;
    // The teacher, which reads the context, acts differently in the two somewhere.
    TeacherPolicy t(*teacher);
    a->ResetWithContext(5, 0);
    b->ResetWithContext(5, 1);
    bool differs = false;
    while (!a->done() && !b->done() && !differs) {
      t.Act(*a, ra, ua.data());
      t.Act(*b, rb, ub.data());
      differs = ua != ub;
      a->Step(ua.data());
      b->Step(ub.data());
    }
    EXPECT_TRUE(differs) << task;
  }
}

TEST(Searcher, TriesOptionsInItsOrderAndSolvesCoin) {
  EvaluateJob job;
  job.task = "coin";
  job.policy = "searcher";
  job.episodes = 60;
  job.seed = 12345;
  job.progress = false;
  const nlohmann::json j = RunEvaluateJob(job);
  EXPECT_GE(j["success_rate"].get<double>(), 0.99);
  EXPECT_EQ(j["exploration_level"], 3);
  EXPECT_EQ(j["search_order"], (std::vector<int>{0, 1, 2}));
  job.policy = "searcher:1,2,0";
  EXPECT_EQ(RunEvaluateJob(job)["search_order"], (std::vector<int>{1, 2, 0}));
  job.policy = "searcher:1,2";
  EXPECT_THROW(RunEvaluateJob(job), std::runtime_error);
  job.task = "pendulum";
  job.policy = "searcher";
  EXPECT_THROW(RunEvaluateJob(job), std::runtime_error);
}

TEST(EvaluateJob, WritesFinalJsonAndTraceAndRefusesToOverwrite) {
  const fs::path dir = fs::temp_directory_path() / "critiq_evaluate_job_test";
  fs::remove_all(dir);
  EvaluateJob job;
  job.task = "coin";
  job.episodes = 4;
  job.seed = 3;
  job.out = dir.string();
  job.trace = (dir / "trace.csv").string();
  job.trace_episodes = 2;
  job.progress = false;
  fs::create_directories(dir);
  const nlohmann::json j = RunEvaluateJob(job);
  std::ifstream in(dir / "final.json");
  EXPECT_EQ(nlohmann::json::parse(in), j);
  EXPECT_EQ(j["policy"], "teacher");
  EXPECT_EQ(j["horizon"], MakeEnv("coin", {})->eval_horizon());
  std::ifstream trace(dir / "trace.csv");
  std::string line;
  std::getline(trace, line);
  EXPECT_EQ(line.rfind("episode,step,context,tried,reward,success,failure,action/0,action/1,obs/0", 0), 0u) << line;
  int rows = 0, last_episode = -1;
  while (std::getline(trace, line)) {
    ++rows;
    last_episode = std::stoi(line.substr(0, line.find(',')));
  }
  EXPECT_GT(rows, 2);
  EXPECT_EQ(last_episode, 1);  // the first two episodes only
  EXPECT_NE(SummaryLine(j).find("coin teacher seed=3 episodes=4 success=1.000"), std::string::npos) << SummaryLine(j);
  try {
    RunEvaluateJob(job);
    FAIL() << "expected a refusal";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("final.json"), std::string::npos) << e.what();
  }
  job.overwrite = true;
  EXPECT_NO_THROW(RunEvaluateJob(job));
  fs::remove_all(dir);
}

// --perturb random_starts=K starts every episode K uniform random actions in, as
// --random-start-steps K does (the same episodes, recorded as both); both at once are refused.
TEST(EvaluateJob, RandomStartsAsAPerturbationAreRandomStartSteps) {
  EvaluateJob job;
  job.task = "drawer";
  job.episodes = 4;
  job.seed = 3;
  job.progress = false;
  const nlohmann::json plain = RunEvaluateJob(job);
  job.random_start_steps = 20;
  const nlohmann::json steps = RunEvaluateJob(job);
  job.random_start_steps = 0;
  job.perturb = "random_starts=20";
  const nlohmann::json perturbed = RunEvaluateJob(job);
  EXPECT_NE(plain["mean_return"], steps["mean_return"]);
  EXPECT_EQ(perturbed["mean_return"], steps["mean_return"]);
  EXPECT_EQ(perturbed["random_start_steps"], 20);
  EXPECT_EQ(perturbed["perturb"]["random_starts"], 20.0);
  job.random_start_steps = 20;
  try {
    RunEvaluateJob(job);
    FAIL() << "expected a refusal";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "--random-start-steps and --perturb random_starts: give one");
  }
}


// The horizon rule (env.h HorizonRule, docs/tasks.md): the searcher in its best order (measured
// with python/analysis/horizons.py on seed 12345) succeeds in >= 99% of the episodes of another
// seed at the default option counts and beyond.
struct CeilingCase {
  const char* task;
  int options;
  const char* order;
};

class SearcherCeiling : public ::testing::TestWithParam<CeilingCase> {};

TEST_P(SearcherCeiling, BestOrderSucceedsWithinTheEvaluationHorizon) {
  const CeilingCase& c = GetParam();
  EvaluateJob job;
  job.task = c.task;
  job.options = c.options;
  job.policy = std::string("searcher:") + c.order;
  job.seed = 777;
  job.progress = false;
  const nlohmann::json j = RunEvaluateJob(job);
  EXPECT_GE(j["success_rate"].get<double>(), 0.99) << c.task << " " << c.options;
  EXPECT_EQ(j["exploration_level"], c.options);
}

INSTANTIATE_TEST_SUITE_P(DefaultAndLarger, SearcherCeiling,
                         ::testing::Values(CeilingCase{"drawer", 3, "2,1,0"}, CeilingCase{"push", 3, "2,1,0"},
                                           CeilingCase{"nav", 4, "0,2,1,3"}, CeilingCase{"drawer", 4, "0,1,2,3"},
                                           CeilingCase{"push", 4, "3,1,0,2"}, CeilingCase{"nav", 6, "0,4,1,2,5,3"}),
                         [](const auto& info) {
                           return std::string(info.param.task) + std::to_string(info.param.options);
                         });

}  // namespace
}  // namespace critiq

namespace critiq {
namespace {

// --teacher: a learned teacher's policy.bin is the teacher of --policy teacher and searcher (named
// in final.json); a student's file is refused by name, and a teacher-view policy.bin given as
// --policy acts on the teacher's view, as the same network behind MakeNetPolicy does.
TEST(EvaluateJob, LearnedTeacherStandsInForTheScriptedOne) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / "critiq_evaluate_learned_teacher";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  std::unique_ptr<Env> env = MakeEnv("coin", {});
  Rng rng(4);
  StudentNet net;
  net.task = "coin";
  net.num_options = env->num_options();
  net.head = PolicyHead::kTanhGaussian;
  net.view = View::kTeacher;
  net.norm = Normalizer::Identity(env->teacher_obs_dim());
  net.net = Mlp({env->teacher_obs_dim(), 8, 2 * env->action_dim()}, Activation::kRelu, Activation::kNone, rng);
  const std::string teacher = (dir / "teacher.bin").string(), student = (dir / "student.bin").string();
  SaveStudent(teacher, net);
  StudentNet as_student = net;
  as_student.view = View::kStudent;
  SaveStudent(student, as_student);

  EvaluateJob job;
  job.task = "coin";
  job.episodes = 20;
  job.seed = 12345;
  job.progress = false;
  job.policy = teacher;
  const nlohmann::json own = RunEvaluateJob(job);
  EvalOptions eo;
  eo.episodes = 20;
  eo.seed = 12345;
  const EvalResult same = Evaluate(*env, *MakeNetPolicy(net), eo);
  EXPECT_EQ(own["mean_return"].get<double>(), same.mean_return);
  job.policy = "searcher";
  job.teacher = teacher;
  EXPECT_EQ(RunEvaluateJob(job)["teacher"], teacher);
  job.teacher = student;
  try {
    RunEvaluateJob(job);
    FAIL() << "a student's policy.bin was taken as the teacher";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("student.bin' is a student"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace critiq
