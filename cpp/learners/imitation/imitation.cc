// BC, DAgger and CritiQ: named phases over one run's data, student and discriminator. Beside
// it: discriminator.h (G and the critical-state test), student_trainer.h (the networks'
// training), dataset.h (the pairs and the labelled teacher rollout), best_iterate.h (what the
// run returns), imitation_checkpoint.h (its state), run_folder.h (its files), rollout.h.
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
#include "imitation/best_iterate.h"
#include "imitation/dataset.h"
#include "imitation/discriminator.h"
#include "imitation/imitation_checkpoint.h"
#include "imitation/student_trainer.h"
#include "io/binary_io.h"
#include "io/critiq_dataset.h"
#include "io/snapshot_io.h"
#include "nn/optim.h"
#include "policy/learned_teacher.h"
#include "run/run_folder.h"
#include "run/run_io.h"
#include "tasks.h"

namespace critiq {

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }


// A student step kept for later queries: its two views and the action it took.
struct Visit {
  Eigen::VectorXf student, teacher;
  Eigen::VectorXf action;
  Eigen::VectorXf memory;  // disc_input memory: the student's GRU state after reading `student`
};

class ImitationRun {
 public:
  ImitationRun(const ImitationConfig& c, const std::string& out_dir, const RunOptions& run)
      : c_(c), out_dir_(out_dir), run_(run),
        folder_(out_dir, run, c.task, NameOf(c.method), c.seed, ImitationColumns(),
                static_cast<uint64_t>(c.iterations) + 1),
        st_(c.seed) {
    EnvOptions eo;
    eo.options = c.options;
    eo.models_dir = c.models_dir;
    eo.student_flags = HasFlags(c.memory);
    env_ = MakeEnv(c.task, eo);
    eval_env_ = MakeEnv(c.task, eo);
    teacher_ = MakeRunTeacher(c.teacher, c.task, *env_);
    env_->set_horizon(c.horizon > 0 ? c.horizon : env_->eval_horizon());
    obs_dim_ = env_->student_obs_dim();
    act_dim_ = env_->action_dim();
    st_.data = Dataset{};
    st_.data.obs_dim = obs_dim_;
    st_.data.act_dim = act_dim_;
    st_.data.keep_states = c.save_states;
    st_.data.sequences = c.memory == Memory::kGru;
    st_.data.num_options = env_->num_options();
    trainer_ = std::make_unique<StudentTrainer>(c_, obs_dim_, act_dim_, &res_.student, [this] { CheckStop(); });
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
    LoadImitationPayload(payload, folder_.checkpoint_path(), c_, obs_dim_, env_->num_options(), iterations(), &st_,
                         &res_.student, trainer_.get(), &res_.rows);
    folder_.Resume(res_.rows);
    Log("resumed after iteration %d/%d", res_.rows.back().iteration, iterations());
    return res_.rows.back().iteration;
  }

  // After iteration `it`: a checkpoint (they are small, so after every iteration but the last),
  // unless checkpoints are off. Then RunStopped when the run is to stop here (a stop request,
  // the hook).
  void CheckpointPhase(int it) {
    if (!folder_.has_dir() || it == iterations() || run_.checkpoint_every_s < 0.0) return;
    const double elapsed = st_.elapsed_s + Since(t_start_);
    folder_.WriteCheckpoint(kImitationCheckpointMagic, kImitationCheckpointVersion,
                            ImitationPayload(c_, st_, elapsed, res_.student, *trainer_, res_.rows));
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
    Log("stopped %s",
        r.checkpointed ? "(its last iteration's checkpoint continues it)" : "before its first checkpoint");
    return r;
  }

  void BeginIteration(int it) { st_.data.current_iteration = it; }

  // live.bin's counters: the fraction of iterations done, steps, queries (as teacher steps).
  void UpdateLive(bool last_success) {
    LiveCounters lc;
    lc.fraction = static_cast<double>(res_.rows.size()) / (c_.iterations + 1.0);
    lc.env_steps = static_cast<double>(st_.env_steps);
    lc.teacher_env_steps = static_cast<double>(st_.queries);
    lc.episodes = static_cast<double>(st_.live_episodes);
    lc.wall_time_s = st_.elapsed_s + Since(t_start_);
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
      st_.data.BeginSequence();
      TeacherRolloutKept(/*keep_failed=*/true);
    }
    ImitationRow row;
    row.time_rollout_s = Since(t0);
    res_.student.norm = Normalizer::Fit(st_.data.Obs(), env_->student_flags() ? env_->num_options() : 0);
    trainer_->Build(st_.rng, c_.task, env_->num_options());
    t0 = Clock::now();
    row.loss_imitation = trainer_->Train(st_.data, student_states_, c_.bc_steps, /*adversarial=*/false,
                                         /*welsch_scale=*/0.f, /*discount=*/1.f, st_.rng);
    row.time_train_s = Since(t0);
    FinishRow(row);
  }

  // One labelled teacher rollout from the env's current state (LabelTeacherRollout), counted, so
  // that the metrics say how many failed (a learned teacher fails from some states): their labels
  // are the teacher's actions all the same and stay with keep_failed (demonstrations, the
  // threshold gate's queries), the band gate drops them. Returns whether it succeeded.
  bool TeacherRolloutKept(bool keep_failed) {
    const bool ok = LabelTeacherRollout(*env_, *teacher_, c_.demo_noise, st_.rng, &st_.data, &st_.queries,
                                        &st_.env_steps, keep_failed);
    ++st_.teacher_rollouts;
    if (!ok) ++st_.teacher_failed;
    return ok;
  }

  // The student from the task's initial states (DAgger: the teacher acts with chance beta).
  void StudentRollouts(ImitationRow* row) {
    const auto t0 = Clock::now();
    StudentNetPolicy policy(trainer_->Acting());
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
      policy.Reset();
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
            policy.ActStudent(sobs, st_.rng, action);
            v.action = Eigen::Map<Eigen::VectorXf>(action, act_dim_);
            if (disc_memory_) v.memory = policy.state();
            episodes_[e].push_back(std::move(v));
            if (mix && st_.rng.Uniform() < c_.beta) teacher_->Act(tobs, action);
          },
          [&](const Env&, const float*, const StepResult&) { ++st_.env_steps; });
      successes += sr.success ? 1 : 0;
      ++st_.live_episodes;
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
      st_.data.BeginSequence();  // a recurrent student's episode is one sequence
      for (const auto& v : ep) {
        tobs.x = v.teacher;
        teacher_->Act(tobs, a_teacher_.data());
        st_.data.Add(v.student.data(), a_teacher_.data());
        ++st_.queries;
      }
    }
    row->time_query_s = Since(t0);
  }

  // CritiQ: G learns teacher pairs against this iteration's student pairs; the teacher labels
  // the critical states (query "state") or rolls out from the first critical state whose next
  // state leaves the data (query "rollout"). The authors' gate: QueryBand.
  void QueryCriticalStates(ImitationRow* row) {
    if (c_.gate == CritiqGate::kBand) return QueryBand(row);
    const auto td = Clock::now();
    // The teacher's pairs (a recurrent student's history pairs carry no label and are left out);
    // with disc_input memory G reads [observation; the acting student's GRU state] (the support
    // test below reads the observations alone).
    Eigen::MatrixXf norm_obs = res_.student.norm.Apply(st_.data.Obs());
    Eigen::MatrixXf labelled_act, disc_obs;
    if (disc_memory_) {
      const Eigen::MatrixXf h = SequenceStates(trainer_->Acting(), ConstMap(norm_obs.data(), obs_dim_, norm_obs.cols()),
                                               st_.data.sequence_start);
      disc_obs.resize(obs_dim_ + h.rows(), norm_obs.cols());
      disc_obs.topRows(obs_dim_) = norm_obs;
      disc_obs.bottomRows(h.rows()) = h;
    }
    if (st_.data.sequences) {
      const std::vector<int> keep = st_.data.LabelledIndices();
      Eigen::MatrixXf kept;
      Gather(ConstMap(norm_obs.data(), obs_dim_, st_.data.size()), keep, &kept);
      Gather(st_.data.Act(), keep, &labelled_act);
      norm_obs = std::move(kept);
      if (disc_memory_) {
        Gather(ConstMap(disc_obs.data(), disc_obs.rows(), disc_obs.cols()), keep, &kept);
        disc_obs = std::move(kept);
      }
    }
    const ConstMap nobs(norm_obs.data(), obs_dim_, norm_obs.cols());
    const ConstMap teacher_act = st_.data.sequences ? ConstMap(labelled_act.data(), act_dim_, labelled_act.cols())
                                                    : st_.data.Act();
    const int64_t visits = student_states_.cols();
    Eigen::MatrixXf student_actions(act_dim_, visits);
    int64_t k = 0;
    for (const auto& ep : episodes_) {
      for (const auto& v : ep) student_actions.col(k++) = v.action;
    }
    const ConstMap sa(student_actions.data(), act_dim_, visits);
    // G's observations: the teacher's (gt) and the student's (gs), dg rows.
    Eigen::MatrixXf student_disc_obs;
    if (disc_memory_) {
      const int hidden = c_.gru_hidden;
      student_disc_obs.resize(obs_dim_ + hidden, visits);
      student_disc_obs.topRows(obs_dim_) = student_states_;
      k = 0;
      for (const auto& ep : episodes_) {
        for (const auto& v : ep) student_disc_obs.col(k++).tail(hidden) = v.memory;
      }
    }
    const ConstMap gt = disc_memory_ ? ConstMap(disc_obs.data(), disc_obs.rows(), disc_obs.cols()) : nobs;
    const ConstMap gs = disc_memory_ ? ConstMap(student_disc_obs.data(), student_disc_obs.rows(), visits)
                                     : ConstMap(student_states_.data(), obs_dim_, visits);
    const int dg = static_cast<int>(gt.rows());
    row->loss_discriminator = trainer_->disc().Train(gt, teacher_act, gs, sa, c_.disc_steps, c_.batch, st_.rng);
    Eigen::MatrixXf z(dg + act_dim_, visits);
    z.topRows(dg) = gs;
    z.bottomRows(act_dim_) = sa;
    const Eigen::MatrixXf g_student = trainer_->disc().Score(z);
    row->disc_student_mean = g_student.mean();
    {
      const int n = static_cast<int>(std::min<int64_t>(4096, gt.cols()));
      SampleIndices(st_.rng, gt.cols(), n, &idx_);
      Eigen::MatrixXf zt(dg + act_dim_, n);
      for (int i = 0; i < n; ++i) {
        zt.col(i).head(dg) = gt.col(idx_[i]);
        zt.col(i).tail(act_dim_) = teacher_act.col(idx_[i]);
      }
      row->disc_teacher_mean = trainer_->disc().MeanScore(zt);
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
          st_.data.Add(ep[t].student.data(), a_teacher_.data());
          ++st_.queries;
        }
      } else {
        const ConstMap episode(student_states_.data() + first * obs_dim_, obs_dim_, n);
        for (int start : RolloutStarts(critical, episode, nobs, c_.support_radius, c_.query_starts)) {
          if (st_.data.sequences) {
            // A recurrent student's sequence: its own episode up to the start, then the teacher's.
            st_.data.BeginSequence();
            for (int t = 0; t < start; ++t) st_.data.AddContext(ep[t].student.data(), ep[t].action.data());
          }
          env_->Restore(snapshots_[e][start]);
          TeacherRolloutKept(/*keep_failed=*/true);
        }
      }
      first += n;
    }
    row->time_query_s = Since(t0);
  }

  // The authors' released gate (gate band; docs/experiments/2026-12-22-the-authors-critiq-code.md):
  // G learns windows of gate_window pairs of the data, the teacher's actions (label disc_label)
  // against the student's at the same observations (1 - disc_label); in each student episode the
  // first step after gate_run windows in a row scored outside 0.5 +- gate_band is critical (its
  // state: the one after that step's action); the teacher then rolls out gate_rollouts times per
  // critical state, each from one drawn at random, and only its successful rollouts are kept
  // (a rollout given up after 20 failures in a row). As theirs, no query when every episode had
  // one.
  void QueryBand(ImitationRow* row) {
    const auto td = Clock::now();
    const int64_t n = st_.data.size();
    const int window = c_.gate_window;
    const Eigen::MatrixXf norm_obs = res_.student.norm.Apply(st_.data.Obs());
    const ConstMap nobs(norm_obs.data(), obs_dim_, n);
    // Each pair's rollout start: a teacher rollout's pairs are consecutive, its last has 0 steps to go.
    std::vector<int64_t> start(n);
    for (int64_t i = 0; i < n; ++i) start[i] = (i == 0 || st_.data.steps_to_go[i - 1] == 0) ? i : start[i - 1];
    // The student's actions at the data's observations.
    StudentNet acting = trainer_->Acting();
    Eigen::MatrixXf student_act(act_dim_, n);
    for (int64_t c0 = 0; c0 < n; c0 += 4096) {
      const int64_t m = std::min<int64_t>(4096, n - c0);
      student_act.middleCols(c0, m) = acting.net.Forward(norm_obs.middleCols(c0, m));
    }
    const ConstMap tact = st_.data.Act(), sact(student_act.data(), act_dim_, n);
    auto windows = [&](const ConstMap& acts) {
      return [&, acts](const std::vector<int>& idx, Eigen::MatrixXf* z, int col) {
        for (size_t k = 0; k < idx.size(); ++k) {
          FillWindow(nobs, acts, start[idx[k]], idx[k], window, z, col + static_cast<int>(k));
        }
      };
    };
    Discriminator& disc = trainer_->disc();
    row->loss_discriminator =
        disc.TrainOn(n, windows(tact), n, windows(sact), c_.disc_steps, c_.batch, c_.disc_label, st_.rng);
    {
      const int m = static_cast<int>(std::min<int64_t>(4096, n));
      SampleIndices(st_.rng, n, m, &idx_);
      Eigen::MatrixXf zt(disc.input_dim(), m);
      windows(tact)(idx_, &zt, 0);
      row->disc_teacher_mean = disc.MeanScore(zt);
    }
    // Each episode's windows of the student's own pairs, scored.
    std::vector<std::pair<size_t, int>> bank;  // (episode, step) of each critical state
    double student_sum = 0.0;
    int64_t first = 0, visits = 0;
    for (size_t e = 0; e < episodes_.size(); ++e) {
      const auto& ep = episodes_[e];
      const int len = static_cast<int>(ep.size());
      Eigen::MatrixXf acts(act_dim_, len);
      for (int t = 0; t < len; ++t) acts.col(t) = ep[t].action;
      const ConstMap eobs(student_states_.data() + first * obs_dim_, obs_dim_, len);
      const ConstMap eact(acts.data(), act_dim_, len);
      Eigen::MatrixXf z(disc.input_dim(), len);
      for (int t = 0; t < len; ++t) FillWindow(eobs, eact, 0, t, window, &z, t);
      const Eigen::MatrixXf g = disc.Score(z);
      student_sum += g.sum();
      visits += len;
      const int t = BandCriticalStep(g.data(), len, c_.gate_band, c_.gate_run);
      if (t >= 0) bank.emplace_back(e, std::min(t + 1, len - 1));
      first += len;
    }
    row->disc_student_mean = visits > 0 ? student_sum / static_cast<double>(visits) : 0.0;
    row->critical_states = static_cast<int>(bank.size());
    row->time_train_s += Since(td);

    const auto t0 = Clock::now();
    int failed = 0;
    if (!bank.empty() && bank.size() < episodes_.size()) {
      const int64_t want = static_cast<int64_t>(c_.gate_rollouts) * static_cast<int64_t>(bank.size());
      for (int64_t r = 0; r < want; ++r) {
        for (int fails = 0; fails <= 20; ++fails) {
          CheckStop();
          const auto& [e, t] = bank[static_cast<size_t>(st_.rng.Uniform() * static_cast<double>(bank.size()))];
          env_->Restore(snapshots_[e][t]);
          if (TeacherRolloutKept(/*keep_failed=*/false)) break;
          ++failed;
        }
      }
    }
    if (failed > 0) Log("%d teacher rollouts from critical states failed (not kept)", failed);
    row->time_query_s = Since(t0);
  }

  void Train(ImitationRow* row) {
    const auto t0 = Clock::now();
    if (c_.retrain) {
      trainer_->Reinit(st_.rng);
    }
    // Welsch's loss only from a student already fitted (from random weights every label is far,
    // so a re-initialised student, --retrain, fits the squared error).
    row->loss_imitation = trainer_->Train(st_.data, student_states_, c_.retrain ? c_.bc_steps : c_.train_steps,
                                          c_.method == ImitationMethod::kCritiq && c_.gate == CritiqGate::kThreshold,
                                          c_.retrain ? 0.f : c_.welsch_scale,
                                          c_.label_discount, st_.rng);
    row->time_train_s += Since(t0);
  }

  // Validation, the best iterate, metrics.csv, progress.json and the log line.
  void FinishRow(ImitationRow& row) {
    const auto te = Clock::now();
    const StudentNet& acting = trainer_->Acting();
    {
      StudentNetPolicy policy(acting);
      EvalOptions eo;
      eo.episodes = c_.val_episodes;
      eo.seed = val_seed_;
      const EvalResult v = Evaluate(*eval_env_, policy, eo);
      row.val_success = v.success_rate;
      row.val_exploration_level = v.exploration_level;
    }
    row.time_eval_s = Since(te);
    row.wall_time_s = st_.elapsed_s + Since(t_start_);
    row.env_steps = st_.env_steps;
    row.teacher_queries = st_.queries;
    row.teacher_rollouts = st_.teacher_rollouts;
    row.teacher_failed = st_.teacher_failed;
    row.dataset_size = st_.data.size();
    st_.best.Offer(c_, row, res_.rows, acting);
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

  // The best iterate on the test episodes; final.json and policy.bin.
  ImitationResult Finish() {
    res_.config = c_;
    auto log = [&](const std::string& line) { Log("%s", line.c_str()); };
    const nlohmann::json selection = st_.best.Select(c_, *eval_env_, res_.student, res_.rows, log);
    res_.best_iteration = st_.best.iteration;
    StudentNet& s = res_.student;
    s.SetParams(st_.best.params);
    res_.teacher_queries = st_.queries;
    res_.dataset_size = st_.data.size();
    StudentNetPolicy policy(s);
    EvalOptions test;
    test.episodes = c_.eval_episodes;
    test.seed = c_.eval_seed;
    res_.test = Evaluate(*eval_env_, policy, test);
    if (!out_dir_.empty()) {
      // The weights the run's label weighting gives its whole dataset (a head start's BC term
      // can draw by them: retry_train --bc-label-weights), from the generator's state after the
      // last iteration, so a resumed run writes the same ones; nothing random comes after.
      if (c_.label_discount < 1.f && st_.data.size() > 0) {
        const Eigen::MatrixXf norm_obs = s.norm.Apply(st_.data.Obs());
        const ConstMap nobs(norm_obs.data(), obs_dim_, st_.data.size());
        st_.data.label_weight = trainer_->LabelWeights(st_.data, nobs, c_.label_discount, st_.rng);
      }
      nlohmann::json j = FinalJson(c_.task, NameOf(c_.method), c_.seed, c_.eval_seed, env_->num_options(), res_.test);
      j["method"] = NameOf(c_.method);
      j["best_iteration"] = res_.best_iteration;
      if (!selection.empty()) j["selection"] = selection;
      j["teacher_queries"] = res_.teacher_queries;
      j["teacher_rollouts"] = st_.teacher_rollouts;
      j["teacher_failed"] = st_.teacher_failed;
      j["dataset_size"] = res_.dataset_size;
      j["train_env_steps"] = st_.env_steps;
      j["train_wall_time_s"] = st_.elapsed_s + Since(t_start_);
      st_.data.Write(out_dir_ + "/dataset");
      folder_.Finish(s, j);
    }
    return res_;
  }

 private:
  // A stop request goes back to the last iteration's checkpoint, which is on disk already.
  void CheckStop() const { folder_.ThrowIfStopDue(st_.env_steps); }

  template <typename... Args>
  void Log(const char* fmt, Args... args) const {
    folder_.Log(fmt, args...);
  }

  // Training episodes draw their seeds from one stream.
  uint64_t NextEpisodeSeed() { return Rng::Stream(c_.seed, 0x7000000 + st_.episode_counter++).Next(); }

  const ImitationConfig c_;
  const std::string out_dir_;
  const RunOptions run_;
  RunFolder<ImitationRow> folder_;  // the run folder's files, stops and progress lines (run_folder.h)
  const Clock::time_point t_start_ = Clock::now();
  ImitationState st_;  // what the checkpoint carries (imitation_checkpoint.h)
  uint64_t val_seed_ = 0;
  std::unique_ptr<Env> env_, eval_env_;
  std::unique_ptr<Teacher> teacher_;
  int obs_dim_ = 0, act_dim_ = 0;
  std::vector<float> a_, a_teacher_;
  std::unique_ptr<StudentTrainer> trainer_;  // the student's and G's training (student_trainer.h)
  std::vector<std::vector<Visit>> episodes_;
  std::vector<std::vector<EnvSnapshot>> snapshots_;
  Eigen::MatrixXf student_states_;  // (obs_dim, visits) normalised, this iteration's rollouts
  const bool disc_memory_ = c_.disc_input == DiscInput::kMemory;  // G reads the GRU's state too
  std::vector<int> idx_;
  ImitationResult res_;
};

}  // namespace

std::string ImitationCheckpointPayload(const std::string& path) {
  return ReadFramedFile(path, kImitationCheckpointMagic, kImitationCheckpointVersion, "checkpoint");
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
