// BC, DAgger and CritiQ: named phases over one run's data, student and discriminator. The
// discriminator and the critical-state test are in discriminator.h, the rollout loop in rollout.h.
#include "imitation/imitation.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <sstream>
#include <stdexcept>

#include "core/stop_signal.h"
#include "eval/rollout.h"
#include "imitation/discriminator.h"
#include "io/binary_io.h"
#include "io/critiq_dataset.h"
#include "io/snapshot_io.h"
#include "nn/optim.h"
#include "run/run_folder.h"
#include "run/run_io.h"
#include "tasks.h"

namespace critiq {

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// The checkpoint (DIR/checkpoint.bin, a framed file of binary_io.h): the config, then all an
// iteration boundary needs to continue bit for bit (Save/Load below), then an end marker.
constexpr Magic kCkptMagic = {'C', 'R', 'Q', 'I', 'M', 'C', 'K', '\1'};
constexpr Magic kCkptEnd = {'C', 'R', 'Q', 'I', 'E', 'N', 'D', '\1'};
constexpr uint32_t kCkptVersion = kImitationCheckpointVersion;
// label_baseline_steps: the most one pair may weigh against a pair of average steps to go
// (AWR's clip).
constexpr float kMaxLabelWeight = 20.f;

// Column-major growing store of (student observation, teacher action) pairs, the files of
// critiq_dataset.h. Each pair records the iteration that added it (0: the demonstrations) and,
// for a pair of a teacher rollout, the teacher's steps from it to the rollout's end (0 for a
// single label); with save_states, the simulator state at each pair of a successful rollout.
struct Dataset : CritiqDataset {
  int32_t current_iteration = 0;
  void Add(const float* s, const float* a) {
    obs.insert(obs.end(), s, s + obs_dim);
    act.insert(act.end(), a, a + act_dim);
    iteration.push_back(current_iteration);
    steps_to_go.push_back(0);
  }
  // The pairs from `first` on are one teacher rollout's, in step order, to its end.
  void EndRollout(int64_t first) {
    for (int64_t i = first; i < size(); ++i) steps_to_go[i] = static_cast<int32_t>(size() - 1 - i);
  }
  // The states of the pairs from `first` on, one per pair.
  void AddStates(int64_t first, std::vector<EnvSnapshot>* s) {
    for (size_t k = 0; k < s->size(); ++k) {
      states.push_back(std::move((*s)[k]));
      state_pair.push_back(first + static_cast<int64_t>(k));
    }
  }
  void Put(BinaryWriter& w) const {
    w.PutVec(obs);
    w.PutVec(act);
    w.PutVec(iteration);
    w.PutVec(steps_to_go);
    if (!keep_states) return;
    w.Put(static_cast<uint64_t>(states.size()));
    for (const EnvSnapshot& st : states) PutSnapshot(w, st);
    w.PutVec(state_pair);
  }
  void Get(BinaryReader& r) {
    r.GetVec(&obs, 1ull << 34);
    r.GetVec(&act, 1ull << 34);
    r.GetVec(&iteration, 1ull << 32);
    r.GetVec(&steps_to_go, 1ull << 32);
    if (obs.size() % obs_dim != 0 || act.size() != static_cast<size_t>(size()) * act_dim ||
        iteration.size() != static_cast<size_t>(size()) || steps_to_go.size() != iteration.size()) {
      r.Fail("dataset shape (" + std::to_string(obs.size()) + " observation, " + std::to_string(act.size()) +
             " action, " + std::to_string(iteration.size()) + " iteration and " +
             std::to_string(steps_to_go.size()) + " steps-to-go values)");
    }
    if (!keep_states) return;
    const auto n = r.Get<uint64_t>();
    if (n > static_cast<uint64_t>(size())) r.Fail("saved states (" + std::to_string(n) + " for " + std::to_string(size()) + " pairs)");
    states.resize(n);
    for (EnvSnapshot& st : states) GetSnapshot(r, &st);
    r.GetVec(&state_pair, 1ull << 32);
    if (state_pair.size() != states.size()) r.Fail("saved states' pairs");
  }
  ConstMap Obs() const { return {obs.data(), obs_dim, size()}; }
  ConstMap Act() const { return {act.data(), act_dim, size()}; }
};

// A student step kept for later queries: its two views and the action it took.
struct Visit {
  Eigen::VectorXf student, teacher;
  Eigen::VectorXf action;
};

void Gather(const ConstMap& src, const std::vector<int>& idx, Eigen::MatrixXf* out) {
  out->resize(src.rows(), idx.size());
  for (size_t k = 0; k < idx.size(); ++k) out->col(k) = src.col(idx[k]);
}

// Column k of a per-sample gradient times weight[idx[k]] over the batch's mean weight (a batch
// whose weights are all 0 is left as it is).
void WeightColumns(const std::vector<float>& weight, const std::vector<int>& idx, Eigen::MatrixXf* d) {
  double sum = 0.0;
  for (int i : idx) sum += weight[i];
  if (sum <= 0.0) return;
  const float scale = static_cast<float>(idx.size() / sum);
  for (size_t k = 0; k < idx.size(); ++k) d->col(k) *= weight[idx[k]] * scale;
}

class ImitationRun {
 public:
  ImitationRun(const ImitationConfig& c, const std::string& out_dir, const RunOptions& run)
      : c_(c), out_dir_(out_dir), run_(run),
        folder_(out_dir, run, c.task, NameOf(c.method), c.seed, ImitationColumns(),
                static_cast<uint64_t>(c.iterations) + 1),
        rng_(c.seed) {
    EnvOptions eo;
    eo.options = c.options;
    eo.models_dir = c.models_dir;
    env_ = MakeEnv(c.task, eo);
    eval_env_ = MakeEnv(c.task, eo);
    teacher_ = MakeTeacher(c.task, env_->num_options());
    env_->set_horizon(c.horizon > 0 ? c.horizon : env_->eval_horizon());
    obs_dim_ = env_->student_obs_dim();
    act_dim_ = env_->action_dim();
    data_ = Dataset{};
    data_.obs_dim = obs_dim_;
    data_.act_dim = act_dim_;
    data_.keep_states = c.save_states;
    data_.num_options = env_->num_options();
    a_.resize(act_dim_);
    a_teacher_.resize(act_dim_);
    val_seed_ = Rng::Stream(c.seed, 0x5EED).Next();
  }

  int iterations() const { return c_.method == ImitationMethod::kBc ? 0 : c_.iterations; }

  // A new run: config.json and metrics.csv; no earlier run's checkpoint (--overwrite) stays.
  void Start() {
    folder_.Start(ToJson(c_));
  }

  // A resumed run: its state from the checkpoint, metrics.csv rewritten with its rows. Returns
  // the last iteration done.
  int Resume(const std::string& payload) {
    Load(payload, folder_.checkpoint_path());
    folder_.Resume(res_.rows);
    Log("resumed after iteration %d/%d", res_.rows.back().iteration, iterations());
    return res_.rows.back().iteration;
  }

  // After iteration `it`: a checkpoint (they are small, so after every iteration but the last),
  // unless checkpoints are off. Then RunStopped when the run is to stop here (a stop request,
  // the hook).
  void CheckpointPhase(int it) {
    if (!folder_.has_dir() || it == iterations() || run_.checkpoint_every_s < 0.0) return;
    folder_.WriteCheckpoint(kCkptMagic, kCkptVersion, Save());
    folder_.ThrowIfStopAfterCheckpoint();
  }

  // What TrainImitation returns for a run that stopped (its last checkpoint, if any, is on disk).
  ImitationResult Stopped() {
    ImitationResult r;
    r.config = c_;
    r.stopped = true;
    r.stop_signal = StopSignal();
    r.rows = res_.rows;
    r.checkpointed = folder_.has_checkpoint();
    folder_.MarkStopped();
    Log("stopped %s", r.checkpointed ? "(its last iteration's checkpoint continues it)" : "before its first checkpoint");
    return r;
  }

  void BeginIteration(int it) { data_.current_iteration = it; }

  // live.bin's counters: the fraction of iterations done, steps, queries (as teacher steps).
  void UpdateLive(bool last_success) {
    LiveCounters lc;
    lc.fraction = static_cast<double>(res_.rows.size()) / (c_.iterations + 1.0);
    lc.env_steps = static_cast<double>(env_steps_);
    lc.teacher_env_steps = static_cast<double>(queries_);
    lc.episodes = static_cast<double>(live_episodes_);
    lc.wall_time_s = elapsed_s_ + Since(t_start_);
    lc.recent_success = last_success ? 1.0 : 0.0;
    folder_.SetCounters(lc);
  }

  // Teacher demonstrations from the task's initial states, then the student and G (in this
  // order, from the run's generator) and the BC fit: iteration 0.
  void Demonstrations() {
    auto t0 = Clock::now();
    for (int k = 0; k < c_.demos; ++k) {
      CheckStop();
      env_->Reset(NextEpisodeSeed());
      TeacherRolloutLabelled();
    }
    ImitationRow row;
    row.time_rollout_s = Since(t0);
    res_.student.norm = Normalizer::Fit(data_.Obs(), env_->num_options());
    BuildNets(rng_);
    t0 = Clock::now();
    row.loss_imitation = TrainStudent(c_.bc_steps, /*adversarial=*/false, /*welsch_scale=*/0.f, /*discount=*/1.f);
    row.time_train_s = Since(t0);
    FinishRow(row);
  }

  // The student from the task's initial states (DAgger: the teacher acts with chance beta).
  void StudentRollouts(ImitationRow* row) {
    const auto t0 = Clock::now();
    MlpStudentPolicy policy(Acting());
    const bool mix = c_.method == ImitationMethod::kDagger && c_.beta > 0.0;
    const bool keep_snapshots = c_.method == ImitationMethod::kCritiq && c_.query == CritiqQuery::kRollout;
    episodes_.assign(c_.rollouts, {});
    snapshots_.assign(c_.rollouts, {});
    StudentObs sobs;
    TeacherObs tobs;
    int successes = 0;
    for (int e = 0; e < c_.rollouts; ++e) {
      CheckStop();
      env_->Reset(NextEpisodeSeed());
      const StepResult sr = Rollout(
          *env_, a_.data(),
          [&](const Env& env, float* action) {
            Visit v;
            env.StudentObservation(&sobs);
            env.TeacherObservation(&tobs);
            v.student = sobs.x;
            v.teacher = tobs.x;
            if (keep_snapshots) {
              snapshots_[e].emplace_back();
              env.Save(&snapshots_[e].back());
            }
            policy.ActStudent(sobs, rng_, action);
            v.action = Eigen::Map<Eigen::VectorXf>(action, act_dim_);
            episodes_[e].push_back(std::move(v));
            if (mix && rng_.Uniform() < c_.beta) teacher_->Act(tobs, action);
          },
          [&](const Env&, const float*, const StepResult&) { ++env_steps_; });
      successes += sr.success ? 1 : 0;
      ++live_episodes_;
      UpdateLive(sr.success);
    }
    row->train_success = static_cast<double>(successes) / c_.rollouts;
    row->time_rollout_s = Since(t0);
    int64_t visits = 0;
    for (const auto& ep : episodes_) visits += ep.size();
    student_states_.resize(obs_dim_, visits);
    int64_t k = 0;
    for (const auto& ep : episodes_) {
      for (const auto& v : ep) res_.student.norm.Apply(v.student.data(), student_states_.col(k++).data());
    }
  }

  // DAgger: every visited state gets the teacher's label.
  void QueryEveryState(ImitationRow* row) {
    const auto t0 = Clock::now();
    TeacherObs tobs;
    for (const auto& ep : episodes_) {
      CheckStop();
      for (const auto& v : ep) {
        tobs.x = v.teacher;
        teacher_->Act(tobs, a_teacher_.data());
        data_.Add(v.student.data(), a_teacher_.data());
        ++queries_;
      }
    }
    row->time_query_s = Since(t0);
  }

  // CritiQ: G learns teacher pairs against this iteration's student pairs; the teacher labels
  // the critical states (query "state") or rolls out from the first critical state whose next
  // state leaves the data (query "rollout").
  void QueryCriticalStates(ImitationRow* row) {
    const auto td = Clock::now();
    const Eigen::MatrixXf norm_obs = res_.student.norm.Apply(data_.Obs());
    const ConstMap nobs(norm_obs.data(), obs_dim_, data_.size());
    const int64_t visits = student_states_.cols();
    Eigen::MatrixXf student_actions(act_dim_, visits);
    int64_t k = 0;
    for (const auto& ep : episodes_) {
      for (const auto& v : ep) student_actions.col(k++) = v.action;
    }
    const ConstMap ss(student_states_.data(), obs_dim_, visits);
    const ConstMap sa(student_actions.data(), act_dim_, visits);
    row->loss_discriminator = disc_->Train(nobs, data_.Act(), ss, sa, c_.disc_steps, c_.batch, rng_);
    Eigen::MatrixXf z(obs_dim_ + act_dim_, visits);
    z.topRows(obs_dim_) = ss;
    z.bottomRows(act_dim_) = sa;
    const Eigen::MatrixXf g_student = disc_->Score(z);
    row->disc_student_mean = g_student.mean();
    {
      const int n = static_cast<int>(std::min<int64_t>(4096, data_.size()));
      SampleIndices(rng_, data_.size(), n, &idx_);
      const ConstMap acts = data_.Act();
      Eigen::MatrixXf zt(obs_dim_ + act_dim_, n);
      for (int i = 0; i < n; ++i) {
        zt.col(i).head(obs_dim_) = nobs.col(idx_[i]);
        zt.col(i).tail(act_dim_) = acts.col(idx_[i]);
      }
      row->disc_teacher_mean = disc_->MeanScore(zt);
    }
    row->time_train_s += Since(td);

    const auto t0 = Clock::now();
    TeacherObs tobs;
    int64_t first = 0;
    for (size_t e = 0; e < episodes_.size(); ++e) {
      CheckStop();
      const auto& ep = episodes_[e];
      const int n = static_cast<int>(ep.size());
      const std::vector<int> critical = CriticalSteps(g_student.data() + first, n, c_.kappa);
      row->critical_states += static_cast<int>(critical.size());
      if (c_.query == CritiqQuery::kState) {
        for (int t : critical) {
          tobs.x = ep[t].teacher;
          teacher_->Act(tobs, a_teacher_.data());
          data_.Add(ep[t].student.data(), a_teacher_.data());
          ++queries_;
        }
      } else {
        const ConstMap episode(student_states_.data() + first * obs_dim_, obs_dim_, n);
        for (int start : RolloutStarts(critical, episode, nobs, c_.support_radius, c_.query_starts)) {
          env_->Restore(snapshots_[e][start]);
          TeacherRolloutLabelled();
        }
      }
      first += n;
    }
    row->time_query_s = Since(t0);
  }

  void Train(ImitationRow* row) {
    const auto t0 = Clock::now();
    if (c_.retrain) {
      res_.student.net.Init(rng_);
      adam_ = std::make_unique<Adam>(res_.student.net, adam_cfg_);
    }
    // Welsch's loss only from a student already fitted (from random weights every label is far,
    // so a re-initialised student, --retrain, fits the squared error).
    row->loss_imitation = TrainStudent(c_.retrain ? c_.bc_steps : c_.train_steps,
                                       c_.method == ImitationMethod::kCritiq, c_.retrain ? 0.f : c_.welsch_scale,
                                       c_.label_discount);
    row->time_train_s += Since(t0);
  }

  // Validation, the best iterate, metrics.csv, progress.json and the log line.
  void FinishRow(ImitationRow& row) {
    const auto te = Clock::now();
    const StudentNet& acting = Acting();
    {
      MlpStudentPolicy policy(acting);
      EvalOptions eo;
      eo.episodes = c_.val_episodes;
      eo.seed = val_seed_;
      const EvalResult v = Evaluate(*eval_env_, policy, eo);
      row.val_success = v.success_rate;
      row.val_exploration_level = v.exploration_level;
    }
    row.time_eval_s = Since(te);
    row.wall_time_s = elapsed_s_ + Since(t_start_);
    row.env_steps = env_steps_;
    row.teacher_queries = queries_;
    row.dataset_size = data_.size();
    if (row.val_success >= best_val_) {  // ties go to the later iterate (more data)
      best_val_ = row.val_success;
      best_params_ = acting.net.GetParams();
      res_.best_iteration = row.iteration;
    }
    KeepCandidate(row, acting);
    res_.rows.push_back(row);
    folder_.AddRow(row, {{"iteration", row.iteration},
                         {"iterations", iterations()},
                         {"fraction", (row.iteration + 1.0) / (iterations() + 2.0)},
                         {"wall_time_s", row.wall_time_s},
                         {"val_success", row.val_success}});
    UpdateLive(row.train_success > 0.5);
    Log("iter %d/%d: val success %.2f, exploration %d, data %lld, queries %lld, critical %d, loss %.4f, "
        "G teacher/student %.2f/%.2f, %.0f s",
        row.iteration, iterations(), row.val_success, row.val_exploration_level,
        static_cast<long long>(row.dataset_size), static_cast<long long>(row.teacher_queries), row.critical_states,
        row.loss_imitation, row.disc_teacher_mean, row.disc_student_mean, row.wall_time_s);
  }

  // select_top > 0: the candidates on fresh episodes (their own seed, neither validation's nor
  // the test's); the most successful over validation and these episodes together becomes the
  // best iterate, ties to the later iterate. The candidates' figures go to final.json.
  nlohmann::json SelectAmongCandidates() {
    nlohmann::json out = nlohmann::json::array();
    if (top_.empty()) return out;
    const auto t0 = Clock::now();
    StudentNet s = res_.student;
    EvalOptions eo;
    eo.episodes = c_.select_episodes;
    eo.seed = Rng::Stream(c_.seed, 0x5E1EC7).Next();
    double best = -1.0;
    for (const Candidate& cand : top_) {
      s.net.SetParams(cand.params);
      MlpStudentPolicy policy(s);
      const EvalResult e = Evaluate(*eval_env_, policy, eo);
      const double val = ValSuccess(cand);
      const double successes = val * c_.val_episodes + e.success_rate * c_.select_episodes;
      const double rate = successes / (c_.val_episodes + c_.select_episodes);
      out.push_back({{"iteration", cand.iteration}, {"val_success", val},
                     {"select_success", e.success_rate}, {"success", rate}});
      if (rate > best || (rate == best && cand.iteration > res_.best_iteration)) {
        best = rate;
        best_params_ = cand.params;
        res_.best_iteration = cand.iteration;
      }
    }
    Log("selection: iteration %d of %zu candidates (%.2f over %d episodes), %.0f s", res_.best_iteration,
        top_.size(), best, c_.val_episodes + c_.select_episodes, Since(t0));
    return out;
  }

  // The best iterate on the test episodes; final.json and policy.bin.
  ImitationResult Finish() {
    res_.config = c_;
    const nlohmann::json selection = SelectAmongCandidates();
    StudentNet& s = res_.student;
    s.net.SetParams(best_params_);
    res_.teacher_queries = queries_;
    res_.dataset_size = data_.size();
    MlpStudentPolicy policy(s);
    EvalOptions test;
    test.episodes = c_.eval_episodes;
    test.seed = c_.eval_seed;
    res_.test = Evaluate(*eval_env_, policy, test);
    if (!out_dir_.empty()) {
      // The weights the run's label weighting gives its whole dataset (a head start's BC term
      // can draw by them: retry_train --bc-label-weights), from the generator's state after the
      // last iteration, so a resumed run writes the same ones; nothing random comes after.
      if (c_.label_discount < 1.f && data_.size() > 0) {
        const Eigen::MatrixXf norm_obs = s.norm.Apply(data_.Obs());
        data_.label_weight = LabelWeights(ConstMap(norm_obs.data(), obs_dim_, data_.size()), c_.label_discount);
      }
      nlohmann::json j = FinalJson(c_.task, NameOf(c_.method), c_.seed, c_.eval_seed, env_->num_options(), res_.test);
      j["method"] = NameOf(c_.method);
      j["best_iteration"] = res_.best_iteration;
      if (!selection.empty()) j["selection"] = selection;
      j["teacher_queries"] = res_.teacher_queries;
      j["dataset_size"] = res_.dataset_size;
      j["train_env_steps"] = env_steps_;
      j["train_wall_time_s"] = elapsed_s_ + Since(t_start_);
      data_.Write(out_dir_ + "/dataset");
      folder_.Finish(s, j);
    }
    return res_;
  }

 private:
  // select_top's candidates: the best iterates on validation, best first (ties: later first).
  struct Candidate {
    int32_t iteration = 0;
    std::vector<float> params;
  };
  double ValSuccess(const Candidate& k) const { return res_.rows[k.iteration].val_success; }

  // Before `row` joins res_.rows (every earlier iteration's row is there, at its index).
  void KeepCandidate(const ImitationRow& row, const StudentNet& acting) {
    if (c_.select_top == 0) return;
    auto at = std::find_if(top_.begin(), top_.end(),
                           [&](const Candidate& k) { return row.val_success >= ValSuccess(k); });
    top_.insert(at, Candidate{row.iteration, acting.net.GetParams()});
    if (static_cast<int>(top_.size()) > c_.select_top) top_.pop_back();
  }

  // The student and G, in this order from `rng` (a resumed run loads their weights over them).
  void BuildNets(Rng& rng) {
    StudentNet& s = res_.student;
    s.task = c_.task;
    s.num_options = env_->num_options();
    std::vector<int> sizes = {obs_dim_};
    sizes.insert(sizes.end(), c_.hidden.begin(), c_.hidden.end());
    sizes.push_back(act_dim_);
    s.net = Mlp(sizes, c_.activation, Activation::kTanh, rng);
    adam_cfg_.lr = c_.lr;
    adam_ = std::make_unique<Adam>(s.net, adam_cfg_);
    disc_.emplace(obs_dim_, act_dim_, c_.disc_hidden, c_.disc_lr, rng);
    average_ = c_.ema > 0.f ? s.net.GetParams() : std::vector<float>();
  }

  // The student that acts (rollouts, validation, the saved policy): the weight average when
  // ema > 0, else the trained weights themselves.
  const StudentNet& Acting() {
    if (c_.ema <= 0.f) return res_.student;
    acting_ = res_.student;
    acting_.net.SetParams(average_);
    return acting_;
  }

  // average += (1 - ema) (weights - average), after every gradient step.
  void UpdateAverage() {
    const float w = 1.f - c_.ema;
    Mlp& net = res_.student.net;
    float* avg = average_.data();
    for (int b = 0; b < net.num_param_blocks(); ++b) {
      const ParamBlock block = net.param_block(b);
      for (int64_t i = 0; i < block.size; ++i) avg[i] += w * (block.param[i] - avg[i]);
      avg += block.size;
    }
  }

  // A stop request goes back to the last iteration's checkpoint, which is on disk already.
  void CheckStop() const { folder_.ThrowIfStopDue(env_steps_); }

  // The state at an iteration boundary. What is rebuilt each iteration (the rollouts, their
  // snapshots and states) is not kept; the environments are reset at every episode's start.
  std::string Save() const {
    std::ostringstream out(std::ios::binary);
    BinaryWriter w(out);
    w.PutString(ToJson(c_).dump());
    w.Put(rng_.GetState());
    w.Put(episode_counter_);
    w.Put(env_steps_);
    w.Put(queries_);
    w.Put(live_episodes_);
    w.Put(elapsed_s_ + Since(t_start_));
    data_.Put(w);
    res_.student.norm.Put(w);
    res_.student.net.SaveTo(out);
    adam_->SaveTo(out);
    disc_->SaveTo(out);
    w.PutVec(best_params_);
    w.PutVec(average_);
    w.Put(best_val_);
    w.Put(static_cast<int32_t>(res_.best_iteration));
    w.Put(static_cast<int32_t>(top_.size()));
    for (const Candidate& k : top_) {
      w.Put(k.iteration);
      w.PutVec(k.params);
    }
    w.PutVec(res_.rows);
    w.PutMagic(kCkptEnd);
    w.Check("the checkpoint");
    return out.str();
  }

  void Load(const std::string& payload, const std::string& source) {
    std::istringstream in(payload, std::ios::binary);
    BinaryReader r = CheckpointPayloadReader(in, source);
    r.set_truncated_message("unexpected end");
    r.GetString(1 << 20);  // the config, read before this run was built
    rng_.SetState(r.Get<Rng::State>());
    episode_counter_ = r.Get<uint64_t>();
    env_steps_ = r.Get<int64_t>();
    queries_ = r.Get<int64_t>();
    live_episodes_ = r.Get<int64_t>();
    elapsed_s_ = r.Get<double>();
    data_.Get(r);
    res_.student.norm.Get(r, obs_dim_);
    Rng scratch(0);
    BuildNets(scratch);
    res_.student.net.LoadWeightsFrom(in, source);
    adam_->LoadFrom(in, source);
    disc_->LoadFrom(in, source);
    r.GetVec(&best_params_, 1ull << 32);
    r.GetVec(&average_, 1ull << 32);
    best_val_ = r.Get<double>();
    res_.best_iteration = r.Get<int32_t>();
    const int32_t candidates = r.Get<int32_t>();
    if (candidates < 0 || candidates > c_.select_top) r.Fail("candidates (" + std::to_string(candidates) + ")");
    top_.assign(candidates, Candidate{});
    for (Candidate& k : top_) {
      k.iteration = r.Get<int32_t>();
      r.GetVec(&k.params, 1ull << 32);
      if (k.params.size() != best_params_.size()) r.Fail("candidate size");
    }
    r.GetVec(&res_.rows, 1 << 20);
    r.ExpectEnd(kCkptEnd);
    if (best_params_.size() != static_cast<size_t>(res_.student.net.NumParams())) r.Fail("best student size");
    if (average_.size() != (c_.ema > 0.f ? best_params_.size() : 0)) r.Fail("weight average size");
    if (res_.rows.empty() || res_.rows.back().iteration >= iterations() ||
        res_.rows.back().iteration != static_cast<int>(res_.rows.size()) - 1) {
      r.Fail("iteration rows (" + std::to_string(res_.rows.size()) + " for " + std::to_string(iterations()) +
             " iterations)");
    }
    for (const Candidate& k : top_) {
      if (k.iteration < 0 || k.iteration >= static_cast<int>(res_.rows.size())) r.Fail("candidate iteration");
    }
    data_.current_iteration = res_.rows.back().iteration;
  }

  template <typename... Args>
  void Log(const char* fmt, Args... args) const {
    folder_.Log(fmt, args...);
  }

  // Training episodes draw their seeds from one stream.
  uint64_t NextEpisodeSeed() { return Rng::Stream(c_.seed, 0x7000000 + episode_counter_++).Next(); }

  // The teacher from the env's state to the episode's end, every step labelled with its action
  // (the executed one perturbed by demo_noise, DART; the label clean).
  void TeacherRolloutLabelled() {
    StudentObs sobs;
    TeacherObs tobs;
    const int64_t first = data_.size();
    std::vector<EnvSnapshot> states;  // save_states: one per pair
    const StepResult end = Rollout(
        *env_, a_teacher_.data(),
        [&](const Env& env, float* action) {
          env.StudentObservation(&sobs);
          env.TeacherObservation(&tobs);
          if (data_.keep_states) {
            states.emplace_back();
            env.Save(&states.back());
          }
          teacher_->Act(tobs, action);
          data_.Add(sobs.x.data(), action);
          ++queries_;
          if (c_.demo_noise > 0.f) {
            for (int i = 0; i < act_dim_; ++i) {
              action[i] = std::clamp(action[i] + c_.demo_noise * static_cast<float>(rng_.Normal()), -1.f, 1.f);
            }
          }
        },
        [&](const Env&, const float*, const StepResult&) { ++env_steps_; });
    data_.EndRollout(first);
    if (data_.keep_states && end.success) data_.AddStates(first, &states);
  }

  // Each pair's discount^(its steps to go), or with label_baseline_steps > 0 discount^(its steps
  // to go - MeanStepsToGo at its observation), at most kMaxLabelWeight.
  std::vector<float> LabelWeights(const ConstMap& nobs, float discount) {
    std::vector<float> weight(data_.size());
    std::vector<float> baseline;
    if (c_.label_baseline_steps > 0) baseline = MeanStepsToGo(nobs);
    for (int64_t i = 0; i < data_.size(); ++i) {
      const float to_go = static_cast<float>(data_.steps_to_go[i]);
      weight[i] = baseline.empty() ? std::pow(discount, to_go)
                                   : std::min(kMaxLabelWeight, std::pow(discount, to_go - baseline[i]));
    }
    return weight;
  }

  // The mean steps to go at each pair's observation: a 64 x 64 ReLU net (from fresh weights, its
  // own generator seeded from the run's) regressed on the data's steps to go for
  // label_baseline_steps Adam steps, then evaluated on every pair.
  std::vector<float> MeanStepsToGo(const ConstMap& nobs) {
    Rng rng(rng_.Next());
    const int64_t n = data_.size();
    double total = 0.0;
    for (int32_t t : data_.steps_to_go) total += t;
    const float scale = static_cast<float>(std::max(1.0, total / n));  // targets of order 1
    Mlp net({obs_dim_, 64, 64, 1}, Activation::kRelu, Activation::kNone, rng);
    Adam adam(net, adam_cfg_);
    const int batch = static_cast<int>(std::min<int64_t>(c_.batch, n));
    Eigen::MatrixXf target(1, batch), d;
    for (int step = 0; step < c_.label_baseline_steps; ++step) {
      if (step % 64 == 0) CheckStop();
      SampleIndices(rng, n, batch, &idx_);
      Gather(nobs, idx_, &xb_);
      for (int k = 0; k < batch; ++k) target(0, k) = data_.steps_to_go[idx_[k]] / scale;
      net.ZeroGrad();
      MseLoss(net.Forward(xb_), target, &d);
      net.BackwardParams(d);
      adam.Step(net);
    }
    std::vector<float> mean(n);
    for (int64_t first = 0; first < n; first += 4096) {
      const int64_t m = std::min<int64_t>(4096, n - first);
      const Eigen::MatrixXf& pred = net.Forward(nobs.middleCols(first, m));
      for (int64_t k = 0; k < m; ++k) mean[first + k] = scale * pred(0, k);
    }
    return mean;
  }

  // The imitation loss on the aggregated data (Welsch's at welsch_scale > 0, else the MSE), each
  // pair weighted by LabelWeights over the batch's mean weight when discount < 1;
  // CritiQ adds -lambda * E_student[G(s, pi(s))]. Returns the loss floor: the MSE over (up to
  // 4096 of) the data after training.
  double TrainStudent(int steps, bool adversarial, float welsch_scale, float discount) {
    StudentNet& s = res_.student;
    const Eigen::MatrixXf norm_obs = s.norm.Apply(data_.Obs());
    const ConstMap nobs(norm_obs.data(), obs_dim_, data_.size());
    const ConstMap acts = data_.Act();
    std::vector<float> weight;
    if (discount < 1.f) weight = LabelWeights(nobs, discount);
    const int batch = static_cast<int>(std::min<int64_t>(c_.batch, data_.size()));
    for (int step = 0; step < steps; ++step) {
      if (step % 64 == 0) CheckStop();
      SampleIndices(rng_, data_.size(), batch, &idx_);
      Gather(nobs, idx_, &xb_);
      Gather(acts, idx_, &yb_);
      s.net.ZeroGrad();
      const Eigen::MatrixXf& pred = s.net.Forward(xb_);
      if (welsch_scale > 0.f) {
        WelschLoss(pred, yb_, welsch_scale, &dpred_);
      } else {
        MseLoss(pred, yb_, &dpred_);
      }
      if (!weight.empty()) WeightColumns(weight, idx_, &dpred_);
      s.net.BackwardParams(dpred_);
      if (adversarial && c_.lambda > 0.0f && student_states_.cols() > 0) {
        const ConstMap ss(student_states_.data(), obs_dim_, student_states_.cols());
        SampleIndices(rng_, student_states_.cols(), batch, &sidx_);
        Gather(ss, sidx_, &sb_);
        const Eigen::MatrixXf actions = s.net.Forward(sb_);
        s.net.Backward(disc_->ActionGradient(sb_, actions, c_.lambda));
      }
      adam_->Step(s.net);
      if (c_.ema > 0.f) UpdateAverage();
    }
    const int n = static_cast<int>(std::min<int64_t>(4096, data_.size()));
    SampleIndices(rng_, data_.size(), n, &idx_);
    Gather(nobs, idx_, &xb_);
    Gather(acts, idx_, &yb_);
    // The mean squared error whatever the training loss: the aliasing error the figures compare.
    return static_cast<double>(MseLoss(s.net.Forward(xb_), yb_, &dpred_));
  }

  const ImitationConfig c_;
  const std::string out_dir_;
  const RunOptions run_;
  RunFolder<ImitationRow> folder_;  // the run folder's files, stops and progress lines (run_folder.h)
  const Clock::time_point t_start_ = Clock::now();
  Rng rng_;
  uint64_t episode_counter_ = 0, val_seed_ = 0;
  std::unique_ptr<Env> env_, eval_env_;
  std::unique_ptr<Teacher> teacher_;
  int obs_dim_ = 0, act_dim_ = 0;
  Dataset data_;
  int64_t env_steps_ = 0, queries_ = 0;
  std::vector<float> a_, a_teacher_;
  AdamConfig adam_cfg_;
  std::unique_ptr<Adam> adam_;
  std::optional<Discriminator> disc_;
  std::vector<std::vector<Visit>> episodes_;
  std::vector<std::vector<EnvSnapshot>> snapshots_;
  Eigen::MatrixXf student_states_;  // (obs_dim, visits) normalised, this iteration's rollouts
  Eigen::MatrixXf xb_, yb_, sb_, dpred_;
  std::vector<int> idx_, sidx_;
  std::vector<float> best_params_;
  std::vector<float> average_;  // ema > 0: the weight average, in Mlp::GetParams() order
  StudentNet acting_;           // ema > 0: the student with the average's weights
  double best_val_ = -1.0;
  std::vector<Candidate> top_;
  ImitationResult res_;
  int64_t live_episodes_ = 0;
  double elapsed_s_ = 0.0;  // wall time of earlier processes of this run
};

}  // namespace

std::string ImitationCheckpointPayload(const std::string& path) {
  return ReadFramedFile(path, kCkptMagic, kCkptVersion, "checkpoint");
}

ImitationConfig ImitationConfigFromPayload(const std::string& payload, const std::string& source) {
  return ConfigAtPayloadStart(payload, source, ImitationConfigFromJson);
}

ImitationResult TrainImitation(const ImitationConfig& config, const std::string& out_dir, const RunOptions& run) {
  Validate(run);
  if (run.extend_rounds > 0) throw std::invalid_argument("extend_rounds is ReTRy's (imitation runs have iterations)");
  if (run.save_rounds) throw std::invalid_argument("save_rounds is ReTRy's (imitation runs have iterations)");
  std::optional<RunFolderLock> lock;
  if (!out_dir.empty() && std::filesystem::is_directory(out_dir)) lock.emplace(out_dir);
  std::string payload;
  ImitationConfig c = Resolve(config);
  if (run.resume) {
    if (out_dir.empty()) throw std::invalid_argument("resume needs a run folder");
    payload = ImitationCheckpointPayload(CheckpointPath(out_dir));
    c = ImitationConfigFromPayload(payload, CheckpointPath(out_dir));
    RemoveTemporaryCheckpoints(out_dir);
  }
  Validate(c);
  ImitationRun r(c, out_dir, run);
  try {
    int first = 1;
    if (run.resume) {
      first = r.Resume(payload) + 1;
    } else {
      r.Start();
      r.Demonstrations();
      r.CheckpointPhase(0);
    }
    for (int it = first; it <= r.iterations(); ++it) {
      ImitationRow row;
      row.iteration = it;
      r.BeginIteration(it);
      r.StudentRollouts(&row);
      if (c.method == ImitationMethod::kDagger) r.QueryEveryState(&row);
      if (c.method == ImitationMethod::kCritiq) r.QueryCriticalStates(&row);
      r.Train(&row);
      r.FinishRow(row);
      r.CheckpointPhase(it);
    }
    // The final test checks for a stop too: one there resumes from the last iteration's checkpoint.
    return r.Finish();
  } catch (const RunStopped&) {
    return r.Stopped();
  }
}

}  // namespace critiq
