// A capped set of episode states: ReTRy's reset bank D_teacher and its D_student. Reservoir
// mode keeps a uniform sample of everything ever offered; replace mode overwrites a uniformly
// chosen state once full, so it follows the recent offers (D_student always; D_teacher unless
// bank_replace is "reservoir"). Stored states get steps = 0 and done = false: a reset gets a
// full horizon. The bank counts its states by level (the number of options already tried) for
// SampleByLevel and the log. A recurrent student's banks keep each state's History beside it.
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <stdexcept>
#include <string>
#include <vector>

#include "env.h"
#include "io/snapshot_io.h"
#include "rng.h"

namespace critiq {

inline int TriedLevel(const EnvSnapshot& s) {
  int n = 0;
  for (uint8_t t : s.tried) n += t ? 1 : 0;
  return n;
}

// What a recurrent student read before a state in its episode: the features of each earlier
// step, oldest first (steps x features floats; empty at an episode's start). A reset to the state
// replays them through the actor's GRU for its state there.
using History = std::vector<float>;

struct StateBank {
  int64_t capacity = 0;
  bool reservoir = true;
  bool histories_kept = false;  // a recurrent student's: every Offer brings the state's History
  int64_t offered = 0;
  std::vector<EnvSnapshot> items;
  std::vector<History> histories;    // histories_kept: items[i]'s, else empty
  std::vector<int64_t> level_count;  // states per level; a function of the items alone

  void Count(const EnvSnapshot& s, int64_t delta) {
    const int level = TriedLevel(s);
    if (level >= static_cast<int>(level_count.size())) level_count.resize(level + 1, 0);
    level_count[level] += delta;
  }
  void Recount() {
    level_count.clear();
    for (const EnvSnapshot& s : items) Count(s, +1);
  }
  // `history`: the state's, given exactly when histories_kept.
  void Offer(const EnvSnapshot& s, Rng& rng, const History* history = nullptr) {
    if ((history != nullptr) != histories_kept) {
      throw std::logic_error("StateBank::Offer: a history exactly when the bank keeps them");
    }
    EnvSnapshot* slot = nullptr;
    if (static_cast<int64_t>(items.size()) < capacity) {
      items.push_back(s);
      if (history) histories.push_back(*history);
      slot = &items.back();
    } else {
      const double range = reservoir ? static_cast<double>(offered + 1) : static_cast<double>(capacity);
      const auto j = static_cast<int64_t>(rng.Uniform() * range);
      if (j < capacity) {
        Count(items[j], -1);
        items[j] = s;
        if (history) histories[j] = *history;
        slot = &items[j];
      }
    }
    ++offered;
    if (slot) {
      slot->steps = 0;
      slot->done = false;
      Count(*slot, +1);
    }
  }
  // The Sample functions need a non-empty bank; the Index ones say which item they drew.
  size_t SampleIndex(Rng& rng) const {
    return static_cast<size_t>(rng.Uniform() * static_cast<double>(items.size()));
  }
  const EnvSnapshot& Sample(Rng& rng) const { return items[SampleIndex(rng)]; }
  // A level drawn uniformly among those the bank holds, then a uniform state of that level (by
  // rejection, so the draws depend on the items alone and a resumed run repeats them).
  size_t SampleIndexByLevel(Rng& rng) const {
    int present = 0;
    for (int64_t n : level_count) present += n > 0 ? 1 : 0;
    int k = std::min(present - 1, static_cast<int>(rng.Uniform() * present));
    int level = 0;
    for (; level < static_cast<int>(level_count.size()); ++level) {
      if (level_count[level] > 0 && k-- == 0) break;
    }
    for (;;) {
      const size_t i = SampleIndex(rng);
      if (TriedLevel(items[i]) == level) return i;
    }
  }
  const EnvSnapshot& SampleByLevel(Rng& rng) const { return items[SampleIndexByLevel(rng)]; }
  size_t SampleIndex(Rng& rng, bool by_level) const { return by_level ? SampleIndexByLevel(rng) : SampleIndex(rng); }
  const EnvSnapshot& Sample(Rng& rng, bool by_level) const { return items[SampleIndex(rng, by_level)]; }
  // "0.20/0.40/0.30/0.10": the share of states at each level.
  std::string LevelShares() const {
    std::string out;
    char buf[16];
    size_t levels = level_count.size();
    while (levels > 0 && level_count[levels - 1] == 0) --levels;  // as Recount would size it
    for (size_t i = 0; i < levels; ++i) {
      std::snprintf(buf, sizeof(buf), "%s%.2f", i ? "/" : "",
                    items.empty() ? 0.0 : static_cast<double>(level_count[i]) / items.size());
      out += buf;
    }
    return out;
  }
};

}  // namespace critiq
