// .npy files: what WriteNpy writes, numpy reads (the header), and ReadNpyMatrix reads back
// exactly (a 1-D array as n x 1); anything but a 1-D or 2-D float32 C-order array, or a truncated
// one, is refused by name.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "io/npy.h"
#include "test_util.h"

namespace critiq {
namespace {

namespace fs = std::filesystem;

void Write(const fs::path& p, const std::string& bytes) { std::ofstream(p, std::ios::binary) << bytes; }

TEST(NpyTest, HeaderIsNumpysAndAMultipleOf64Bytes) {
  const std::string h = NpyHeader("<f4", {5, 3});
  EXPECT_EQ(h.size() % 64, 0u);
  EXPECT_EQ(h.substr(0, 6), "\x93NUMPY");
  EXPECT_NE(h.find("{'descr': '<f4', 'fortran_order': False, 'shape': (5, 3), }"), std::string::npos);
  EXPECT_EQ(h.back(), '\n');
  EXPECT_NE(NpyHeader("<i4", {7}).find("'shape': (7,)"), std::string::npos);
}

TEST(NpyTest, MatrixRoundTripsExactly) {
  const fs::path dir = testutil::FreshDir("critiq_npy_round_trip");
  std::vector<float> x(4 * 3);
  for (size_t i = 0; i < x.size(); ++i) x[i] = 0.1f * i - 0.55f;
  WriteNpy((dir / "a.npy").string(), x.data(), {4, 3});
  const NpyMatrix m = ReadNpyMatrix((dir / "a.npy").string());
  EXPECT_EQ(m.rows, 4);
  EXPECT_EQ(m.cols, 3);
  EXPECT_EQ(m.data, x);
  WriteNpy((dir / "v.npy").string(), x.data(), {12});  // one dimension: a column
  const NpyMatrix v = ReadNpyMatrix((dir / "v.npy").string());
  EXPECT_EQ(v.rows, 12);
  EXPECT_EQ(v.cols, 1);
  EXPECT_EQ(v.data, x);
  // numpy's own spelling of the header (no trailing comma, other spacing) reads the same.
  std::string dict = "{'descr':'<f4','fortran_order':False,'shape':(4,3)}";
  dict.append(118 - dict.size(), ' ');
  dict += '\n';
  std::string bytes = std::string("\x93NUMPY\x01\x00", 8) + static_cast<char>(dict.size()) + '\0' + dict;
  bytes.append(reinterpret_cast<const char*>(x.data()), x.size() * sizeof(float));
  Write(dir / "b.npy", bytes);
  EXPECT_EQ(ReadNpyMatrix((dir / "b.npy").string()).data, x);
  fs::remove_all(dir);
}

TEST(NpyTest, AnythingElseIsRefusedNamingTheFile) {
  const fs::path dir = testutil::FreshDir("critiq_npy_refused");
  const float f[6] = {1, 2, 3, 4, 5, 6};
  const double d[6] = {1, 2, 3, 4, 5, 6};
  const std::string ok = std::string(NpyHeader("<f4", {2, 3})) +
                         std::string(reinterpret_cast<const char*>(f), sizeof(f));
  struct Case {
    std::string name, bytes, needle;
  };
  const std::vector<Case> cases = {
      {"missing", "", "no such file"},
      {"not_npy", "hello world, not numpy", "not a .npy file"},
      {"double", NpyHeader("<f8", {2, 3}) + std::string(reinterpret_cast<const char*>(d), sizeof(d)), "float32"},
      {"three_d", NpyHeader("<f4", {1, 2, 3}) + std::string(reinterpret_cast<const char*>(f), sizeof(f)), "2-D"},
      {"truncated_data", ok.substr(0, ok.size() - 3), "truncated data"},
      {"extra_data", ok + "xyzw", "does not match the shape"},
      {"truncated_header", ok.substr(0, 40), "truncated header"},
      {"huge_shape", NpyHeader("<f4", {int64_t{1} << 40, int64_t{1} << 40}), "truncated data"},
  };
  for (const Case& c : cases) {
    const fs::path p = dir / (c.name + ".npy");
    if (c.name != "missing") Write(p, c.bytes);
    try {
      ReadNpyMatrix(p.string());
      ADD_FAILURE() << c.name << " was read";
    } catch (const std::runtime_error& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find(p.string()), std::string::npos) << what;
      EXPECT_NE(what.find(c.needle), std::string::npos) << c.name << ": " << what;
    }
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace critiq
