// One evaluation as build/evaluate runs it: a policy chosen by name on a task (optionally under
// changed dynamics), its test episodes, and the trace, frames and final.json it writes.
#pragma once

#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "env.h"
#include "eval/evaluation.h"
#include "policy/policy.h"
#include "policy/student.h"
#include "recorder.h"
#include "teacher.h"

namespace critiq {

struct EvaluateJob {
  std::string task;                // empty: the task a policy.bin was trained for
  std::string policy = "teacher";  // see MakeNamedPolicy; a policy.bin of either view
  std::string teacher;             // a learned teacher's policy.bin for "teacher" and "searcher"
                                   // ("" = the task's scripted controller)
  int options = 0;                 // 0: the policy.bin's count, else the task's default
  int episodes = 100;
  uint64_t seed = 0;               // the test seed (contexts and start states)
  int horizon = 0;                 // 0: the task's evaluation horizon for the option count
  int random_start_steps = 0;      // uniform random actions before the policy acts
  std::string models;              // models directory ("" = the default)
  std::string perturb;             // changed dynamics, "KEY=VALUE,..." (perturbation.h)
  std::string trace;               // every step of the first trace_episodes episodes: FILE.csv
                                   // (text), else a folder of .npy arrays (NpyTrace)
  int trace_episodes = 5;
  RecordOptions render;            // frames when render.dir is set
  std::string out;                 // folder for final.json ("" = none)
  bool overwrite = false;          // replace final.json (and frames) a previous run wrote
  bool progress = true;
};

// Runs the job: validates it, evaluates, writes what it asks for. Returns final.json's content
// (also when job.out is empty). Throws one-line errors on bad input.
nlohmann::json RunEvaluateJob(EvaluateJob job);

// The one-line summary build/evaluate prints for a final.json.
std::string SummaryLine(const nlohmann::json& final_json);

// The policies evaluate knows by name: "teacher" (privileged), "searcher" or "searcher:ORDER"
// (the realizable ceiling, SearcherPolicy; ORDER is a permutation such as 2,0,1, default
// 0,1,..), "random", "zero". Returns nullptr for any other name (a policy.bin path). Throws
// on a malformed searcher order.
std::unique_ptr<Policy> MakeNamedPolicy(const std::string& name, const Env& env, const Teacher& teacher);

// Parses ORDER for `num_options` options ("2,0,1"); throws unless it is a permutation.
std::vector<int> ParseSearchOrder(const std::string& text, int num_options);

}  // namespace critiq
