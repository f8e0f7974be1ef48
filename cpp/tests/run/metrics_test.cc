// The metrics table: header, CSV row and JSON row come from one column list and agree.
#include "run/metrics.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

namespace critiq {
namespace {

struct Row {
  int round = 0;
  int64_t env_steps = 0;
  double loss = 0.0;
  double success = 0.0;
};

const std::vector<Column<Row>>& Columns() {
  static const std::vector<Column<Row>> cols = {
      {"round", &Row::round},
      {"env_steps", &Row::env_steps},
      {"loss/critic", &Row::loss, "%.6g"},
      {"eval/success", &Row::success, "%.3f"},
  };
  return cols;
}

TEST(Metrics, HeaderRowAndJsonAgree) {
  Row r{3, 1234567890123, 0.000123456789, 0.5};
  EXPECT_EQ(CsvHeader(Columns()), "round,env_steps,loss/critic,eval/success\n");
  EXPECT_EQ(CsvRow(Columns(), r), "3,1234567890123,0.000123457,0.500\n");
  const nlohmann::json j = RowJson(Columns(), r);
  EXPECT_EQ(j.size(), Columns().size());
  EXPECT_EQ(j["round"], 3);
  EXPECT_EQ(j["env_steps"].get<int64_t>(), 1234567890123);
  EXPECT_DOUBLE_EQ(j["loss/critic"].get<double>(), 0.000123456789);  // full precision in JSON
}

TEST(Metrics, CsvFileHasTheHeaderThenOneLinePerRow) {
  const auto path = std::filesystem::temp_directory_path() / "critiq_metrics_test.csv";
  {
    MetricsCsv<Row> csv(path.string(), &Columns());
    ASSERT_TRUE(csv.is_open());
    csv.Write(Row{0, 10, 1.0, 0.0});
    csv.Write(Row{1, 20, 0.5, 1.0});
  }
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  EXPECT_EQ(ss.str(), "round,env_steps,loss/critic,eval/success\n0,10,1,0.000\n1,20,0.5,1.000\n");
  std::filesystem::remove(path);
  EXPECT_THROW(MetricsCsv<Row>("/nonexistent_dir/metrics.csv", &Columns()), std::runtime_error);
}

}  // namespace
}  // namespace critiq
