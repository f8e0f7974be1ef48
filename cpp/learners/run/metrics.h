// One metrics table per learner: column name -> member of its row struct and print format. It
// gives metrics.csv's header and rows (CsvHeader, CsvRow) and a row as JSON, so they never
// drift apart.
#pragma once

#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <variant>
#include <vector>

namespace critiq {

// A learner's row declared once, as the settings are: an X-macro list
//   X(type, member, "column", "format", "doc")
// gives the row struct's members (CRITIQ_ROW_MEMBER) and its table of columns in the same order
// (CRITIQ_ROW_COLUMN, with `Row` naming the struct where the list is expanded). Rows are stored
// raw in checkpoints, so a new metric is a new checkpoint version.
#define CRITIQ_ROW_MEMBER(type, member, column, format, doc) type member = 0;
#define CRITIQ_ROW_COLUMN(type, member, column, format, doc) {column, &Row::member, format},

template <typename Row>
struct Column {
  const char* name;  // grouped: "loss/critic", "eval/val_success"
  std::variant<int Row::*, int64_t Row::*, double Row::*> member;
  const char* format = "%d";  // doubles: "%.4f", "%.6g", ...; integers print whole
};

template <typename Row>
std::string CsvHeader(const std::vector<Column<Row>>& cols) {
  std::string s;
  for (const auto& c : cols) s += (s.empty() ? "" : ",") + std::string(c.name);
  return s + "\n";
}

template <typename Row>
std::string CsvRow(const std::vector<Column<Row>>& cols, const Row& r) {
  std::string s;
  char buf[64];
  for (const auto& c : cols) {
    if (!s.empty()) s += ',';
    if (auto* i = std::get_if<int Row::*>(&c.member)) {
      std::snprintf(buf, sizeof(buf), "%d", r.**i);
    } else if (auto* l = std::get_if<int64_t Row::*>(&c.member)) {
      std::snprintf(buf, sizeof(buf), "%lld", static_cast<long long>(r.**l));
    } else {
      std::snprintf(buf, sizeof(buf), c.format, r.*std::get<double Row::*>(c.member));
    }
    s += buf;
  }
  return s + "\n";
}

template <typename Row>
nlohmann::json RowJson(const std::vector<Column<Row>>& cols, const Row& r) {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& c : cols) std::visit([&](auto m) { j[c.name] = r.*m; }, c.member);
  return j;
}

// The column names and a row's values as doubles (the live file's rows).
template <typename Row>
std::vector<std::string> ColumnNames(const std::vector<Column<Row>>& cols) {
  std::vector<std::string> names;
  for (const auto& c : cols) names.push_back(c.name);
  return names;
}

template <typename Row>
std::vector<double> RowValues(const std::vector<Column<Row>>& cols, const Row& r) {
  std::vector<double> v;
  v.reserve(cols.size());
  for (const auto& c : cols) std::visit([&](auto m) { v.push_back(static_cast<double>(r.*m)); }, c.member);
  return v;
}

// metrics.csv, written and flushed row by row.
template <typename Row>
class MetricsCsv {
 public:
  MetricsCsv() = default;
  MetricsCsv(const std::string& path, const std::vector<Column<Row>>* cols) : path_(path), cols_(cols) {
    out_.open(path, std::ios::trunc);
    if (!out_) Fail();
    out_ << CsvHeader(*cols_);
    out_.flush();
    if (!out_) Fail();
  }
  bool is_open() const { return out_.is_open(); }
  void Write(const Row& r) {
    if (!out_.is_open()) return;
    out_ << CsvRow(*cols_, r);
    out_.flush();
    if (!out_) Fail();  // a full disk, say: the rows so far stay readable
  }

 private:
  [[noreturn]] void Fail() const {
    throw std::runtime_error("cannot write '" + path_ + "': " + std::strerror(errno ? errno : EIO));
  }
  std::string path_;
  const std::vector<Column<Row>>* cols_ = nullptr;
  std::ofstream out_;
};

}  // namespace critiq
