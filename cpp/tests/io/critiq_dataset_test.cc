// CritiQ's dataset files: what the imitation learners write, ReTRy's head start and bank read
// back exactly, and a dataset that does not fit the task is refused by name.
#include "io/critiq_dataset.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "test_util.h"

namespace critiq {
namespace {

namespace fs = std::filesystem;

CritiqDataset ThreePairs(bool states) {
  CritiqDataset d;
  d.obs_dim = 2;
  d.act_dim = 1;
  d.obs = {1, 2, 3, 4, 5, 6};
  d.act = {0.1f, -0.2f, 0.3f};
  d.iteration = {0, 1, 1};
  d.steps_to_go = {0, 1, 0};
  d.label_weight = {1.f, 0.5f, 0.f};
  d.keep_states = states;
  d.num_options = 3;
  if (states) {
    d.states.resize(2);
    d.states[0] = {{0.5, -1.0}, {1, 0, 0}, 2, 0, false};
    d.states[1] = {{1.5, 2.0}, {1, 1, 0}, 2, 0, false};
    d.state_pair = {1, 2};
  }
  return d;
}

std::string ErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

TEST(CritiqDataset, PairsAndStatesReadBackAsWritten) {
  const fs::path dir = testutil::FreshDir("critiq_dataset_test") / "dataset";
  ThreePairs(true).Write(dir.string());
  const CritiqPairs p = ReadCritiqPairs(dir.string(), 2, 1, /*label_weights=*/true);
  ASSERT_EQ(p.obs.cols(), 3);
  EXPECT_EQ(p.obs(1, 2), 6.f);  // pair 2's second feature: columns are pairs
  EXPECT_EQ(p.act(0, 1), -0.2f);
  EXPECT_EQ(p.label_weight, (std::vector<float>{1.f, 0.5f, 0.f}));
  const std::vector<EnvSnapshot> s = ReadCritiqStates(dir.string(), 2, 3);
  ASSERT_EQ(s.size(), 2u);
  EXPECT_EQ(s[1].sim, (std::vector<double>{1.5, 2.0}));
  EXPECT_EQ(s[1].tried, (std::vector<uint8_t>{1, 1, 0}));
  EXPECT_EQ(s[1].context, 2);
}

TEST(CritiqDataset, ADatasetThatDoesNotFitIsRefusedByName) {
  const fs::path dir = testutil::FreshDir("critiq_dataset_refused") / "dataset";
  ThreePairs(false).Write(dir.string());
  EXPECT_NE(ErrorOf([&] { ReadCritiqPairs(dir.string(), 5, 1, false); }).find("this task's are 5 and 1 wide"),
            std::string::npos);
  EXPECT_NE(ErrorOf([&] { ReadCritiqStates(dir.string(), 2, 3); }).find("no state_sim.npy"), std::string::npos);
  CritiqDataset unweighted = ThreePairs(false);
  unweighted.label_weight.clear();
  const fs::path other = testutil::FreshDir("critiq_dataset_unweighted") / "dataset";
  unweighted.Write(other.string());
  EXPECT_NE(ErrorOf([&] { ReadCritiqPairs(other.string(), 2, 1, true); }).find("no label_weight.npy"),
            std::string::npos);
  CritiqDataset zero = ThreePairs(false);
  zero.label_weight = {0.f, 0.f, 0.f};
  zero.Write(other.string());
  EXPECT_NE(ErrorOf([&] { ReadCritiqPairs(other.string(), 2, 1, true); }).find("every weight is 0"),
            std::string::npos);
  ThreePairs(true).Write(other.string());
  EXPECT_NE(ErrorOf([&] { ReadCritiqStates(other.string(), 7, 3); }).find("bank_dataset '"), std::string::npos);
}

}  // namespace
}  // namespace critiq
