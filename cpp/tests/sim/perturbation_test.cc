// Robustness perturbations: --perturb parsing (good and bad specs), the model edits each key
// makes, observation noise on the features only, and the teacher under mild perturbations.
#include "perturbation.h"

#include <gtest/gtest.h>

#include <cctype>
#include <cmath>
#include <memory>
#include <vector>

#include "eval/evaluation.h"
#include "policy/noisy_policy.h"
#include "policy/policy.h"
#include "tasks.h"

namespace critiq {
namespace {

TEST(PerturbationTest, ParsesGoodSpecs) {
  const Perturbation p = ParsePerturbation("drawer_friction=2,obs_noise=0.01,actuator_gain=0.8", "drawer");
  EXPECT_EQ(p.drawer_friction, 2.0);
  EXPECT_EQ(p.obs_noise, 0.01);
  EXPECT_EQ(p.actuator_gain, 0.8);
  EXPECT_EQ(p.drawer_damping, 1.0);
  EXPECT_TRUE(p.ChangesModel());
  const auto changed = p.Changed();
  ASSERT_EQ(changed.size(), 3u);  // in PerturbationKeys() order
  EXPECT_EQ(changed[0].first, "drawer_friction");
  EXPECT_EQ(changed[1].first, "actuator_gain");
  EXPECT_EQ(changed[2].first, "obs_noise");

  const Perturbation q = ParsePerturbation("block_mass=1.5,block_friction=0", "push");
  EXPECT_EQ(q.block_mass, 1.5);
  EXPECT_EQ(q.block_friction, 0.0);
  EXPECT_FALSE(ParsePerturbation("obs_noise=0.05", "nav").ChangesModel());
  EXPECT_EQ(ParsePerturbation("obs_noise=0.05", "coin").obs_noise, 0.05);
  EXPECT_TRUE(Perturbation().Changed().empty());
  const Perturbation r = ParsePerturbation("random_starts=10", "nav");
  EXPECT_EQ(r.random_starts, 10.0);
  EXPECT_FALSE(r.ChangesModel());
}

void ExpectBad(const std::string& spec, const std::string& task, const std::string& needle) {
  try {
    ParsePerturbation(spec, task);
    ADD_FAILURE() << "no error for '" << spec << "' on " << task;
  } catch (const std::runtime_error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(needle), std::string::npos) << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
  }
}

TEST(PerturbationTest, RejectsBadSpecs) {
  ExpectBad("wind=2", "drawer", "unknown key 'wind'");
  ExpectBad("block_mass=2", "drawer", "block_mass does not apply to drawer");
  ExpectBad("drawer_friction=2", "push", "drawer_friction does not apply to push");
  ExpectBad("actuator_gain=2", "nav", "actuator_gain does not apply to nav");
  ExpectBad("drawer_damping=2", "coin", "does not apply to coin");
  ExpectBad("drawer_friction=abc", "drawer", "drawer_friction must be a number, got 'abc'");
  ExpectBad("drawer_friction=2x", "drawer", "must be a number");
  ExpectBad("drawer_friction=nan", "drawer", "must be a number");
  ExpectBad("drawer_friction=inf", "drawer", "must be a number");
  ExpectBad("drawer_friction=-1", "drawer", "drawer_friction must be >= 0");
  ExpectBad("obs_noise=-0.1", "drawer", "obs_noise must be >= 0");
  ExpectBad("block_mass=0", "push", "block_mass must be > 0");
  ExpectBad("random_starts=2.5", "drawer", "random_starts must be a whole number of steps up to 100000, got 2.5");
  ExpectBad("random_starts=1e6", "coin", "random_starts must be a whole number");
  ExpectBad("", "drawer", "expected KEY=VALUE");
  ExpectBad("drawer_friction", "drawer", "expected KEY=VALUE");
  ExpectBad("drawer_friction=", "drawer", "expected KEY=VALUE");
  ExpectBad("=2", "drawer", "expected KEY=VALUE");
  ExpectBad("drawer_friction=2,", "drawer", "after the last ','");
  ExpectBad("drawer_friction=2,drawer_friction=3", "drawer", "given twice");
}

TEST(PerturbationTest, DrawerKeysScaleTheDrawerJointsOnly) {
  auto env = MakeEnv("drawer", {});
  mjModel* m = dynamic_cast<MujocoEnv*>(env.get())->mutable_model();
  const std::vector<double> friction(m->dof_frictionloss, m->dof_frictionloss + m->nv);
  const std::vector<double> damping(m->dof_damping, m->dof_damping + m->nv);
  std::vector<bool> is_drawer(m->nv, false);
  for (int i = 0; i < env->num_options(); ++i) {
    is_drawer[m->jnt_dofadr[mj_name2id(m, mjOBJ_JOINT, ("drawer" + std::to_string(i)).c_str())]] = true;
  }
  ParsePerturbation("drawer_friction=2,drawer_damping=3", "drawer").Apply(m);
  int drawers = 0;
  for (int v = 0; v < m->nv; ++v) {
    if (is_drawer[v]) {
      ++drawers;
      EXPECT_GT(friction[v], 0.0);
      EXPECT_EQ(m->dof_frictionloss[v], 2.0 * friction[v]);
      EXPECT_EQ(m->dof_damping[v], 3.0 * damping[v]);
    } else {
      EXPECT_EQ(m->dof_frictionloss[v], friction[v]);
      EXPECT_EQ(m->dof_damping[v], damping[v]);
    }
  }
  EXPECT_EQ(drawers, env->num_options());
}

TEST(PerturbationTest, ActuatorGainScalesTheServosStiffnessNotTheLiftsGravityBias) {
  auto env = MakeEnv("drawer", {});
  mjModel* m = dynamic_cast<MujocoEnv*>(env.get())->mutable_model();
  const std::vector<double> gain(m->actuator_gainprm, m->actuator_gainprm + m->nu * mjNGAIN);
  const std::vector<double> bias(m->actuator_biasprm, m->actuator_biasprm + m->nu * mjNBIAS);
  ParsePerturbation("actuator_gain=0.5", "drawer").Apply(m);
  for (const char* name : {"lift", "arm", "wrist_yaw", "finger_l", "finger_r"}) {
    const int a = mj_name2id(m, mjOBJ_ACTUATOR, name);
    EXPECT_EQ(m->actuator_gainprm[a * mjNGAIN], 0.5 * gain[a * mjNGAIN]) << name;
    EXPECT_EQ(m->actuator_biasprm[a * mjNBIAS + 1], 0.5 * bias[a * mjNBIAS + 1]) << name;
    EXPECT_EQ(m->actuator_biasprm[a * mjNBIAS], bias[a * mjNBIAS]) << name;  // gravity bias
    EXPECT_EQ(m->actuator_gainprm[a * mjNGAIN], -m->actuator_biasprm[a * mjNBIAS + 1]) << name;
  }
  const int base = mj_name2id(m, mjOBJ_ACTUATOR, "base_x");
  EXPECT_EQ(m->actuator_gainprm[base * mjNGAIN], gain[base * mjNGAIN]);
}

TEST(PerturbationTest, BlockKeysScaleTheBlock) {
  auto env = MakeEnv("push", {});
  mjModel* m = dynamic_cast<MujocoEnv*>(env.get())->mutable_model();
  const int b = mj_name2id(m, mjOBJ_BODY, "block");
  const int g = mj_name2id(m, mjOBJ_GEOM, "block"), t = mj_name2id(m, mjOBJ_GEOM, "table");
  const double mass = m->body_mass[b], inertia = m->body_inertia[3 * b];
  const double world = m->body_subtreemass[0];
  const std::vector<double> friction(m->geom_friction, m->geom_friction + 3 * m->ngeom);
  ParsePerturbation("block_mass=2,block_friction=0.5", "push").Apply(m);
  EXPECT_EQ(m->body_mass[b], 2.0 * mass);
  EXPECT_EQ(m->body_inertia[3 * b], 2.0 * inertia);
  EXPECT_EQ(m->body_subtreemass[b], 2.0 * mass);
  EXPECT_NEAR(m->body_subtreemass[0], world + mass, 1e-12);
  for (int i = 0; i < m->ngeom; ++i) {
    const double f = (i == g || i == t) ? 0.5 : 1.0;
    EXPECT_EQ(m->geom_friction[3 * i], f * friction[3 * i]) << i;
    EXPECT_EQ(m->geom_friction[3 * i + 1], friction[3 * i + 1]) << i;  // torsional unchanged
  }
}

TEST(PerturbationTest, NoiseOnFeaturesOnly) {
  std::vector<float> x(20000, 0.0f);
  x.back() = 1.0f;
  Rng rng(4);
  AddObservationNoise(0.1, 19990, rng, x.data());
  double sum = 0.0, sq = 0.0;
  for (int i = 0; i < 19990; ++i) {
    sum += x[i];
    sq += x[i] * x[i];
  }
  EXPECT_NEAR(sum / 19990, 0.0, 0.005);
  EXPECT_NEAR(std::sqrt(sq / 19990), 0.1, 0.005);
  for (int i = 19990; i < 19999; ++i) EXPECT_EQ(x[i], 0.0f);
  EXPECT_EQ(x.back(), 1.0f);
}

// The noisy wrapper with no noise is the teacher itself; with noise, the flags stay exact.
TEST(PerturbationTest, NoisyTeacherPolicy) {
  auto env = MakeEnv("drawer", {});
  auto teacher = MakeTeacher("drawer", env->num_options());
  TeacherPolicy plain(*teacher);
  NoisyTeacherPolicy silent(*teacher, 0.0);
  EvalOptions opt;
  opt.episodes = 3;
  const EvalResult a = Evaluate(*env, plain, opt);
  const EvalResult b = Evaluate(*env, silent, opt);
  EXPECT_EQ(a.mean_return, b.mean_return);
  EXPECT_EQ(a.env_steps, b.env_steps);

  // A teacher that records what it saw.
  struct Spy : Teacher {
    mutable std::vector<TeacherObs> seen;
    void Act(const TeacherObs& obs, float* action) const override {
      seen.push_back(obs);
      for (int i = 0; i < 4; ++i) action[i] = 0.0f;
    }
  } spy;
  NoisyTeacherPolicy noisy(spy, 0.05);
  env->Reset(1);
  Rng rng(0);
  float action[4];
  noisy.Act(*env, rng, action);
  TeacherObs exact;
  env->TeacherObservation(&exact);
  ASSERT_EQ(spy.seen.size(), 1u);
  const int features = env->teacher_obs_dim() - env->num_options();
  EXPECT_GT((spy.seen[0].x.head(features) - exact.x.head(features)).norm(), 0.01);
  EXPECT_EQ(spy.seen[0].x.tail(env->num_options()), exact.x.tail(env->num_options()));
}

// Mild changes of the dynamics: the teacher still solves drawer and push.
struct Mild {
  const char* task;
  const char* spec;
};
void PrintTo(const Mild& m, std::ostream* os) { *os << m.task << " " << m.spec; }
class MildPerturbationTest : public ::testing::TestWithParam<Mild> {};

TEST_P(MildPerturbationTest, TeacherStillSucceeds) {
  const Mild c = GetParam();
  auto env = MakeEnv(c.task, {});
  ParsePerturbation(c.spec, c.task).Apply(dynamic_cast<MujocoEnv*>(env.get())->mutable_model());
  auto teacher = MakeTeacher(c.task, env->num_options());
  TeacherPolicy policy(*teacher);
  EvalOptions opt;
  opt.episodes = 20;
  opt.seed = 7;
  EXPECT_GE(Evaluate(*env, policy, opt).success_rate, 0.9) << c.task << " " << c.spec;
}

INSTANTIATE_TEST_SUITE_P(Specs, MildPerturbationTest,
                         ::testing::Values(Mild{"drawer", "drawer_friction=1.5"},
                                           Mild{"drawer", "actuator_gain=0.8"},
                                           Mild{"push", "block_mass=1.5"}),
                         [](const ::testing::TestParamInfo<Mild>& info) {
                           std::string name = std::string(info.param.task) + "_" + info.param.spec;
                           for (char& ch : name) {
                             if (!std::isalnum(static_cast<unsigned char>(ch))) ch = '_';
                           }
                           return name;
                         });

}  // namespace
}  // namespace critiq
