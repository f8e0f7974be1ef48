// ReTRy and SAC: the round loop as named phases over one RunState. The machinery lives beside
// it: worker_pool.h (threads), collector.h (student lanes), rollout.h (the teacher's rollouts),
// retry_checkpoint.h (RunState and its file), metrics.h (metrics.csv).
#include "retry.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <memory>
#include <optional>
#include <stdexcept>

#include "collector.h"
#include "live_file.h"
#include "npy.h"
#include "retry_checkpoint.h"
#include "rollout.h"
#include "run_io.h"
#include "state_bank.h"
#include "stop_signal.h"
#include "tasks.h"
#include "worker_pool.h"

namespace critiq {

const std::vector<Column<RetryRow>>& RetryColumns() {
  using R = RetryRow;
  static const std::vector<Column<RetryRow>> kColumns = {
      {"round", &R::round},
      {"wall_time_s", &R::wall_time_s, "%.3f"},
      {"env_steps", &R::env_steps},
      {"teacher_env_steps", &R::teacher_env_steps},
      {"updates", &R::updates},
      {"loss/critic", &R::loss_critic, "%.6g"},
      {"loss/actor", &R::loss_actor, "%.6g"},
      {"loss/alpha", &R::loss_alpha, "%.6g"},
      {"sac/alpha", &R::alpha, "%.6g"},
      {"sac/entropy", &R::entropy, "%.6g"},
      {"sac/q_mean", &R::q_mean, "%.6g"},
      {"train/episodes", &R::train_episodes},
      {"train/return", &R::train_return, "%.4f"},
      {"train/success", &R::train_success, "%.4f"},
      {"train/bank_starts", &R::train_bank_starts, "%.4f"},
      {"train/success_initial", &R::train_success_initial, "%.4f"},
      {"train/success_recovery", &R::train_success_recovery, "%.4f"},
      {"bank/size", &R::bank_size},
      {"bank/recovery_share", &R::bank_recovery_share, "%.4f"},
      {"bank/student_states", &R::student_states},
      {"bank/teacher_rollouts", &R::teacher_rollouts},
      {"bank/teacher_success", &R::teacher_success, "%.4f"},
      {"eval/val_success", &R::val_success, "%.4f"},
      {"eval/val_return", &R::val_return, "%.4f"},
      {"eval/val_exploration_level", &R::val_exploration_level},
      {"faults/skipped_updates", &R::skipped_updates},
      {"faults/nonfinite_transitions", &R::nonfinite_transitions},
      {"time/train_s", &R::time_train_s, "%.3f"},
      {"time/update_s", &R::time_update_s, "%.3f"},
      {"time/teacher_s", &R::time_teacher_s, "%.3f"},
      {"time/eval_s", &R::time_eval_s, "%.3f"},
  };
  return kColumns;
}

RetryConfig ReadCheckpointConfig(const std::string& out_dir) {
  const std::string path = CheckpointPath(out_dir);
  return ConfigFromPayload(ReadCheckpointPayload(path), path);
}

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

constexpr int kEvalGroups = 4;               // validation episodes run as this many seed streams
constexpr int64_t kMaxSkippedInARow = 1000;  // then the run stops: something is badly wrong

// A copy of the weights without the training caches.
Mlp WeightsOnly(const Mlp& src) {
  Mlp m(src.sizes(), src.hidden_activation(), src.output_activation());
  m.CopyFrom(src);
  return m;
}

bool AllFinite(const float* p, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(p[i])) return false;
  }
  return true;
}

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
        pool_(run.threads) {
    EnvOptions eo;
    eo.options = c.options;
    eo.horizon = c.horizon;
    eo.models_dir = c.models_dir;
    slot_env_.resize(run.threads);  // one per worker thread (teacher rollouts, validation)
    for (auto& e : slot_env_) e = MakeEnv(c.task, eo);
    Env& env0 = *slot_env_[0];
    obs_dim_ = env0.student_obs_dim();
    act_dim_ = env0.action_dim();
    num_options_ = env0.num_options();
    if (retry_) teacher_ = MakeTeacher(c.task, num_options_);
    Rng init_rng = Rng::Stream(c.seed, 0x1417);
    s_.agent = std::make_unique<SacAgent>(obs_dim_, act_dim_, c.sac, init_rng, c.critic_context ? num_options_ : 0);
    s_.buffer = ReplayBuffer(obs_dim_, act_dim_, c.buffer);
    s_.norm = Normalizer::Identity(obs_dim_);
    s_.update_rng = Rng::Stream(c.seed, 0x0DA7E);
    s_.bank_rng = Rng::Stream(c.seed, 0xBA4C);
    s_.bank.capacity = c.bank_size;
    s_.bank.reservoir = c.bank_replace == BankReplace::kReservoir;
    s_.student.capacity = c.student_states;
    s_.student.reservoir = false;
    s_.lanes.resize(c.lanes);
    for (int i = 0; i < c.lanes; ++i) {
      Lane& l = s_.lanes[i];
      l.env = MakeEnv(c.task, eo);
      l.rng = Rng::Stream(c.seed, 0x1A0E0000ull + i);
      l.ws = s_.agent->actor().MakeWorkspace();
      l.ring = NStepRing(c.n_step, obs_dim_, act_dim_, c.sac.gamma);
      l.x.resize(obs_dim_);
      l.head.resize(2 * act_dim_);
    }
    // The head start (a resumed run's actor and normaliser come from its checkpoint instead).
    if (!c.init_policy.empty() && !run.resume) InitActor(c.init_policy);
    if (!c.bc_dataset.empty()) LoadBcDataset(c.bc_dataset);
    if (c.init_bc_steps > 0 && !run.resume) FitActorToDataset();
    // A new run's bank states, read and checked before anything is written (a resumed run's
    // bank is in its checkpoint).
    if (!c.bank_dataset.empty() && !run.resume) bank_states_ = LoadBankDataset(c.bank_dataset);
    val_seed_ = Rng::Stream(c.seed, 0x5EED).Next();
    s_.best_params = s_.agent->actor().GetParams();
    rollout_actor_ = WeightsOnly(s_.agent->actor());
  }

  // A run that ends by an exception leaves live.bin marked failed.
  ~RetryRun() {
    if (!live_done_) live_.SetState(LiveState::kFailed);
  }
  // Stopped by the test hook: resume later.
  void MarkStopped() {
    live_.SetState(LiveState::kStopped);
    live_done_ = true;
  }

  RunState& state() { return s_; }

  // A new run: config.json, metrics.csv and ReTRy's initial bank, every state of the
  // successful teacher episodes from the task's initial states.
  void Start() {
    if (!out_dir_.empty()) {
      std::filesystem::remove(CheckpointPath(out_dir_));  // an earlier run's (--overwrite)
      WriteJsonAtomic(out_dir_ + "/config.json", ToJson(c_));
      csv_ = MetricsCsv<RetryRow>(out_dir_ + "/metrics.csv", &RetryColumns());
      OpenLive();
    }
    if (!retry_) return;
    if (c_.teacher_episodes > 0) {
      const auto t0 = Clock::now();
      std::vector<TeacherRollout> ro(c_.teacher_episodes);
      pool_.Run(c_.teacher_episodes, [&](int i, int slot) {
        Env& e = *slot_env_[slot];
        e.Reset(Rng::Stream(c_.seed, 0x7EAC0000ull + i).Next());
        RunTeacher(e, *teacher_, c_.state_stride, &ro[i]);
      });
      const int ok = AddSuccessfulRollouts(ro);
      Log("initial bank: %lld states from %d/%d successful teacher episodes (%.1f s)",
          static_cast<long long>(s_.bank.items.size()), ok, c_.teacher_episodes, Since(t0));
    }
    if (!bank_states_.empty()) {
      for (const EnvSnapshot& st : bank_states_) s_.bank.Offer(st, s_.bank_rng);
      Log("initial bank: %zu states offered from %s, %lld held (by level %s)", bank_states_.size(),
          c_.bank_dataset.c_str(), static_cast<long long>(s_.bank.items.size()), s_.bank.LevelShares().c_str());
      bank_states_ = {};
    }
    last_checkpoint_ = Clock::now();
  }

  // bank_dataset's states (critiq_train --save-states: DIR/state_{context,tried,sim}.npy), each
  // checked against this task: its simulator arrays' size, its flags, its context.
  std::vector<EnvSnapshot> LoadBankDataset(const std::string& dir) const {
    auto fail = [&](const std::string& what) { throw std::invalid_argument("bank_dataset '" + dir + "': " + what); };
    if (!std::filesystem::exists(dir + "/state_sim.npy")) {
      fail("no state_sim.npy (critiq_train writes the states with --save-states)");
    }
    const NpyArray<int32_t> context = ReadNpy<int32_t>(dir + "/state_context.npy");
    const NpyArray<uint8_t> tried = ReadNpy<uint8_t>(dir + "/state_tried.npy");
    const NpyArray<double> sim = ReadNpy<double>(dir + "/state_sim.npy");
    EnvSnapshot probe;
    slot_env_[0]->Save(&probe);
    const auto sim_dim = static_cast<int64_t>(probe.sim.size());
    if (sim.rows == 0) fail("no states");
    if (sim.cols != sim_dim || tried.cols != num_options_ || context.cols != 1 || tried.rows != sim.rows ||
        context.rows != sim.rows) {
      fail(std::to_string(sim.rows) + "x" + std::to_string(sim.cols) + " simulator arrays, " +
           std::to_string(tried.rows) + "x" + std::to_string(tried.cols) + " flags and " +
           std::to_string(context.rows) + " contexts; this task's states have " + std::to_string(sim_dim) +
           " simulator values and " + std::to_string(num_options_) + " flags");
    }
    std::vector<EnvSnapshot> out(sim.rows);
    for (int64_t i = 0; i < sim.rows; ++i) {
      EnvSnapshot& st = out[i];
      st.sim.assign(sim.data.begin() + i * sim_dim, sim.data.begin() + (i + 1) * sim_dim);
      st.tried.assign(tried.data.begin() + i * num_options_, tried.data.begin() + (i + 1) * num_options_);
      st.context = context.data[i];
      for (uint8_t t : st.tried) {
        if (t > 1) fail("state " + std::to_string(i) + ": a flag of " + std::to_string(t));
      }
      if (st.context < 0 || st.context >= std::max(1, num_options_)) {
        fail("state " + std::to_string(i) + ": context " + std::to_string(st.context));
      }
      for (double x : st.sim) {
        if (!std::isfinite(x)) fail("state " + std::to_string(i) + ": a non-finite simulator value");
      }
    }
    return out;
  }

  // A resumed run: its state from the checkpoint, metrics.csv rewritten with its rows.
  void Resume(const std::string& payload) {
    LoadState(payload, CheckpointPath(out_dir_), &s_);
    if (run_.extend_rounds > 0) {
      if (s_.rounds_done >= c_.rounds) {
        throw std::invalid_argument("cannot extend '" + out_dir_ + "' to " + std::to_string(c_.rounds) +
                                    " rounds: its checkpoint has done " + std::to_string(s_.rounds_done));
      }
      WriteJsonAtomic(out_dir_ + "/config.json", ToJson(c_));
    }
    csv_ = MetricsCsv<RetryRow>(out_dir_ + "/metrics.csv", &RetryColumns());
    for (const RetryRow& r : s_.rows) csv_.Write(r);
    OpenLive();
    last_checkpoint_ = Clock::now();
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

  // Student phase: lanes collect chunk k while this thread runs chunk k-1's updates. Returns
  // false when a stop was requested (stop_signal.h) with steps of the round left: `p` then holds
  // what the checkpoint needs to continue the round from this chunk boundary.
  bool StudentPhase(RoundProgress* p) {
    const auto t_train = Clock::now();
    auto account_time = [&]() {
      const double t = Since(t_train);
      p->row.time_train_s += t;
      s_.train_time_s += t;
      p->row.time_update_s = p->sums.update_s;
    };
    std::vector<int> lane_steps(c_.lanes);
    while (p->remaining > 0) {
      if (StopDue()) {
        account_time();
        return false;
      }
      const int64_t total = std::min<int64_t>(static_cast<int64_t>(c_.lanes) * c_.chunk, p->remaining);
      for (int i = 0; i < c_.lanes; ++i) {
        lane_steps[i] = static_cast<int>(total / c_.lanes + (i < total % c_.lanes ? 1 : 0));
      }
      const bool random = s_.env_steps < c_.warmup;
      if (!random && c_.normalize && !s_.norm_fitted) FitNormalizer(s_.buffer.observations());
      rollout_actor_.CopyFrom(s_.agent->actor());
      const CollectContext cx = Context(random);
      auto collect = [&](int i, int) { Collect(s_.lanes[i], lane_steps[i], cx); };
      pool_.Launch(c_.lanes, collect);
      Updates(p->pending, p->row.round, &p->sums);
      pool_.Wait();
      for (Lane& l : s_.lanes) Merge(l, &p->row, &p->sums);
      const int64_t before = s_.env_steps;
      s_.env_steps += total;
      p->remaining -= total;
      p->pending = UpdatesDue(c_, s_.env_steps) - UpdatesDue(c_, before);
      UpdateLive(p->row, p->sums);
    }
    Updates(p->pending, p->row.round, &p->sums);
    p->pending = 0;
    account_time();
    if (!s_.agent->AllFinite()) {
      throw std::runtime_error("the networks became non-finite in round " + std::to_string(p->row.round) +
                               ResumeHint());
    }
    return true;
  }

  // Validation on the task's own initial states (seed streams distinct from the test's); keeps
  // the best round's actor.
  void ValidationPhase(RetryRow* row) {
    const auto t0 = Clock::now();
    const StudentNet current = Student(nullptr);
    std::vector<EvalResult> groups(kEvalGroups);
    pool_.Run(kEvalGroups, [&](int g, int slot) {
      EvalOptions eo;
      eo.episodes = c_.val_episodes / kEvalGroups + (g < c_.val_episodes % kEvalGroups ? 1 : 0);
      eo.seed = Rng::Stream(val_seed_, g).Next();
      if (eo.episodes == 0) return;
      MlpStudentPolicy policy(current);
      groups[g] = Evaluate(*slot_env_[slot], policy, eo);
    });
    double successes = 0.0, returns = 0.0;
    for (const EvalResult& g : groups) {
      successes += g.success_rate * g.episodes;
      returns += g.mean_return * g.episodes;
      row->val_exploration_level = std::max(row->val_exploration_level, g.exploration_level);
    }
    row->val_success = successes / c_.val_episodes;
    row->val_return = returns / c_.val_episodes;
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
      s_.best_params = s_.agent->actor().GetParams();
    }
  }

  // ReTRy: the teacher from sampled student states; its successful rollouts join the bank.
  void TeacherPhase(RetryRow* row) {
    if (!retry_ || row->round == c_.rounds || s_.student.items.empty() || c_.teacher_rollouts == 0) return;
    const auto t0 = Clock::now();
    std::vector<const EnvSnapshot*> starts(c_.teacher_rollouts);
    const bool by_level = c_.bank_sampling == BankSampling::kByLevel;
    for (auto& p : starts) p = &s_.student.Sample(s_.bank_rng, by_level);
    std::vector<TeacherRollout> ro(c_.teacher_rollouts);
    pool_.Run(c_.teacher_rollouts, [&](int i, int slot) {
      Env& e = *slot_env_[slot];
      e.Restore(*starts[i]);
      RunTeacher(e, *teacher_, c_.state_stride, &ro[i]);
    });
    const int ok = AddSuccessfulRollouts(ro);
    row->teacher_rollouts = c_.teacher_rollouts;
    row->teacher_success = static_cast<double>(ok) / c_.teacher_rollouts;
    row->time_teacher_s = Since(t0);
  }

  // The round's row: means, bank shares, metrics.csv, progress.json and the log line.
  void FinishRow(RetryRow* row, const RoundSums& sums, int64_t skipped_before) {
    RetryRow& r = *row;
    r.env_steps = s_.env_steps;
    r.teacher_env_steps = s_.teacher_env_steps;
    r.updates = s_.agent->updates();
    if (sums.n_stats > 0) {
      r.loss_critic = sums.critic / sums.n_stats;
      r.loss_actor = sums.actor / sums.n_stats;
      r.loss_alpha = sums.alpha_loss / sums.n_stats;
      r.entropy = sums.entropy / sums.n_stats;
      r.q_mean = sums.q / sums.n_stats;
    }
    r.alpha = s_.agent->alpha();
    if (r.train_episodes > 0) {
      r.train_return = sums.ret / r.train_episodes;
      r.train_success = static_cast<double>(sums.successes) / r.train_episodes;
      r.train_bank_starts = static_cast<double>(sums.bank_starts) / r.train_episodes;
    }
    if (sums.initial_starts > 0) r.train_success_initial = static_cast<double>(sums.initial_successes) / sums.initial_starts;
    if (sums.recovery_starts > 0) r.train_success_recovery = static_cast<double>(sums.recovery_successes) / sums.recovery_starts;
    r.bank_size = static_cast<int64_t>(s_.bank.items.size());
    if (!s_.bank.items.empty()) {  // states with at least one option tried: all but level 0
      r.bank_recovery_share = static_cast<double>(r.bank_size - s_.bank.level_count[0]) / s_.bank.items.size();
    }
    r.student_states = static_cast<int64_t>(s_.student.items.size());
    r.skipped_updates = s_.agent->skipped_updates();
    r.nonfinite_transitions = s_.nonfinite_transitions;
    r.wall_time_s = s_.elapsed_s + Since(t_start_);
    s_.rows.push_back(r);
    s_.rounds_done = r.round;
    live_.AppendRow(RowValues(RetryColumns(), r));
    if (csv_.is_open()) {
      csv_.Write(r);
      WriteJsonAtomic(out_dir_ + "/progress.json",
                      {{"round", r.round},
                       {"rounds", c_.rounds},
                       {"env_steps", s_.env_steps},
                       {"fraction", static_cast<double>(s_.env_steps) / (c_.steps + 1.0)},
                       {"wall_time_s", r.wall_time_s},
                       {"val_success", r.val_success}});
    }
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
    const int before = c_.stop_rounds - 1;
    if (c_.stop_success <= 0.0 || current.val_success < c_.stop_success ||
        static_cast<int>(s_.rows.size()) < before) {
      return false;
    }
    for (size_t i = s_.rows.size() - before; i < s_.rows.size(); ++i) {
      if (s_.rows[i].val_success < c_.stop_success) return false;
    }
    Log("validation success >= %.2f for %d rounds in a row: the run ends after round %d",
        c_.stop_success, c_.stop_rounds, current.round);
    return true;
  }

  // A checkpoint at the round boundary when due, or when a stop was requested (then the run
  // stops; the last round goes on to its test instead). True when the run is to stop here.
  bool CheckpointPhase(int round) {
    if (out_dir_.empty() || round == c_.rounds) return false;
    const bool stop = StopDue();
    if (!stop && (run_.checkpoint_every_s < 0.0 || Since(last_checkpoint_) < run_.checkpoint_every_s)) {
      return false;
    }
    Checkpoint("after round " + std::to_string(round));
    return stop || (run_.stop_after_checkpoints > 0 && checkpoints_ >= run_.stop_after_checkpoints);
  }

  // A stop inside a round (StudentPhase returned false): the checkpoint holds the round's progress.
  void CheckpointInRound() {
    Checkpoint("inside round " + std::to_string(s_.round.row.round) + " (" +
               std::to_string(s_.env_steps) + " env steps)");
  }

  // What TrainRetry returns for a run that stopped at a checkpoint.
  RetryResult Stopped() {
    RetryResult r;
    r.config = c_;
    r.stopped = true;
    r.stop_signal = StopSignal();
    r.rows = s_.rows;
    r.env_steps = s_.env_steps;
    MarkStopped();
    return r;
  }

  // The best round's actor on the test episodes; final.json and policy.bin.
  RetryResult Finish() {
    RetryResult res;
    res.config = c_;
    res.student = Student(&s_.best_params);
    {
      MlpStudentPolicy policy(res.student);
      EvalOptions test;
      test.episodes = c_.eval_episodes;
      test.seed = c_.eval_seed;
      res.test = Evaluate(*slot_env_[0], policy, test);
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
    SaveStudent(out_dir_ + "/policy.bin", res.student);
    WriteJsonAtomic(out_dir_ + "/final.json", j);
    WriteJsonAtomic(out_dir_ + "/progress.json", {{"fraction", 1.0}, {"done", true}});
    live_.SetState(LiveState::kFinished);
    live_done_ = true;
    if (!run_.keep_checkpoint) {
      std::error_code ec;
      std::filesystem::remove(CheckpointPath(out_dir_), ec);
    }
    return res;
  }

 private:
  CollectContext Context(bool random) const {
    CollectContext cx;
    cx.c = &c_;
    cx.actor = &rollout_actor_;
    cx.norm = &s_.norm;
    cx.bank = retry_ ? &s_.bank : nullptr;
    // A head start acts with its actor from the first step.
    cx.random = random && c_.init_policy.empty() && c_.init_bc_steps == 0;
    return cx;
  }

  // The actor from a student's policy.bin (the head start of critiq+retry): the student's action
  // before its tanh as the actor's mean, c.init_log_std as its log std (a ReTRy student keeps its
  // own), and the student's normaliser, fitted already. The critics stay as initialised.
  void InitActor(const std::string& path) {
    const StudentNet st = LoadStudent(path);
    auto fail = [&](const std::string& what) {
      throw std::invalid_argument("init_policy '" + path + "': " + what);
    };
    const Mlp& net = st.net;
    if (st.task != c_.task) fail("trained for task " + st.task + ", this run is " + c_.task);
    if (st.num_options != num_options_) {
      fail("trained with " + std::to_string(st.num_options) + " options, this run has " + std::to_string(num_options_));
    }
    const std::vector<int> hidden(net.sizes().begin() + 1, net.sizes().end() - 1);
    auto join = [](const std::vector<int>& v) {
      std::string out;
      for (int h : v) out += (out.empty() ? "" : ",") + std::to_string(h);
      return out;
    };
    if (hidden != c_.sac.hidden) {
      fail("its hidden sizes are " + join(hidden) + " and the actor's " + join(c_.sac.hidden) +
           " (run with --hidden " + join(hidden) + ")");
    }
    if (net.input_dim() != obs_dim_ || net.hidden_activation() != Activation::kRelu) {
      fail("not a " + std::to_string(obs_dim_) + "-input ReLU network (" + net.Describe() + ")");
    }
    Mlp& actor = s_.agent->mutable_actor();
    if (st.head == PolicyHead::kTanhGaussian) {
      if (!actor.SameArchitecture(net)) fail("architecture " + net.Describe() + ", the actor's " + actor.Describe());
      actor.CopyFrom(net);
    } else {
      if (net.output_dim() != act_dim_ || net.output_activation() != Activation::kTanh) {
        fail("not a " + std::to_string(act_dim_) + "-action tanh policy (" + net.Describe() + ")");
      }
      const int last = net.num_layers() - 1;
      for (int i = 0; i < last; ++i) {
        actor.layer(i).w = net.layer(i).w;
        actor.layer(i).b = net.layer(i).b;
      }
      DenseLayer& out = actor.layer(last);
      out.w.topRows(act_dim_) = net.layer(last).w;
      out.w.bottomRows(act_dim_).setZero();
      out.b.head(act_dim_) = net.layer(last).b;
      out.b.tail(act_dim_).setConstant(c_.init_log_std);
    }
    s_.norm = st.norm;
    s_.norm_fitted = true;
  }

  // The BC term's data: the teacher-labelled states of critiq_train's DIR/dataset.
  void LoadBcDataset(const std::string& dir) {
    const NpyMatrix obs = ReadNpyMatrix(dir + "/student_obs.npy");
    const NpyMatrix act = ReadNpyMatrix(dir + "/teacher_action.npy");
    auto fail = [&](const std::string& what) { throw std::invalid_argument("bc_dataset '" + dir + "': " + what); };
    if (obs.rows == 0) fail("no pairs");
    if (obs.cols != obs_dim_ || act.cols != act_dim_ || act.rows != obs.rows) {
      fail(std::to_string(obs.rows) + "x" + std::to_string(obs.cols) + " observations and " +
           std::to_string(act.rows) + "x" + std::to_string(act.cols) + " actions, this task's are " +
           std::to_string(obs_dim_) + " and " + std::to_string(act_dim_) + " wide");
    }
    // .npy rows are pairs: as column-major (dim, pairs) matrices they are the columns.
    bc_obs_all_ = Eigen::Map<const Eigen::MatrixXf>(obs.data.data(), obs_dim_, obs.rows);
    bc_act_all_ = Eigen::Map<const Eigen::MatrixXf>(act.data.data(), act_dim_, act.rows);
    if (!c_.bc_label_weights) return;
    // Pairs drawn in proportion to CritiQ's label weights: their running sums.
    const std::string path = dir + "/label_weight.npy";
    if (!std::filesystem::exists(path)) {
      fail("no label_weight.npy, which bc_label_weights draws by (critiq_train writes it when it weighs its "
           "labels, --label-discount < 1; --bc-uniform-pairs draws the pairs uniformly)");
    }
    const NpyMatrix w = ReadNpyMatrix(path);
    if (w.rows != obs.rows || w.cols != 1) {
      fail("label_weight.npy holds " + std::to_string(w.rows) + "x" + std::to_string(w.cols) + " values for " +
           std::to_string(obs.rows) + " pairs");
    }
    bc_cumulative_.resize(w.rows);
    double total = 0.0;
    for (int64_t i = 0; i < w.rows; ++i) {
      const float x = w.data[i];
      if (!std::isfinite(x) || x < 0.f) fail("label_weight.npy: weight " + std::to_string(i) + " is " + std::to_string(x));
      bc_cumulative_[i] = total += x;
    }
    if (total <= 0.0) fail("label_weight.npy: every weight is 0");
  }

  // The observation normaliser from observations (dim, n), its std floored; then fixed.
  void FitNormalizer(const Eigen::MatrixXf& obs) {
    s_.norm = Normalizer::Fit(obs, num_options_);
    s_.norm.inv_std = s_.norm.inv_std.cwiseMin(1.f / c_.norm_min_std);
    s_.norm_fitted = true;
  }

  // The actor's action fit to the dataset's teacher actions (its mean outputs by the BC term; its
  // log-std outputs held at c.init_log_std, or at a ReTRy init policy's), from the task's own
  // normaliser fitted on the dataset unless an init policy brought one.
  void FitActorToDataset() {
    if (!s_.norm_fitted) FitNormalizer(bc_obs_all_);
    Mlp& actor = s_.agent->mutable_actor();
    DenseLayer& out = actor.layer(actor.num_layers() - 1);
    if (c_.init_policy.empty()) {
      out.w.bottomRows(act_dim_).setZero();  // then the BC term leaves the log std as set
      out.b.tail(act_dim_).setConstant(c_.init_log_std);
    }
    Adam opt(actor, {c_.init_bc_lr});
    Rng rng = Rng::Stream(c_.seed, 0xB1F17);
    double first = 0.0, last = 0.0;
    for (int k = 0; k < c_.init_bc_steps; ++k) {
      SampleBcBatch(rng);
      actor.ZeroGrad();
      last = s_.agent->AddBcGrads(bc_obs_, bc_act_, 1.f, c_.bc_pre_tanh);
      if (k == 0) first = last;
      opt.Step(actor);
    }
    Log("actor fit to %lld dataset pairs in %d steps: BC loss %.4g -> %.4g",
        static_cast<long long>(bc_obs_all_.cols()), c_.init_bc_steps, first, last);
  }

  // One BC pair's index: uniform, or with bc_label_weights in proportion to its weight.
  Eigen::Index DrawBcPair(Rng& rng) const {
    const uint64_t n = static_cast<uint64_t>(bc_obs_all_.cols());
    if (bc_cumulative_.empty()) return static_cast<Eigen::Index>(rng.Next() % n);
    const double u = rng.Uniform() * bc_cumulative_.back();
    const auto at = std::upper_bound(bc_cumulative_.begin(), bc_cumulative_.end(), u) - bc_cumulative_.begin();
    return std::min<Eigen::Index>(static_cast<Eigen::Index>(n) - 1, at);
  }

  // A batch of the BC term's pairs (observations normalised) into bc_obs_, bc_act_.
  void SampleBcBatch(Rng& rng) {
    bc_obs_.resize(obs_dim_, c_.batch);
    bc_act_.resize(act_dim_, c_.batch);
    for (int b = 0; b < c_.batch; ++b) {
      const Eigen::Index j = DrawBcPair(rng);
      bc_obs_.col(b) = (bc_obs_all_.col(j) - s_.norm.mean).cwiseProduct(s_.norm.inv_std);
      bc_act_.col(b) = bc_act_all_.col(j);
    }
  }

  // What update number `updates` adds to SAC: the critics alone for the first c.critic_warmup,
  // then the BC term on a batch drawn by the update's number (no generator to checkpoint).
  UpdateExtras Extras(int64_t updates) {
    UpdateExtras x;
    x.critics_only = updates < c_.critic_warmup;
    if (x.critics_only || c_.bc_weight <= 0.f || bc_obs_all_.cols() == 0) return x;
    const int64_t k = updates - c_.critic_warmup;  // actor updates so far
    double w = c_.bc_weight;
    if (c_.bc_decay_updates > 0) w *= std::max(0.0, 1.0 - static_cast<double>(k) / c_.bc_decay_updates);
    if (w <= 0.0) return x;
    Rng rng = Rng::Stream(c_.seed ^ 0xBC0000000000ull, static_cast<uint64_t>(updates));
    SampleBcBatch(rng);
    x.bc_obs = &bc_obs_;
    x.bc_act = &bc_act_;
    x.bc_weight = static_cast<float>(w);
    x.bc_pre_tanh = c_.bc_pre_tanh;
    return x;
  }

  // n gradient steps on this thread; batches are normalised in place.
  void Updates(int64_t n, int round, RoundSums* sums) {
    const auto t0 = Clock::now();
    for (int64_t k = 0; k < n; ++k) {
      s_.buffer.Sample(s_.update_rng, c_.batch, &tb_);
      if (c_.normalize || s_.norm_fitted) {
        tb_.obs = ((tb_.obs.colwise() - s_.norm.mean).array().colwise() * s_.norm.inv_std.array()).matrix();
        tb_.next_obs =
            ((tb_.next_obs.colwise() - s_.norm.mean).array().colwise() * s_.norm.inv_std.array()).matrix();
      }
      const int64_t attempt = s_.agent->updates() + s_.agent->skipped_updates() + 1;
      if (run_.inject_nan_every > 0 && attempt % run_.inject_nan_every == 0) {
        tb_.reward(0, 0) = std::numeric_limits<float>::quiet_NaN();
      }
      const SacStats st = s_.agent->Update(tb_, s_.update_rng, Extras(s_.agent->updates()));
      if (st.skipped) {
        if (++skipped_in_a_row_ >= kMaxSkippedInARow) {
          throw std::runtime_error(std::to_string(kMaxSkippedInARow) +
                                   " updates in a row had a non-finite loss or gradient (round " +
                                   std::to_string(round) + "); the networks were left as they were" +
                                   ResumeHint());
        }
        continue;
      }
      skipped_in_a_row_ = 0;
      sums->critic += st.critic_loss;
      sums->actor += st.actor_loss;
      sums->alpha_loss += st.alpha_loss;
      sums->entropy += st.entropy;
      sums->q += st.q_mean;
      ++sums->n_stats;
    }
    sums->update_s += Since(t0);
  }

  // A stop request (a signal, or the test hook's env step count reached) in a run with a folder.
  bool StopDue() const {
    if (run_.request_stop_at > 0 && s_.env_steps >= run_.request_stop_at) RequestStop();
    return StopRequested() && !out_dir_.empty();
  }

  void Checkpoint(const std::string& where) {
    const auto t0 = Clock::now();
    WriteCheckpoint(CheckpointPath(out_dir_), c_, s_, s_.elapsed_s + Since(t_start_));
    last_checkpoint_ = Clock::now();
    ++checkpoints_;
    Log("checkpoint %s (%.1f s)", where.c_str(), Since(t0));
  }

  // live.bin: the rows so far (a resumed run's too); a row per round, counters per chunk.
  void OpenLive() {
    live_ = LiveFile(out_dir_ + "/live.bin", ColumnNames(RetryColumns()), static_cast<uint64_t>(c_.rounds));
    for (const RetryRow& r : s_.rows) live_.AppendRow(RowValues(RetryColumns(), r));
    UpdateLive(RetryRow(), RoundSums());
  }
  void UpdateLive(const RetryRow& row, const RoundSums& sums) {
    if (!live_.is_open()) return;
    LiveCounters lc;
    lc.fraction = static_cast<double>(s_.env_steps) / std::max<int64_t>(1, c_.steps);
    lc.env_steps = static_cast<double>(s_.env_steps);
    lc.teacher_env_steps = static_cast<double>(s_.teacher_env_steps);
    lc.updates = static_cast<double>(s_.agent->updates());
    int64_t episodes = row.train_episodes;
    for (const RetryRow& r : s_.rows) episodes += r.train_episodes;
    lc.episodes = static_cast<double>(episodes);
    lc.wall_time_s = s_.elapsed_s + Since(t_start_);
    if (row.train_episodes > 0) {
      lc.recent_return = sums.ret / row.train_episodes;
      lc.recent_success = static_cast<double>(sums.successes) / row.train_episodes;
    }
    live_.SetCounters(lc);
  }

  // A lane's chunk into the replay buffer, D_student and the round's episode counts.
  void Merge(const Lane& l, RetryRow* row, RoundSums* sums) {
    for (int t = 0; t < l.n; ++t) {
      const float* o = &l.obs[static_cast<size_t>(t) * obs_dim_];
      const float* o2 = &l.next_obs[static_cast<size_t>(t) * obs_dim_];
      const float* a = &l.act[static_cast<size_t>(t) * act_dim_];
      if (!AllFinite(o, obs_dim_) || !AllFinite(o2, obs_dim_) || !AllFinite(a, act_dim_) ||
          !std::isfinite(l.reward[t])) {
        ++s_.nonfinite_transitions;
        continue;
      }
      s_.buffer.Add(o, a, l.reward[t], o2, l.terminal[t] != 0, l.steps[t], l.context[t]);
    }
    for (int k = 0; k < l.n_visited; ++k) s_.student.Offer(l.visited[k], s_.bank_rng);
    for (const EpisodeEnd& e : l.ended) {
      ++row->train_episodes;
      sums->ret += e.ret;
      sums->successes += e.success ? 1 : 0;
      sums->bank_starts += e.from_bank ? 1 : 0;
      if (!e.from_bank) {
        ++sums->initial_starts;
        sums->initial_successes += e.success ? 1 : 0;
      } else if (e.start_tried > 0) {
        ++sums->recovery_starts;
        sums->recovery_successes += e.success ? 1 : 0;
      }
    }
  }

  // Counts the teacher's steps and offers every state of its successful rollouts to D_teacher,
  // in rollout order; returns how many succeeded.
  int AddSuccessfulRollouts(const std::vector<TeacherRollout>& ro) {
    int ok = 0;
    for (const TeacherRollout& r : ro) {
      s_.teacher_env_steps += r.steps;
      if (!r.success) continue;
      ++ok;
      for (int k = 0; k < r.n_states; ++k) s_.bank.Offer(r.states[k], s_.bank_rng);
    }
    return ok;
  }

  // The student with the actor's current weights, or with `params` (the best round's).
  StudentNet Student(const std::vector<float>* params) const {
    StudentNet s;
    s.task = c_.task;
    s.num_options = num_options_;
    s.head = PolicyHead::kTanhGaussian;
    s.norm = s_.norm;
    s.net = WeightsOnly(s_.agent->actor());
    if (params) s.net.SetParams(*params);
    return s;
  }

  std::string ResumeHint() const {
    return out_dir_.empty() ? std::string()
                            : "; the last checkpoint in '" + out_dir_ + "' can be resumed with --resume";
  }

  template <typename... Args>
  void Log(const char* fmt, Args... args) const {
    if (run_.progress) LogLine(c_.task, NameOf(c_.method), c_.seed, fmt, args...);
  }

  const RetryConfig c_;
  const std::string out_dir_;
  const RunOptions run_;
  const bool retry_;
  const Clock::time_point t_start_ = Clock::now();
  WorkerPool pool_;
  std::vector<std::unique_ptr<Env>> slot_env_;
  int obs_dim_ = 0, act_dim_ = 0, num_options_ = 0;
  std::unique_ptr<Teacher> teacher_;
  RunState s_;
  uint64_t val_seed_ = 0;
  Mlp rollout_actor_;  // the lanes' copy of the actor, refreshed per chunk
  TransitionBatch tb_;
  Eigen::MatrixXf bc_obs_all_, bc_act_all_;  // the BC term's pairs, one per column (raw observations)
  std::vector<double> bc_cumulative_;        // bc_label_weights: the running sums of their weights
  std::vector<EnvSnapshot> bank_states_;     // bank_dataset's states, until Start offers them
  Eigen::MatrixXf bc_obs_, bc_act_;          // an update's BC batch (normalised observations)
  MetricsCsv<RetryRow> csv_;
  LiveFile live_;  // DIR/live.bin (live_file.h)
  bool live_done_ = false;
  int checkpoints_ = 0;
  Clock::time_point last_checkpoint_ = Clock::now();
  int64_t skipped_in_a_row_ = 0;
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
  for (int round = p.active ? p.row.round : r.state().rounds_done + 1; round <= c.rounds; ++round) {
    if (!p.active) p = r.BeginRound(round);
    if (!r.StudentPhase(&p)) {
      r.CheckpointInRound();
      return r.Stopped();
    }
    r.ValidationPhase(&p.row);
    const bool target_held = r.TargetHeld(p.row);  // then no teacher phase: nothing will use it
    if (!target_held) r.TeacherPhase(&p.row);
    p.active = false;
    r.FinishRow(&p.row, p.sums, p.skipped_before);
    if (target_held) break;
    if (r.CheckpointPhase(round)) return r.Stopped();
  }
  return r.Finish();
}

}  // namespace critiq
