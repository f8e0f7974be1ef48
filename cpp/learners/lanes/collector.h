// ReTRy's and SAC's collector: student lanes, each stepping its own environment with its own
// random stream for a chunk of steps, their transitions (n-step), the states they offer to
// D_student and the episodes that ended. Lanes run in parallel; the caller merges in lane order.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "env.h"
#include "lanes/state_bank.h"
#include "nn/mlp.h"
#include "policy/student.h"
#include "rng.h"
#include "sac/replay_buffer.h"

namespace critiq {

struct EpisodeEnd {
  double ret = 0.0;
  int length = 0;
  bool success = false;
  bool from_bank = false;
  int start_tried = 0;  // options already tried at the start (bank states can have some)
};

struct Lane {
  std::unique_ptr<Env> env;
  Rng rng;
  bool in_episode = false;
  bool from_bank = false;
  int start_tried = 0;
  double ep_return = 0.0;
  int ep_length = 0;
  int burst_left = 0;  // uniform random actions still to take in this episode (burst_prob)
  // This chunk's output: n transitions (column-major; n-step ones when n_step > 1) with their
  // episode's hidden context, the states offered to D_student, the episodes that ended.
  int n = 0;
  std::vector<float> obs, act, reward, next_obs;
  std::vector<uint8_t> terminal, steps;
  std::vector<int32_t> context;
  NStepRing ring;  // n-step returns: the steps whose transition is not complete yet
  std::vector<EnvSnapshot> visited;
  int n_visited = 0;
  std::vector<EpisodeEnd> ended;
  // Hindsight (LaneSettings::hindsight): the episode so far, one step per entry, in the
  // teacher's view, and the options it has been relabelled to (the episode's own context marked).
  std::vector<float> hs_obs, hs_act, hs_reward;
  std::vector<uint8_t> hs_done;
  // A recurrent actor (CollectContext::gru): its state before the current observation, the
  // features its episode has read (a bank start's history, then its own steps); this chunk's
  // steps for the window store (observation, the state before it, first of its episode, the
  // context, taken or a bank start's replayed history, the action, reward and termination) and
  // the histories of the visited states.
  Eigen::VectorXf h;
  History history;
  int seq_n = 0;
  std::vector<float> seq_obs, seq_state, seq_act, seq_reward;
  std::vector<uint8_t> seq_first, seq_taken, seq_terminal;
  std::vector<int32_t> seq_context;
  std::vector<History> visited_history;
  // Scratch (the view the settings name).
  Eigen::VectorXf obs_now, obs_next;
  InferWorkspace ws;
  std::vector<float> x, head;
  std::vector<float> gru_ws;
};

// The settings a lane's episodes follow (from RetryConfig, retry_config.h).
struct LaneSettings {
  double reset_share = 0.5;          // share of episodes from the task's initial states
  bool by_level = true;              // bank draws: a level uniformly, then a state of it
  bool zero_velocities = true;       // bank resets zero the velocities
  int state_stride = 1;              // every k-th state is offered to D_student
  bool student_from_initial = true;  // ... only in episodes from the initial states
  double burst_prob = 0.0;           // per step: a burst of uniform actions starts
  int burst_steps = 10;              // actions per burst
  float log_std_min = -20.f, log_std_max = 2.f;  // the actor's log std clamp
  View view = View::kStudent;        // the observation the actor reads and the buffer keeps
  int start_burst_steps = 0;         // episodes from the initial states open with 0..this random actions
  // View teacher: when an episode reaches another option's success (Env::SucceedsFor), its steps
  // so far also enter the buffer as that option's episode (the one-hot swapped, ending there
  // with the success's reward): every option is learnt from the others' exploration.
  bool hindsight = false;
  // View teacher: the share of episodes that start from a state in which an option was just
  // solved (CollectContext::solved), with the context drawn among the others: what a teacher
  // meets when it takes over from a student who chose wrong.
  double switch_share = 0.0;
  // View teacher: shaping by the task's potential (Env::Potential): each step's reward in the
  // buffer gains this x (Potential(next) - Potential(now)) for the transition's context, so an
  // episode's shaped return is its own plus this x the distance it closed (a potential-based
  // shaping, Ng, Harada and Russell 1999, undiscounted: no reward for staying far; 0: none).
  // Episode returns stay the task's.
  double shaping = 0.0;
};

// What the lanes read during a chunk (nothing writes it while they run).
struct CollectContext {
  LaneSettings settings;
  const Mlp* actor = nullptr;       // the policy as of the chunk's start
  const Normalizer* norm = nullptr;
  const StateBank* bank = nullptr;  // ReTRy's D_teacher: episodes may start from it, and
                                    // visited states are offered to D_student; null for SAC
  bool random = false;              // warm-up: uniform actions
  const StateBank* solved = nullptr;  // switch_share's states; the lanes offer theirs as `visited`
  const Gru* gru = nullptr;  // a recurrent actor's GRU, as of the chunk's start (it reads the
                             // observation's first gru->input_dim() values, normalised; the Mlp
                             // reads its state); the banks then keep histories
};

// Steps the lane `steps` times, starting episodes as needed.
void Collect(Lane& l, int steps, const CollectContext& cx);

}  // namespace critiq
