// The task interface every search task implements, with the MuJoCo plumbing they share:
// reset from a seed, frame-skipped stepping, divergence detection, teacher and student views,
// and whole-episode snapshots that restore bit for bit.
#pragma once

#include <mujoco/mujoco.h>

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "mujoco_util.h"
#include "rng.h"

namespace critiq {

// What the privileged teacher sees (context included). Layout: the task's header.
struct TeacherObs {
  Eigen::VectorXf x;
};
// What the student sees (no context; its memory flags instead). Layout: the task's header.
struct StudentObs {
  Eigen::VectorXf x;
};

// Which of the two a policy reads. Stored in policy.bin: never renumber.
enum class View : uint32_t {
  kStudent = 0,  // StudentObs: the features and the tried flags
  kTeacher = 1,  // TeacherObs: the features and the context (a learned teacher's)
};

struct EnvOptions {
  int options = 0;         // number of options (drawers, targets, rooms); 0 = task default
  int horizon = 0;         // steps before truncation; 0 = the task's training horizon
  std::string models_dir;  // where the MJCF files are; empty = DefaultModelsDir()
  // The student view ends with the tried flags (the hand-written memory); false: its features
  // alone (a student that must remember by itself, policy/student.h Memory).
  bool student_flags = true;
};

struct StepResult {
  double reward = 0.0;
  bool success = false;    // terminal: the task was solved
  bool failure = false;    // terminal: the task failed (includes diverged)
  bool diverged = false;   // terminal: the simulator produced NaN or a bad-qacc warning
  bool truncated = false;  // the horizon was reached without a terminal event
  bool collision = false;  // the robot touched the world this step (navigation)
  bool done() const { return success || failure || truncated; }
  bool terminal() const { return success || failure; }
};

// A whole episode state: simulator arrays, context, memory flags, step count.
struct EnvSnapshot {
  std::vector<double> sim;     // qpos, qvel, act, ctrl, qacc_warmstart, time
  std::vector<uint8_t> tried;  // the student's memory flags
  int context = 0;
  int steps = 0;
  bool done = false;
};

// Every task, MuJoCo-backed or not (the coin-in-a-box toy, Pendulum): episode bookkeeping, the
// two views and snapshots. Physics lives behind the Sim* hooks. A task without hidden options
// (Pendulum) has num_options() == 0: context 0, no flags, both views equal.
class Env {
 public:
  virtual ~Env() = default;
  Env(const Env&) = delete;
  Env& operator=(const Env&) = delete;

  virtual const char* name() const = 0;
  virtual int action_dim() const = 0;
  // Both views: the features, then the N flags (the student's only with student_flags).
  int teacher_obs_dim() const { return feature_dim() + num_options_; }
  int student_obs_dim() const { return feature_dim() + (student_flags_ ? num_options_ : 0); }
  virtual int eval_horizon() const = 0;  // the horizon evaluation uses (TASKS.md)

  int num_options() const { return num_options_; }
  bool student_flags() const { return student_flags_; }
  void set_student_flags(bool on) { student_flags_ = on; }
  int horizon() const { return horizon_; }
  void set_horizon(int h) { horizon_ = h; }

  // New episode: context drawn uniformly from `seed`, initial state perturbed from the same seed.
  void Reset(uint64_t seed);
  // Same, with the context given (used by tests and by per-context evaluation).
  void ResetWithContext(uint64_t seed, int context);

  // Advances one step with `action` (action_dim values, clipped to [-1, 1]; NaN -> 0).
  StepResult Step(const float* action);

  void TeacherObservation(TeacherObs* obs) const { Observe(View::kTeacher, &obs->x); }
  void StudentObservation(StudentObs* obs) const { Observe(View::kStudent, &obs->x); }
  // Either view into `x` (resized): the features, then the context one-hot or the tried flags
  // (none for the student without student_flags).
  void Observe(View view, Eigen::VectorXf* x) const;
  int obs_dim(View view) const { return view == View::kTeacher ? teacher_obs_dim() : student_obs_dim(); }

  int context() const { return context_; }
  const std::vector<uint8_t>& tried() const { return tried_; }
  int num_tried() const;
  int steps() const { return steps_; }
  bool done() const { return done_; }

  // Cheap: copies arrays into `snap` (reusing its storage); no allocation once sized.
  void Save(EnvSnapshot* snap) const;
  void Restore(const EnvSnapshot& snap);
  // Hindsight: whether the current state would be a success had the hidden context been
  // `context`, and what the last step `r` would have been worth then (its other events alike).
  bool SucceedsFor(int context) const { return SucceededFor(context); }
  double RewardIfSucceeded(StepResult r) const {
    r.success = true;
    return Reward(r);
  }
  // Zeroes velocities (the authors' resets kept positions, controls, context and flags).
  virtual void ZeroVelocities() = 0;
  // Shaping: a potential (minus metres to go) of a state in either view `x` (its features come
  // first) had the context been `context`; it rises as the state nears that option's success.
  // Learned teachers' rewards add its rise (retry_train --shaping). 0 for tasks without one
  // (TaskSpec::has_potential).
  virtual double Potential(const float* x, int context) const {
    (void)x;
    (void)context;
    return 0.0;
  }

 protected:
  Env(int num_options, int horizon);

  // Task hooks. Observation features exclude the trailing N flags, which Env appends
  // (goal one-hot for the teacher, tried flags for the student).
  virtual int feature_dim() const = 0;
  virtual void Features(float* out) const = 0;
  virtual void ResetSim(Rng& rng) = 0;           // a fresh episode's physical state
  virtual void ApplyAction(const float* a) = 0;  // action (clipped) -> control targets
  // Advances the physics one env step; returns false when it diverged.
  virtual bool Simulate(bool* collision) = 0;
  virtual void SaveSim(std::vector<double>* out) const = 0;
  virtual bool RestoreSim(const std::vector<double>& in) = 0;  // false: size mismatch
  virtual void UpdateTried() = 0;                // set tried_[i] once option i has been tried
  virtual bool SucceededFor(int context) const = 0;  // the state solves the task for that context
  virtual bool Failed() const = 0;
  virtual double Reward(const StepResult& r) const = 0;

  int num_options_;
  int horizon_;
  bool student_flags_ = true;
  int context_ = 0;
  std::vector<uint8_t> tried_;
  int steps_ = 0;
  bool done_ = false;

 private:
  std::vector<float> clipped_;
};

// The MuJoCo plumbing the Stretch tasks share: frame-skipped mj_step, divergence detection
// (NaN, bad-qacc and full-buffer warnings end the episode as `diverged`), array snapshots.
class MujocoEnv : public Env {
 public:
  int frame_skip() const { return frame_skip_; }
  double dt() const { return frame_skip_ * model_->opt.timestep; }
  const mjModel* model() const { return model_.get(); }
  const mjData* data() const { return data_.get(); }
  // For robustness tests that change the dynamics (perturbation.h) before an evaluation.
  mjModel* mutable_model() { return model_.get(); }
  void ZeroVelocities() override;
  // Writes a snapshot's simulator arrays into any mjData of this model (benchmarks replay raw
  // mj_step from them). Returns false on a size mismatch.
  static bool LoadSimState(const mjModel* m, const std::vector<double>& sim, mjData* d);
  // The contact gate (on by default): a physics step in which no geom pair that may collide
  // is within reach (bounding spheres, or one geom's sphere against the other's box or plane;
  // margins and a millimetre of slack added) runs with MuJoCo's collision detection disabled.
  // MuJoCo would find no contact there either, so the numbers are the same bit for bit; what
  // goes is the broadphase, most of an mj_step on navigation. Off: every step runs
  // mj_collision. Models with free or ball joints (push's block) are never gated (env.cc says
  // why).
  void set_contact_gate(bool on) { contact_gate_ = on && !gate_pairs_.empty() && !gate_never_; }
  bool contact_gate() const { return contact_gate_; }
  // Physics steps run so far, and how many of them the gate let skip collision detection.
  int64_t substeps() const { return substeps_; }
  int64_t gated_substeps() const { return gated_substeps_; }

 protected:
  MujocoEnv(UniqueMjModel model, int num_options, int frame_skip, int horizon);
  virtual void ResetState(Rng& rng) = 0;         // qpos/ctrl of a fresh episode (data is reset)
  virtual void BeforeSubstep() {}                // per-physics-step control (base velocities)
  virtual bool SubstepCollision() const { return false; }  // after mj_step: robot hit the world

  UniqueMjModel model_;
  UniqueMjData data_;
  int frame_skip_;

 private:
  void ResetSim(Rng& rng) final;
  bool Simulate(bool* collision) final;
  void SaveSim(std::vector<double>* out) const final;
  bool RestoreSim(const std::vector<double>& in) final;
  bool CheckDiverged() const;
  bool MayTouch() const;  // the gate's test, on the current geom_xpos/geom_xmat
  // mj_kinematics for the observations, keeping the qpos it was given: MuJoCo 2.2 normalises
  // free and ball joints' quaternions in qpos in place, so snapshots save the qpos from before
  // (raw_qpos_). A restored state then normalises them as often as the episode it came from; a
  // snapshot of the normalised qpos normalised them once more, and push's block drifted apart by
  // rounding (67 steps after the restore, in one measured episode).
  void Kinematics();
  std::vector<mjtNum> raw_qpos_;

  // Geom pairs MuJoCo may test: different weld bodies, contype/conaffinity compatible.
  std::vector<std::pair<int, int>> gate_pairs_;
  // Explicit <pair>s, a pair of planes, quaternions in qpos or mocap bodies: never gated.
  bool gate_never_ = false;
  bool contact_gate_ = false;
  int gate_wait_ = 0, gate_backoff_ = 0;  // steps before the next test, and the next wait
  int64_t substeps_ = 0, gated_substeps_ = 0;
};

// A task's horizons at an option count n. The evaluation horizon grows by per_option steps for
// every option beyond the default, enough for the realizable searcher (the teacher told only
// the tried flags, evaluate --policy searcher) in its best order to succeed in >= 99% of the
// episodes at every supported count; the training horizon keeps its ratio to it. The rule and
// its measurements: docs/tasks.md.
struct HorizonRule {
  int train = 0, eval = 0;  // steps at the default option count (TASKS.md, or as docs/tasks.md says)
  int per_option = 0;       // evaluation steps per option beyond the default
  int default_options = 0;
  constexpr int Eval(int n) const { return eval + per_option * (n - default_options); }
  constexpr int Train(int n) const { return train * Eval(n) / eval; }
};

// Validates an option count against a task's range; throws with the task's name.
int CheckOptions(const char* task, int requested, int default_n, int min_n, int max_n);

}  // namespace critiq
