// The task list.
#include "tasks.h"

#include <stdexcept>

#include "coin_search.h"
#include "drawer_search.h"
#include "navigation_search.h"
#include "pendulum.h"
#include "push_block_search.h"

namespace critiq {

const std::vector<std::string>& TaskNames() {
  static const std::vector<std::string> kNames = {"drawer", "push", "nav", "coin"};
  return kNames;
}

namespace {
[[noreturn]] void Unknown(const std::string& task) {
  std::string names;
  for (const auto& n : TaskNames()) names += (names.empty() ? "" : ", ") + n;
  throw std::runtime_error("unknown task '" + task + "' (expected " + names + ")");
}
}  // namespace

std::unique_ptr<Env> MakeEnv(const std::string& task, const EnvOptions& options) {
  if (task == "drawer") return std::make_unique<DrawerSearch>(options);
  if (task == "push") return std::make_unique<PushBlockSearch>(options);
  if (task == "nav") return std::make_unique<NavigationSearch>(options);
  if (task == "coin") return std::make_unique<CoinSearch>(options);
  if (task == "pendulum") return std::make_unique<Pendulum>(options);  // not in TaskNames()
  Unknown(task);
}

std::unique_ptr<Teacher> MakeTeacher(const std::string& task, int num_options) {
  if (task == "drawer") return std::make_unique<DrawerTeacher>(num_options);
  if (task == "push") return std::make_unique<PushTeacher>(num_options);
  if (task == "nav") return std::make_unique<NavTeacher>(num_options);
  if (task == "coin") return std::make_unique<CoinTeacher>(num_options);
  if (task == "pendulum") return std::make_unique<PendulumTeacher>();
  Unknown(task);
}

}  // namespace critiq
