// The explicit list of tasks: every task and its teacher is constructed here, by name.
// To add a task: its MJCF in models/, a <name>.{h,cc} pair here, one line in each function.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "env.h"
#include "teacher.h"

namespace critiq {

// "drawer", "push", "nav" (the paper's Stretch tasks), "coin" (its Figure 1, no physics).
const std::vector<std::string>& TaskNames();

// Throws std::runtime_error "unknown task 'x' (expected drawer, push, nav, coin)".
std::unique_ptr<Env> MakeEnv(const std::string& task, const EnvOptions& options);
std::unique_ptr<Teacher> MakeTeacher(const std::string& task, int num_options);

}  // namespace critiq
