// ReTRy and SAC: the round loop as named phases over one RunState. The machinery lives beside
// it: run_folder.h (the run's files and stops), worker_pool.h (threads), collector.h (student
// lanes), rollout.h (the teacher's rollouts), updater.h (SAC's gradient steps), head_start.h,
// round_book.h (rows, counters, the stop rule), retry_checkpoint.h (RunState and its file).
#include "rl/retry.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <memory>
#include <numeric>
#include <optional>
#include <stdexcept>

#include "core/stop_signal.h"
#include "core/worker_pool.h"
#include "eval/rollout.h"
#include "io/critiq_dataset.h"
#include "io/live_file.h"
#include "lanes/collector.h"
#include "lanes/state_bank.h"
#include "policy/learned_teacher.h"
#include "rl/head_start.h"
#include "rl/retry_checkpoint.h"
#include "rl/round_book.h"
#include "rl/updater.h"
#include "run/run_folder.h"
#include "run/run_io.h"
#include "tasks.h"

namespace critiq {

RetryConfig ReadCheckpointConfig(const std::string& out_dir) {
  const std::string path = CheckpointPath(out_dir);
  return ConfigFromPayload(ReadCheckpointPayload(path), path);
}

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

constexpr int kEvalGroups = 4;               // validation episodes run as this many seed streams

// The config a run uses: the given one, or on resume its checkpoint's (extended when asked).
RetryConfig RunConfig(const RetryConfig& given, const std::string& out_dir, const RunOptions& run,
                      std::string* payload) {
  if (!run.resume) return given;
  if (out_dir.empty()) throw std::invalid_argument("resume needs a run folder");
  const std::string path = CheckpointPath(out_dir);
  *payload = ReadCheckpointPayload(path);
  RetryConfig c = ConfigFromPayload(*payload, path);
  if (run.extend_rounds > 0) {
    // Rounds of equal size are all a run's budget changes: a run started with the new one takes
    // the same rounds up to the checkpoint (its last round, which skips the teacher phase, is
    // never checkpointed).
    if (c.steps % c.rounds != 0) {
      throw std::invalid_argument("cannot extend '" + out_dir + "': its " + std::to_string(c.steps) +
                                  " steps are not whole rounds of " + std::to_string(c.rounds));
    }
    c.steps = c.steps / c.rounds * run.extend_rounds;
    c.rounds = run.extend_rounds;
  }
  RemoveTemporaryCheckpoints(out_dir);
  return c;
}

// One run: its settings, environments, teacher and state, and the phases of a round.
class RetryRun {
 public:
  RetryRun(const RetryConfig& c, const std::string& out_dir, const RunOptions& run)
      : c_(c), out_dir_(out_dir), run_(run), retry_(c.method == RetryMethod::kRetry),
        folder_(out_dir, run, c.task, NameOf(c.method), c.seed, RetryColumns(), static_cast<uint64_t>(c.rounds)),
        pool_(run.threads) {
    EnvOptions eo;
    eo.options = c.options;
    eo.horizon = c.horizon;
    eo.models_dir = c.models_dir;
    slot_env_.resize(run.threads);  // one per worker thread (teacher rollouts, validation)
    for (auto& e : slot_env_) e = MakeEnv(c.task, eo);
    Env& env0 = *slot_env_[0];
    obs_dim_ = env0.obs_dim(c.view);
    act_dim_ = env0.action_dim();
    num_options_ = env0.num_options();
    // Memory gru: the lanes' observations keep the flags (the critics read them), while the
    // student validated and tested reads the features alone.
    if (c.memory == Memory::kGru) {
      for (auto& e : slot_env_) e->set_student_flags(false);
    }
    if (retry_) teacher_ = MakeRunTeacher(c.teacher, c.task, env0);
    s_ = NewRunState(c, eo, obs_dim_, act_dim_, num_options_);
    // The head start (a resumed run's actor and normaliser come from its checkpoint instead).
    head_start_ = std::make_unique<HeadStart>(c_, obs_dim_, act_dim_, num_options_);
    if (!run.resume) head_start_->CopyPolicy(s_.agent.get(), &s_.norm, &s_.norm_fitted);
    head_start_->ReadDataset();
    updater_ = std::make_unique<Updater>(c_, run_, head_start_.get());
    if (!run.resume) {
      head_start_->FitActor(s_.agent.get(), &s_.norm, &s_.norm_fitted,
                            [&](const std::string& line) { Log("%s", line.c_str()); });
    }
    // A new run's bank states, read and checked before anything is written (a resumed run's
    // bank is in its checkpoint).
    if (!c.bank_dataset.empty() && !run.resume) bank_states_ = LoadBankDataset(c.bank_dataset);
    val_seed_ = Rng::Stream(c.seed, 0x5EED).Next();
    s_.best_params = ActorParams(*s_.agent);
    rollout_actor_ = WeightsOnly(s_.agent->actor());
    if (s_.agent->recurrent()) rollout_gru_ = Gru(s_.agent->actor_gru().input_dim(), s_.agent->actor_gru().hidden_dim());
  }

  RunState& state() { return s_; }

  // A new run: config.json, metrics.csv and ReTRy's initial bank, every state of the
  // successful teacher episodes from the task's initial states.
  void Start() {
    folder_.Start(ToJson(c_));
    UpdateLive(RetryRow(), RoundSums());
    if (!retry_) return;
    if (c_.teacher_episodes > 0) {
      const auto t0 = Clock::now();
      std::vector<TeacherRollout> ro(c_.teacher_episodes);
      pool_.Run(c_.teacher_episodes, [&](int i, int slot) {
        Env& e = *slot_env_[slot];
        e.Reset(Rng::Stream(c_.seed, 0x7EAC0000ull + i).Next());
        RunTeacher(e, *teacher_, c_.state_stride, &ro[i], s_.agent->recurrent());
      });
      const int ok = AddSuccessfulRollouts(ro, &s_);
      Log("initial bank: %lld states from %d/%d successful teacher episodes (%.1f s)",
          static_cast<long long>(s_.bank.items.size()), ok, c_.teacher_episodes, Since(t0));
    }
    if (!bank_states_.empty()) {
      for (const EnvSnapshot& st : bank_states_) s_.bank.Offer(st, s_.bank_rng);
      Log("initial bank: %zu states offered from %s, %lld held (by level %s)", bank_states_.size(),
          c_.bank_dataset.c_str(), static_cast<long long>(s_.bank.items.size()), s_.bank.LevelShares().c_str());
      bank_states_ = {};
    }
    folder_.RestartCheckpointClock();
  }

  // bank_dataset's states (critiq_train --save-states: DIR/state_{context,tried,sim}.npy), each
  // checked against this task: its simulator arrays' size, its flags, its context.
  std::vector<EnvSnapshot> LoadBankDataset(const std::string& dir) const {
    EnvSnapshot probe;
    slot_env_[0]->Save(&probe);
    return ReadCritiqStates(dir, static_cast<int64_t>(probe.sim.size()), num_options_);
  }

  // A resumed run: its state from the checkpoint, metrics.csv rewritten with its rows.
  void Resume(const std::string& payload) {
    LoadState(payload, CheckpointPath(out_dir_), &s_);
    if (run_.extend_rounds > 0) {
      if (s_.rounds_done >= c_.rounds) {
        throw std::invalid_argument("cannot extend '" + out_dir_ + "' to " + std::to_string(c_.rounds) +
                                    " rounds: its checkpoint has done " + std::to_string(s_.rounds_done));
      }
      folder_.WriteConfig(ToJson(c_));
    }
    folder_.Resume(s_.rows);
    UpdateLive(RetryRow(), RoundSums());
    Log("resumed after round %d/%d (%lld env steps)", s_.rounds_done, c_.rounds,
        static_cast<long long>(s_.env_steps));
  }

  // A round's progress before its first chunk: all of the round's student steps left.
  RoundProgress BeginRound(int round) const {
    RoundProgress p;
    p.active = true;
    p.row.round = round;
    p.remaining = c_.steps / c_.rounds + (round == c_.rounds ? c_.steps % c_.rounds : 0);
    p.skipped_before = s_.agent->skipped_updates();
    return p;
  }

  // Student phase: lanes collect chunk k while this thread runs chunk k-1's updates. A stop
  // requested with steps of the round left throws RunStopped at a chunk boundary: `p` then holds
  // what the checkpoint needs to continue the round from there.
  void StudentPhase(RoundProgress* p) {
    const auto t_train = Clock::now();
    auto account_time = [&]() {
      const double t = Since(t_train);
      p->row.time_train_s += t;
      s_.train_time_s += t;
      p->row.time_update_s = p->sums.update_s;
    };
    std::vector<int> lane_steps(c_.lanes);
    while (p->remaining > 0) {
      if (folder_.StopDue(s_.env_steps)) {
        account_time();
        throw RunStopped{};
      }
      const int64_t total = std::min<int64_t>(static_cast<int64_t>(c_.lanes) * c_.chunk, p->remaining);
      for (int i = 0; i < c_.lanes; ++i) {
        lane_steps[i] = static_cast<int>(total / c_.lanes + (i < total % c_.lanes ? 1 : 0));
      }
      const bool random = s_.env_steps < c_.warmup;
      if (!random && c_.normalize && !s_.norm_fitted) {
        s_.norm = FitFlooredNormalizer(s_.buffer.observations(), num_options_, c_.norm_min_std);
        s_.norm_fitted = true;
      }
      rollout_actor_.CopyFrom(s_.agent->actor());
      if (s_.agent->recurrent()) rollout_gru_.CopyFrom(s_.agent->actor_gru());
      // A head start acts with its actor from the first step.
      // A learned teacher's switched starts draw from D_student, which then holds its solved states.
      const bool switching = c_.view == View::kTeacher && c_.switch_share > 0;
      const CollectContext cx{LaneSettingsOf(c_),
                              &rollout_actor_,
                              &s_.norm,
                              retry_ ? &s_.bank : nullptr,
                              random && !head_start_->active(),
                              switching ? &s_.student : nullptr,
                              s_.agent->recurrent() ? &rollout_gru_ : nullptr};
      auto collect = [&](int i, int) { Collect(s_.lanes[i], lane_steps[i], cx); };
      pool_.Launch(c_.lanes, collect);
      updater_->Run(p->pending, p->row.round, &s_, &p->sums, folder_.ResumeHint());
      pool_.Wait();
      for (int i = 0; i < c_.lanes; ++i) MergeLane(s_.lanes[i], i, obs_dim_, act_dim_, &s_, &p->row, &p->sums);
      const int64_t before = s_.env_steps;
      s_.env_steps += total;
      p->remaining -= total;
      p->pending = UpdatesDue(c_, s_.env_steps) - UpdatesDue(c_, before);
      UpdateLive(p->row, p->sums);
    }
    updater_->Run(p->pending, p->row.round, &s_, &p->sums, folder_.ResumeHint());
    p->pending = 0;
    account_time();
    if (!s_.agent->AllFinite()) {
      throw std::runtime_error("the networks became non-finite in round " + std::to_string(p->row.round) +
                               folder_.ResumeHint());
    }
  }

  // Validation on the task's own initial states (seed streams distinct from the test's), and
  // with --validate-searcher the actor as the realizable searcher from the same states (the
  // round's success: the lower of the two); keeps the best round's actor.
  void ValidationPhase(RetryRow* row) {
    const auto t0 = Clock::now();
    const StudentNet current = ActorStudent(s_, c_.task, num_options_, c_.view, nullptr);
    const GroupedEval v = EvaluateInGroups(
        pool_, slot_env_, [&] { return MakeNetPolicy(current); }, c_.val_episodes, kEvalGroups, val_seed_);
    row->val_success = v.success_rate;
    row->val_return = v.mean_return;
    row->val_exploration_level = std::max(row->val_exploration_level, v.exploration_level);
    if (c_.validate_searcher) {
      const LearnedTeacher teacher(current);
      std::vector<int> order(num_options_);
      std::iota(order.begin(), order.end(), 0);
      const GroupedEval searcher = EvaluateInGroups(
          pool_, slot_env_, [&] { return std::make_unique<SearcherPolicy>(teacher, order); }, c_.val_episodes,
          kEvalGroups, val_seed_);
      Log("round %d validation: %.2f from the initial states, %.2f as the searcher", row->round, v.success_rate,
          searcher.success_rate);
      row->val_success = std::min(v.success_rate, searcher.success_rate);
      row->val_exploration_level = std::max(row->val_exploration_level, searcher.exploration_level);
    }
    row->time_eval_s = Since(t0);
    if (run_.save_rounds && !out_dir_.empty()) {
      char name[32];
      std::snprintf(name, sizeof name, "/round_%03d.bin", row->round);
      std::filesystem::create_directories(out_dir_ + "/rounds");
      SaveStudent(out_dir_ + "/rounds" + name, current);
    }
    const bool tie_wins = c_.best_ties == BestTies::kLatest || row->val_return > s_.best_return;
    if (row->val_success > s_.best_success || (row->val_success == s_.best_success && tie_wins)) {
      s_.best_success = row->val_success;
      s_.best_return = row->val_return;
      s_.best_round = row->round;
      s_.best_params = ActorParams(*s_.agent);
    }
  }

  // ReTRy: the teacher from sampled student states; its successful rollouts join the bank.
  void TeacherPhase(RetryRow* row) {
    if (!retry_ || row->round == c_.rounds || s_.student.items.empty() || c_.teacher_rollouts == 0) return;
    const auto t0 = Clock::now();
    std::vector<const EnvSnapshot*> starts(c_.teacher_rollouts);
    std::vector<const History*> histories;  // a recurrent actor's: the starts' histories
    const bool by_level = c_.bank_sampling == BankSampling::kByLevel;
    const bool recurrent = s_.agent->recurrent();
    for (auto& p : starts) {
      const size_t j = s_.student.SampleIndex(s_.bank_rng, by_level);
      p = &s_.student.items[j];
      if (recurrent) histories.push_back(&s_.student.histories[j]);
    }
    std::vector<TeacherRollout> ro(c_.teacher_rollouts);
    pool_.Run(c_.teacher_rollouts, [&](int i, int slot) {
      Env& e = *slot_env_[slot];
      e.Restore(*starts[i]);
      RunTeacher(e, *teacher_, c_.state_stride, &ro[i], recurrent);
    });
    const int ok = AddSuccessfulRollouts(ro, &s_, recurrent ? &histories : nullptr);
    row->teacher_rollouts = c_.teacher_rollouts;
    row->teacher_success = static_cast<double>(ok) / c_.teacher_rollouts;
    row->time_teacher_s = Since(t0);
  }

  // The round's row: means, bank shares, metrics.csv, progress.json and the log line.
  void FinishRow(RetryRow* row, const RoundSums& sums, int64_t skipped_before) {
    RetryRow& r = *row;
    FillRow(s_, s_.agent->updates(), s_.agent->alpha(), s_.agent->skipped_updates(), sums, &r);
    r.wall_time_s = s_.elapsed_s + Since(t_start_);
    s_.rows.push_back(r);
    s_.rounds_done = r.round;
    folder_.AddRow(r, {{"round", r.round},
                       {"rounds", c_.rounds},
                       {"env_steps", s_.env_steps},
                       {"fraction", static_cast<double>(s_.env_steps) / (c_.steps + 1.0)},
                       {"wall_time_s", r.wall_time_s},
                       {"val_success", r.val_success}});
    char bank[384] = "";
    if (retry_) {
      std::snprintf(bank, sizeof(bank), " (initial %.2f, recovery %.2f), bank %lld (by level %s; "
                    "student states %s), teacher success %.2f", r.train_success_initial,
                    r.train_success_recovery, static_cast<long long>(r.bank_size),
                    s_.bank.LevelShares().c_str(), s_.student.LevelShares().c_str(), r.teacher_success);
    }
    Log("round %d/%d: %lld steps, val success %.2f return %.1f exploration %d (best %.2f, round "
        "%d), train success %.2f%s, alpha %.3g, skipped %lld, %.0f steps/s, %.0f s",
        r.round, c_.rounds, static_cast<long long>(r.env_steps), r.val_success, r.val_return,
        r.val_exploration_level, s_.best_success, s_.best_round, r.train_success, bank, r.alpha,
        static_cast<long long>(r.skipped_updates - skipped_before),
        (c_.steps / c_.rounds) / std::max(1e-9, r.time_train_s), r.wall_time_s);
  }

  // --stop-success: validation at the target in this round and the stop_rounds - 1 before it.
  bool TargetHeld(const RetryRow& current) const {
    if (!critiq::TargetHeld(s_.rows, current, c_.stop_success, c_.stop_rounds)) return false;
    Log("validation success >= %.2f for %d rounds in a row: the run ends after round %d",
        c_.stop_success, c_.stop_rounds, current.round);
    return true;
  }

  // A checkpoint at the round boundary when due, or when a stop was requested (then the run
  // stops: RunStopped; the last round goes on to its test instead).
  void CheckpointPhase(int round) {
    if (!folder_.has_dir() || round == c_.rounds) return;
    const bool stop = folder_.StopDue(s_.env_steps);
    if (!stop && (run_.checkpoint_every_s < 0.0 || folder_.SinceCheckpoint() < run_.checkpoint_every_s)) return;
    Checkpoint("after round " + std::to_string(round));
    folder_.ThrowIfStopAfterCheckpoint();
  }

  // What TrainRetry returns for a run that stopped (RunStopped): a stop inside a round
  // checkpoints the round's progress first.
  RetryResult Stopped() {
    if (s_.round.active) {
      Checkpoint("inside round " + std::to_string(s_.round.row.round) + " (" + std::to_string(s_.env_steps) +
                 " env steps)");
    }
    RetryResult r;
    r.config = c_;
    r.stopped = true;
    r.stop_signal = StopSignal();
    r.rows = s_.rows;
    r.env_steps = s_.env_steps;
    folder_.MarkStopped();
    return r;
  }

  // The best round's actor on the test episodes; final.json and policy.bin.
  RetryResult Finish() {
    RetryResult res;
    res.config = c_;
    res.student = ActorStudent(s_, c_.task, num_options_, c_.view, &s_.best_params);
    {
      const std::unique_ptr<Policy> policy = MakeNetPolicy(res.student);
      EvalOptions test;
      test.episodes = c_.eval_episodes;
      test.seed = c_.eval_seed;
      res.test = Evaluate(*slot_env_[0], *policy, test);
    }
    res.best_round = s_.best_round;
    res.rows = s_.rows;
    res.env_steps = s_.env_steps;
    res.teacher_env_steps = s_.teacher_env_steps;
    res.updates = s_.agent->updates();
    res.train_time_s = s_.train_time_s;
    if (out_dir_.empty()) return res;
    nlohmann::json j = FinalJson(c_.task, NameOf(c_.method), c_.seed, c_.eval_seed, num_options_, res.test);
    j["method"] = NameOf(c_.method);
    j["best_round"] = res.best_round;
    j["best_val_success"] = s_.best_success;
    j["train_env_steps"] = s_.env_steps;
    j["rounds_done"] = s_.rounds_done;
    j["teacher_env_steps"] = s_.teacher_env_steps;
    j["updates"] = res.updates;
    j["skipped_updates"] = s_.agent->skipped_updates();
    j["nonfinite_transitions"] = s_.nonfinite_transitions;
    j["bank_size"] = s_.bank.items.size();
    j["train_wall_time_s"] = s_.elapsed_s + Since(t_start_);
    j["train_steps_per_s"] = s_.env_steps / std::max(1e-9, s_.train_time_s);
    folder_.Finish(res.student, j);
    return res;
  }

 private:
  void Checkpoint(const std::string& where) {
    const auto t0 = Clock::now();
    folder_.WriteCheckpoint(kRetryCheckpointMagic, kRetryCheckpointVersion,
                            CheckpointPayload(c_, s_, s_.elapsed_s + Since(t_start_)));
    Log("checkpoint %s (%.1f s)", where.c_str(), Since(t0));
  }

  // live.bin's counters, per chunk (its rows come with FinishRow).
  void UpdateLive(const RetryRow& row, const RoundSums& sums) {
    folder_.SetCounters(RoundCounters(s_, c_.steps, s_.agent->updates(), s_.elapsed_s + Since(t_start_), row, sums));
  }

  template <typename... Args>
  void Log(const char* fmt, Args... args) const {
    folder_.Log(fmt, args...);
  }

  const RetryConfig c_;
  const std::string out_dir_;
  const RunOptions run_;
  const bool retry_;
  RunFolder<RetryRow> folder_;  // the run folder's files, stops and progress lines (run_folder.h)
  const Clock::time_point t_start_ = Clock::now();
  WorkerPool pool_;
  std::vector<std::unique_ptr<Env>> slot_env_;
  int obs_dim_ = 0, act_dim_ = 0, num_options_ = 0;
  std::unique_ptr<Teacher> teacher_;
  std::unique_ptr<HeadStart> head_start_;  // critiq+retry's (head_start.h); inactive without its settings
  std::unique_ptr<Updater> updater_;       // SAC's gradient steps (updater.h)
  RunState s_;
  uint64_t val_seed_ = 0;
  Mlp rollout_actor_;  // the lanes' copy of the actor, refreshed per chunk
  Gru rollout_gru_;    // ... and of a recurrent actor's GRU
  std::vector<EnvSnapshot> bank_states_;     // bank_dataset's states, until Start offers them
};

}  // namespace

RetryResult TrainRetry(const RetryConfig& config, const std::string& out_dir, const RunOptions& run) {
  Validate(run);
  std::optional<RunFolderLock> lock;
  if (!out_dir.empty() && std::filesystem::is_directory(out_dir)) lock.emplace(out_dir);
  std::string payload;
  const RetryConfig c = Resolve(RunConfig(config, out_dir, run, &payload));
  Validate(c);
  RetryRun r(c, out_dir, run);
  if (run.resume) {
    r.Resume(payload);
  } else {
    r.Start();
  }
  RoundProgress& p = r.state().round;  // a resumed run may be inside a round
  try {
    for (int round = p.active ? p.row.round : r.state().rounds_done + 1; round <= c.rounds; ++round) {
      if (!p.active) p = r.BeginRound(round);
      r.StudentPhase(&p);
      r.ValidationPhase(&p.row);
      const bool target_held = r.TargetHeld(p.row);  // then no teacher phase: nothing will use it
      if (!target_held) r.TeacherPhase(&p.row);
      p.active = false;
      r.FinishRow(&p.row, p.sums, p.skipped_before);
      if (target_held) break;
      r.CheckpointPhase(round);
    }
  } catch (const RunStopped&) {
    return r.Stopped();
  }
  return r.Finish();
}

}  // namespace critiq
