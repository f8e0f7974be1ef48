// BC, DAgger and CritiQ.
#include "imitation.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <stdexcept>

#include "optim.h"
#include "run_io.h"
#include "tasks.h"

namespace critiq {

nlohmann::json ToJson(const ImitationConfig& c) {
  return {{"task", c.task},
          {"method", c.method},
          {"seed", c.seed},
          {"options", c.options},
          {"models_dir", c.models_dir},
          {"demos", c.demos},
          {"iterations", c.iterations},
          {"rollouts", c.rollouts},
          {"horizon", c.horizon},
          {"beta", c.beta},
          {"kappa", c.kappa},
          {"lambda", c.lambda},
          {"query", c.query},
          {"support_radius", c.support_radius},
          {"hidden", c.hidden},
          {"activation", c.activation},
          {"lr", c.lr},
          {"batch", c.batch},
          {"bc_steps", c.bc_steps},
          {"train_steps", c.train_steps},
          {"retrain", c.retrain},
          {"disc_hidden", c.disc_hidden},
          {"disc_lr", c.disc_lr},
          {"disc_steps", c.disc_steps},
          {"val_episodes", c.val_episodes},
          {"eval_episodes", c.eval_episodes},
          {"eval_seed", c.eval_seed}};
}

void Validate(const ImitationConfig& c) {
  auto fail = [](const std::string& what) { throw std::invalid_argument(what); };
  if (c.method != "bc" && c.method != "dagger" && c.method != "critiq") {
    fail("unknown method '" + c.method + "' (expected bc, dagger, critiq)");
  }
  if (!(c.kappa > 0.0f && c.kappa < 1.0f)) fail("kappa must be in (0, 1), got " + std::to_string(c.kappa));
  if (!(c.lambda >= 0.0f)) fail("lambda must be >= 0");
  if (c.query != "state" && c.query != "rollout") fail("query must be 'state' or 'rollout', got '" + c.query + "'");
  if (c.demos < 1) fail("demos must be >= 1");
  if (c.iterations < 0 || c.rollouts < 1) fail("iterations must be >= 0 and rollouts >= 1");
  if (c.horizon < 0) fail("horizon must be >= 0");
  if (!(c.beta >= 0.0 && c.beta <= 1.0)) fail("beta must be in [0, 1]");
  if (c.batch < 1 || c.bc_steps < 0 || c.train_steps < 0 || c.disc_steps < 0) fail("batch and step counts must be positive");
  if (!(c.lr > 0.0f) || !(c.disc_lr > 0.0f)) fail("learning rates must be > 0");
  if (c.val_episodes < 1 || c.eval_episodes < 1) fail("evaluation episodes must be >= 1");
  for (int h : c.hidden) if (h < 1) fail("hidden sizes must be >= 1");
  for (int h : c.disc_hidden) if (h < 1) fail("disc_hidden sizes must be >= 1");
  ParseActivation(c.activation);
}

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// Column-major growing store of (student observation, action) pairs.
struct Dataset {
  int obs_dim = 0, act_dim = 0;
  std::vector<float> obs, act;
  int64_t size() const { return obs_dim ? static_cast<int64_t>(obs.size()) / obs_dim : 0; }
  void Add(const float* s, const float* a) {
    obs.insert(obs.end(), s, s + obs_dim);
    act.insert(act.end(), a, a + act_dim);
  }
  Eigen::Map<const Eigen::MatrixXf> Obs() const { return {obs.data(), obs_dim, size()}; }
};

// A student step kept for later queries: its observations, the action taken, its snapshot.
struct Visit {
  Eigen::VectorXf student, teacher;
  Eigen::VectorXf action;
};

void Gather(const Eigen::Map<const Eigen::MatrixXf>& src, const std::vector<int>& idx,
            Eigen::MatrixXf* out) {
  out->resize(src.rows(), idx.size());
  for (size_t k = 0; k < idx.size(); ++k) out->col(k) = src.col(idx[k]);
}

void SampleIndices(Rng& rng, int64_t n, int batch, std::vector<int>* idx) {
  idx->resize(batch);
  for (int& i : *idx) i = static_cast<int>(rng.Uniform() * n);
}

float Sigmoid(float x) { return 1.0f / (1.0f + std::exp(-x)); }

void WriteCsvHeader(std::ofstream& csv) {
  csv << "iteration,wall_time_s,env_steps,teacher_queries,dataset_size,critical_states,"
         "train/success,loss/imitation,loss/discriminator,disc/teacher_mean,disc/student_mean,"
         "eval/val_success,eval/val_exploration_level,time/rollout_s,time/query_s,time/train_s,"
         "time/eval_s\n";
}

void WriteCsvRow(std::ofstream& csv, const ImitationRow& r) {
  char buf[512];
  std::snprintf(buf, sizeof(buf),
                "%d,%.3f,%lld,%lld,%lld,%d,%.4f,%.6f,%.6f,%.4f,%.4f,%.4f,%d,%.3f,%.3f,%.3f,%.3f\n",
                r.iteration, r.wall_time_s, static_cast<long long>(r.env_steps),
                static_cast<long long>(r.teacher_queries), static_cast<long long>(r.dataset_size),
                r.critical_states, r.train_success, r.loss_imitation, r.loss_discriminator,
                r.disc_teacher_mean, r.disc_student_mean, r.val_success, r.val_exploration_level,
                r.time_rollout_s, r.time_query_s, r.time_train_s, r.time_eval_s);
  csv << buf;
  csv.flush();
}

}  // namespace

ImitationResult TrainImitation(const ImitationConfig& c, const std::string& out_dir) {
  Validate(c);
  const auto t_start = Clock::now();
  EnvOptions eo;
  eo.options = c.options;
  eo.models_dir = c.models_dir;
  std::unique_ptr<Env> env = MakeEnv(c.task, eo);
  std::unique_ptr<Env> eval_env = MakeEnv(c.task, eo);
  std::unique_ptr<Teacher> teacher = MakeTeacher(c.task, env->num_options());
  env->set_horizon(c.horizon > 0 ? c.horizon : env->eval_horizon());
  const int obs_dim = env->student_obs_dim(), act_dim = env->action_dim();
  const int flags = env->num_options();

  std::ofstream csv;
  if (!out_dir.empty()) {
    WriteJsonAtomic(out_dir + "/config.json", ToJson(c));
    csv.open(out_dir + "/metrics.csv", std::ios::trunc);
    if (!csv) throw std::runtime_error("cannot write '" + out_dir + "/metrics.csv'");
    WriteCsvHeader(csv);
  }

  Rng rng(c.seed);
  uint64_t episode_counter = 0;  // training episodes draw seeds from one stream
  auto next_episode_seed = [&]() { return Rng::Stream(c.seed, 0x7000000 + episode_counter++).Next(); };
  const uint64_t val_seed = Rng::Stream(c.seed, 0x5EED).Next();

  ImitationResult res;
  Dataset data{obs_dim, act_dim, {}, {}};
  int64_t env_steps = 0, queries = 0;
  StudentObs sobs;
  TeacherObs tobs;
  std::vector<float> a(act_dim), a_teacher(act_dim);

  // Teacher rollout from the env's current state to the episode's end, every step labelled.
  auto teacher_rollout = [&]() {
    while (!env->done()) {
      env->StudentObservation(&sobs);
      env->TeacherObservation(&tobs);
      teacher->Act(tobs, a_teacher.data());
      data.Add(sobs.x.data(), a_teacher.data());
      ++queries;
      env->Step(a_teacher.data());
      ++env_steps;
    }
  };

  // 1. Demonstrations and BC.
  auto t0 = Clock::now();
  for (int k = 0; k < c.demos; ++k) {
    env->Reset(next_episode_seed());
    teacher_rollout();
  }
  const double t_demos = Since(t0);
  StudentNet& student = res.student;
  student.task = c.task;
  student.num_options = env->num_options();
  student.norm = Normalizer::Fit(data.Obs(), flags);
  std::vector<int> sizes = {obs_dim};
  sizes.insert(sizes.end(), c.hidden.begin(), c.hidden.end());
  sizes.push_back(act_dim);
  const Activation act = ParseActivation(c.activation);
  student.net = Mlp(sizes, act, Activation::kTanh, rng);
  AdamConfig adam_cfg;
  adam_cfg.lr = c.lr;
  auto adam = std::make_unique<Adam>(student.net, adam_cfg);

  std::vector<int> dsizes = {obs_dim + act_dim};
  dsizes.insert(dsizes.end(), c.disc_hidden.begin(), c.disc_hidden.end());
  dsizes.push_back(1);
  Mlp disc(dsizes, Activation::kRelu, Activation::kNone, rng);
  AdamConfig disc_cfg;
  disc_cfg.lr = c.disc_lr;
  Adam disc_adam(disc, disc_cfg);

  Eigen::MatrixXf xb, yb, sb, dpred, zb, dlogit, labels;
  std::vector<int> idx, sidx;
  Eigen::MatrixXf student_states;  // (obs_dim, n) normalised, this iteration's rollouts

  // Student training: MSE on the aggregated data; CritiQ adds -lambda * E_student[G(s, pi(s))].
  auto train_student = [&](int steps, bool adversarial) {
    const Eigen::MatrixXf norm_obs = student.norm.Apply(data.Obs());
    const Eigen::Map<const Eigen::MatrixXf> nobs(norm_obs.data(), obs_dim, data.size());
    const Eigen::Map<const Eigen::MatrixXf> acts(data.act.data(), act_dim, data.size());
    const int batch = static_cast<int>(std::min<int64_t>(c.batch, data.size()));
    for (int s = 0; s < steps; ++s) {
      SampleIndices(rng, data.size(), batch, &idx);
      Gather(nobs, idx, &xb);
      Gather(acts, idx, &yb);
      student.net.ZeroGrad();
      MseLoss(student.net.Forward(xb), yb, &dpred);
      student.net.BackwardParams(dpred);
      if (adversarial && c.lambda > 0.0f && student_states.cols() > 0) {
        const Eigen::Map<const Eigen::MatrixXf> ss(student_states.data(), obs_dim, student_states.cols());
        SampleIndices(rng, student_states.cols(), batch, &sidx);
        Gather(ss, sidx, &sb);
        const Eigen::MatrixXf& pa = student.net.Forward(sb);
        zb.resize(obs_dim + act_dim, batch);
        zb.topRows(obs_dim) = sb;
        zb.bottomRows(act_dim) = pa;
        const Eigen::MatrixXf& logit = disc.Forward(zb);
        dlogit.resize(1, batch);
        for (int k = 0; k < batch; ++k) {
          const float g = Sigmoid(logit(0, k));
          dlogit(0, k) = -c.lambda * g * (1.0f - g) / batch;
        }
        const Eigen::MatrixXf& dz = disc.Backward(dlogit);
        student.net.Backward(dz.bottomRows(act_dim));
        disc.ZeroGrad();  // G is not trained by the student's loss
      }
      adam->Step(student.net);
    }
    // The loss floor: MSE over (up to 4096 of) the aggregated data after training.
    const int n = static_cast<int>(std::min<int64_t>(4096, data.size()));
    SampleIndices(rng, data.size(), n, &idx);
    Gather(nobs, idx, &xb);
    Gather(acts, idx, &yb);
    return static_cast<double>(MseLoss(student.net.Forward(xb), yb, &dpred));
  };

  auto validate = [&](ImitationRow* row) {
    const auto te = Clock::now();
    MlpStudentPolicy policy(student);
    EvalOptions eo2;
    eo2.episodes = c.val_episodes;
    eo2.seed = val_seed;
    const EvalResult v = Evaluate(*eval_env, policy, eo2);
    row->val_success = v.success_rate;
    row->val_exploration_level = v.exploration_level;
    row->time_eval_s = Since(te);
  };

  std::vector<float> best_params;
  double best_val = -1.0;
  auto finish_row = [&](ImitationRow& row) {
    row.wall_time_s = Since(t_start);
    row.env_steps = env_steps;
    row.teacher_queries = queries;
    row.dataset_size = data.size();
    if (row.val_success >= best_val) {  // ties go to the later iterate (more data)
      best_val = row.val_success;
      best_params = student.net.GetParams();
      res.best_iteration = row.iteration;
    }
    res.rows.push_back(row);
    if (csv.is_open()) {
      WriteCsvRow(csv, row);
      const int total = c.method == "bc" ? 0 : c.iterations;
      WriteJsonAtomic(out_dir + "/progress.json",
                      {{"iteration", row.iteration},
                       {"iterations", total},
                       {"fraction", (row.iteration + 1.0) / (total + 2.0)},
                       {"wall_time_s", row.wall_time_s},
                       {"val_success", row.val_success}});
    }
    if (c.progress) {
      std::fprintf(stderr,
                   "[%s %s seed %llu] iter %d/%d: val success %.2f, exploration %d, data %lld, "
                   "queries %lld, critical %d, loss %.4f, G teacher/student %.2f/%.2f, %.0f s\n",
                   c.task.c_str(), c.method.c_str(), static_cast<unsigned long long>(c.seed),
                   row.iteration, c.method == "bc" ? 0 : c.iterations, row.val_success,
                   row.val_exploration_level, static_cast<long long>(row.dataset_size),
                   static_cast<long long>(row.teacher_queries), row.critical_states,
                   row.loss_imitation, row.disc_teacher_mean, row.disc_student_mean,
                   row.wall_time_s);
    }
  };

  {
    ImitationRow row;
    row.time_rollout_s = t_demos;
    t0 = Clock::now();
    row.loss_imitation = train_student(c.bc_steps, false);
    row.time_train_s = Since(t0);
    validate(&row);
    finish_row(row);
  }

  // 2. Iterations: roll the student out, aggregate teacher labels, retrain.
  const int iterations = c.method == "bc" ? 0 : c.iterations;
  std::vector<std::vector<Visit>> episodes;
  std::vector<std::vector<EnvSnapshot>> snapshots;
  const bool keep_snapshots = c.method == "critiq" && c.query == "rollout";
  for (int it = 1; it <= iterations; ++it) {
    ImitationRow row;
    row.iteration = it;
    t0 = Clock::now();
    MlpStudentPolicy policy(student);
    episodes.assign(c.rollouts, {});
    snapshots.assign(c.rollouts, {});
    int successes = 0;
    for (int e = 0; e < c.rollouts; ++e) {
      env->Reset(next_episode_seed());
      StepResult sr;
      while (!env->done()) {
        Visit v;
        env->StudentObservation(&sobs);
        env->TeacherObservation(&tobs);
        v.student = sobs.x;
        v.teacher = tobs.x;
        if (keep_snapshots) {
          snapshots[e].emplace_back();
          env->Save(&snapshots[e].back());
        }
        policy.ActStudent(sobs, rng, a.data());
        v.action = Eigen::Map<Eigen::VectorXf>(a.data(), act_dim);
        episodes[e].push_back(std::move(v));
        const bool use_teacher = c.method == "dagger" && c.beta > 0.0 && rng.Uniform() < c.beta;
        if (use_teacher) teacher->Act(tobs, a_teacher.data());
        sr = env->Step(use_teacher ? a_teacher.data() : a.data());
        ++env_steps;
      }
      successes += sr.success ? 1 : 0;
    }
    row.train_success = static_cast<double>(successes) / c.rollouts;
    row.time_rollout_s = Since(t0);

    t0 = Clock::now();
    int64_t visits = 0;
    for (const auto& ep : episodes) visits += ep.size();
    student_states.resize(obs_dim, visits);
    {
      int64_t k = 0;
      for (const auto& ep : episodes) {
        for (const auto& v : ep) {
          student.norm.Apply(v.student.data(), student_states.col(k).data());
          ++k;
        }
      }
    }

    if (c.method == "dagger") {
      // Every visited state gets the teacher's label.
      for (const auto& ep : episodes) {
        for (const auto& v : ep) {
          tobs.x = v.teacher;
          teacher->Act(tobs, a_teacher.data());
          data.Add(v.student.data(), a_teacher.data());
          ++queries;
        }
      }
      row.time_query_s = Since(t0);
    } else {
      // The discriminator learns teacher pairs (label 1) against this iteration's student pairs.
      const auto td = Clock::now();
      const Eigen::MatrixXf norm_obs = student.norm.Apply(data.Obs());
      const Eigen::Map<const Eigen::MatrixXf> nobs(norm_obs.data(), obs_dim, data.size());
      const Eigen::Map<const Eigen::MatrixXf> acts(data.act.data(), act_dim, data.size());
      Eigen::MatrixXf student_actions(act_dim, visits);
      {
        int64_t k = 0;
        for (const auto& ep : episodes) {
          for (const auto& v : ep) student_actions.col(k++) = v.action;
        }
      }
      const Eigen::Map<const Eigen::MatrixXf> ss(student_states.data(), obs_dim, visits);
      const Eigen::Map<const Eigen::MatrixXf> sa(student_actions.data(), act_dim, visits);
      const int half = c.batch / 2 > 0 ? c.batch / 2 : 1;
      labels.resize(1, 2 * half);
      labels.leftCols(half).setOnes();
      labels.rightCols(half).setZero();
      double loss_sum = 0.0;
      for (int s = 0; s < c.disc_steps; ++s) {
        zb.resize(obs_dim + act_dim, 2 * half);
        SampleIndices(rng, data.size(), half, &idx);
        SampleIndices(rng, visits, half, &sidx);
        for (int k = 0; k < half; ++k) {
          zb.col(k).head(obs_dim) = nobs.col(idx[k]);
          zb.col(k).tail(act_dim) = acts.col(idx[k]);
          zb.col(half + k).head(obs_dim) = ss.col(sidx[k]);
          zb.col(half + k).tail(act_dim) = sa.col(sidx[k]);
        }
        disc.ZeroGrad();
        loss_sum += BceWithLogitsLoss(disc.Forward(zb), labels, &dlogit);
        disc.BackwardParams(dlogit);
        disc_adam.Step(disc);
      }
      row.loss_discriminator = c.disc_steps > 0 ? loss_sum / c.disc_steps : 0.0;
      // G on every student pair and on (a sample of) the teacher pairs.
      Eigen::MatrixXf z(obs_dim + act_dim, visits);
      z.topRows(obs_dim) = ss;
      z.bottomRows(act_dim) = sa;
      const Eigen::MatrixXf g_student = disc.Forward(z).unaryExpr([](float x) { return Sigmoid(x); });
      row.disc_student_mean = g_student.mean();
      {
        const int n = static_cast<int>(std::min<int64_t>(4096, data.size()));
        SampleIndices(rng, data.size(), n, &idx);
        Eigen::MatrixXf zt(obs_dim + act_dim, n);
        for (int k = 0; k < n; ++k) {
          zt.col(k).head(obs_dim) = nobs.col(idx[k]);
          zt.col(k).tail(act_dim) = acts.col(idx[k]);
        }
        row.disc_teacher_mean = disc.Forward(zt).unaryExpr([](float x) { return Sigmoid(x); }).mean();
      }
      row.time_train_s += Since(td);

      // Critical states: G(s, pi(s)) < kappa.
      t0 = Clock::now();
      int64_t k = 0;
      for (size_t e = 0; e < episodes.size(); ++e) {
        const auto& ep = episodes[e];
        const int64_t first = k;
        int chosen = -1;
        for (size_t t = 0; t < ep.size(); ++t, ++k) {
          if (g_student(0, k) >= c.kappa) continue;
          ++row.critical_states;
          if (c.query == "state") {
            tobs.x = ep[t].teacher;
            teacher->Act(tobs, a_teacher.data());
            data.Add(ep[t].student.data(), a_teacher.data());
            ++queries;
          } else if (chosen < 0 && t + 1 < ep.size()) {
            // Candidate when the next state leaves the dataset's support.
            const Eigen::VectorXf next = student_states.col(first + t + 1);
            const float d2 = (nobs.colwise() - next).colwise().squaredNorm().minCoeff();
            if (d2 > c.support_radius * c.support_radius) chosen = static_cast<int>(t);
          }
        }
        if (chosen >= 0) {
          // The teacher's whole rollout from the chosen critical state to the episode's end.
          env->Restore(snapshots[e][chosen]);
          teacher_rollout();
        }
      }
      row.time_query_s = Since(t0);
    }

    t0 = Clock::now();
    if (c.retrain) {
      student.net.Init(rng);
      adam = std::make_unique<Adam>(student.net, adam_cfg);
    }
    row.loss_imitation =
        train_student(c.retrain ? c.bc_steps : c.train_steps, c.method == "critiq");
    row.time_train_s += Since(t0);
    validate(&row);
    finish_row(row);
  }

  // 3. The best iterate on the test episodes.
  student.net.SetParams(best_params);
  res.teacher_queries = queries;
  res.dataset_size = data.size();
  MlpStudentPolicy policy(student);
  EvalOptions test;
  test.episodes = c.eval_episodes;
  test.seed = c.eval_seed;
  test.progress = false;
  res.test = Evaluate(*eval_env, policy, test);
  if (!out_dir.empty()) {
    nlohmann::json j;
    j["task"] = c.task;
    j["method"] = c.method;
    j["policy"] = c.method;
    j["seed"] = c.seed;
    j["eval_seed"] = c.eval_seed;
    j["options"] = env->num_options();
    j["best_iteration"] = res.best_iteration;
    j["teacher_queries"] = res.teacher_queries;
    j["dataset_size"] = res.dataset_size;
    j["train_env_steps"] = env_steps;
    j["train_wall_time_s"] = Since(t_start);
    j.update(EvalToJson(res.test));
    SaveStudent(out_dir + "/policy.bin", student);
    WriteJsonAtomic(out_dir + "/final.json", j);
    WriteJsonAtomic(out_dir + "/progress.json", {{"fraction", 1.0}, {"done", true}});
  }
  return res;
}

}  // namespace critiq
