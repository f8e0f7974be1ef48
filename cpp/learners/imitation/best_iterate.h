// Which iterate an imitation run returns: the best on validation (ties to the later iterate, it
// has more data), or with select_top > 0 the most successful of the top candidates over
// validation and fresh episodes together.
#pragma once

#include <cstdint>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "env.h"
#include "imitation/imitation_config.h"
#include "imitation/imitation_row.h"
#include "policy/student.h"

namespace critiq {

struct BestIterate {
  // select_top's candidates: the best iterates on validation, best first (ties: later first).
  struct Candidate {
    int32_t iteration = 0;
    std::vector<float> params;
  };
  double val_success = -1.0;  // the best validation so far
  int iteration = 0;          // its iterate, then the selected one
  std::vector<float> params;  // its weights
  std::vector<Candidate> top;

  // After `row`'s validation of `acting`; `rows` are the rows before it, one per iteration.
  void Offer(const ImitationConfig& c, const ImitationRow& row, const std::vector<ImitationRow>& rows,
             const StudentNet& acting);

  // select_top > 0: the candidates on fresh episodes (their own seed, neither validation's nor
  // the test's) with `student`'s normaliser; the most successful over validation and these
  // episodes together becomes the iterate. Returns the candidates' figures for final.json (an
  // empty list without candidates); `log` gets the one line.
  nlohmann::json Select(const ImitationConfig& c, Env& env, const StudentNet& student,
                        const std::vector<ImitationRow>& rows, const std::function<void(const std::string&)>& log);
};

}  // namespace critiq
