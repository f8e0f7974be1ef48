// The one binary Writer/Reader: values round-trip, short reads and foreign magics are refused
// naming the source, and a framed file refuses truncation, a flipped byte and another version.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "io/binary_io.h"

namespace critiq {
namespace {

constexpr Magic kTest = {'C', 'R', 'Q', 'T', 'E', 'S', 'T', '\1'};

std::string ErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

TEST(BinaryIoTest, RoundTripAndNamedFailures) {
  std::ostringstream out;
  BinaryWriter w(out);
  w.PutMagic(kTest);
  w.Put(uint32_t{3});
  w.PutVec(std::vector<float>{1.5f, -2.f});
  w.PutString("drawer");
  const std::string bytes = out.str();
  {
    std::istringstream in(bytes);
    BinaryReader r(in, "cannot load x from 'f': ");
    r.ExpectMagic(kTest, "not ours");
    EXPECT_EQ(r.ExpectVersion(3, 1), 3u);
    std::vector<float> v;
    r.GetVec(&v, 10);
    EXPECT_EQ(v, (std::vector<float>{1.5f, -2.f}));
    EXPECT_EQ(r.GetString(64), "drawer");
    EXPECT_NO_THROW(r.ExpectEof("the data"));
  }
  auto read_all = [&](const std::string& b) {
    std::istringstream in(b);
    BinaryReader r(in, "cannot load x from 'f': ");
    r.ExpectMagic(kTest, "not ours");
    r.ExpectVersion(2, 1);
  };
  EXPECT_EQ(ErrorOf([&] { read_all("CRQ"); }), "cannot load x from 'f': truncated");
  EXPECT_EQ(ErrorOf([&] { read_all("NOTOURS!xxxx"); }), "cannot load x from 'f': bad magic (not ours)");
  EXPECT_EQ(ErrorOf([&] { read_all(bytes); }),
            "cannot load x from 'f': unsupported format version 3 (this build reads version 1 to 2)");
  std::istringstream in(bytes);
  BinaryReader r(in, "p: ");
  r.ExpectMagic(kTest, "x");
  r.Get<uint32_t>();
  std::vector<float> v;
  EXPECT_NE(ErrorOf([&] { r.GetVec(&v, 1); }).find("p: corrupt: a length of 2"), std::string::npos);
}

TEST(BinaryIoTest, FramedFileRefusesDamage) {
  const std::string path = (std::filesystem::temp_directory_path() / "critiq_framed_test.bin").string();
  WriteFramedFile(path, kTest, 5, "payload bytes");
  EXPECT_EQ(ReadFramedFile(path, kTest, 5, "test file"), "payload bytes");
  EXPECT_NE(ErrorOf([&] { ReadFramedFile(path, kTest, 6, "test file"); }).find("format version 5"), std::string::npos);
  std::ifstream in(path, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  auto write = [&](const std::string& b) { std::ofstream(path, std::ios::binary | std::ios::trunc) << b; };
  write(bytes.substr(0, bytes.size() - 1));
  EXPECT_NE(ErrorOf([&] { ReadFramedFile(path, kTest, 5, "test file"); }).find("truncated"), std::string::npos);
  std::string flipped = bytes;
  flipped.back() ^= 1;
  write(flipped);
  EXPECT_NE(ErrorOf([&] { ReadFramedFile(path, kTest, 5, "test file"); }).find("checksum mismatch"), std::string::npos);
  std::filesystem::remove(path);
  EXPECT_NE(ErrorOf([&] { ReadFramedFile(path, kTest, 5, "test file"); }).find("cannot read"), std::string::npos);
}

}  // namespace
}  // namespace critiq
