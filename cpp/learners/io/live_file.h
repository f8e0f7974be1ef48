// DIR/live.bin: a run's live state in a memory-mapped file that Python reads with numpy.memmap
// (python/analysis/live.py), no copy and no parsing. Little-endian, fixed layout:
//
//   offset  type         field
//   0       char[8]      magic "CRQLIVE\0"
//   8       uint32       version (1)
//   12      uint32       header bytes (4096): where the rows start
//   16      uint32       state: 0 running, 1 finished, 2 stopped (resume later), 3 failed
//   20      uint32       number of columns C (at most 120)
//   24      uint64       row capacity
//   32      uint64       rows written (a row is complete before it is counted)
//   40      uint64       sequence: odd while the counters below are being written
//   48      float64[8]   counters: fraction, env_steps, teacher_env_steps, updates, episodes,
//                        wall_time_s, recent_return, recent_success
//   112     uint32       writer's process id
//   128     char[32][C]  column names (NUL-padded): metrics.csv's header
//   4096    float64[C]   rows, one per metrics.csv row, appended
//
// Counters are updated every chunk of env steps, rows once per round or iteration. A reader
// that finds a torn write (killed mid-row) sees the rows counted so far: "stopped at row k".
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace critiq {

struct LiveCounters {
  double fraction = 0.0;
  double env_steps = 0.0;
  double teacher_env_steps = 0.0;
  double updates = 0.0;
  double episodes = 0.0;
  double wall_time_s = 0.0;
  double recent_return = 0.0;   // mean return of the episodes that ended in the last chunk(s)
  double recent_success = 0.0;  // their success rate
};

enum class LiveState : uint32_t { kRunning = 0, kFinished = 1, kStopped = 2, kFailed = 3 };

class LiveFile {
 public:
  static constexpr uint32_t kHeaderBytes = 4096, kMaxColumns = 120, kNameBytes = 32;

  LiveFile() = default;
  // Creates (replaces) `path` for `capacity` rows of these columns. Throws on failure.
  LiveFile(const std::string& path, const std::vector<std::string>& columns, uint64_t capacity);
  ~LiveFile();
  LiveFile(LiveFile&& o) noexcept;
  LiveFile& operator=(LiveFile&& o) noexcept;
  LiveFile(const LiveFile&) = delete;
  LiveFile& operator=(const LiveFile&) = delete;

  bool is_open() const { return base_ != nullptr; }
  void SetCounters(const LiveCounters& c);
  // Appends a row (columns-many values); beyond the capacity rows are dropped (counted in
  // metrics.csv only).
  void AppendRow(const std::vector<double>& values);
  void SetState(LiveState s);
  uint64_t rows() const;

 private:
  void Close();
  unsigned char* base_ = nullptr;
  size_t size_ = 0;
  uint32_t columns_ = 0;
  uint64_t capacity_ = 0;
};

}  // namespace critiq
