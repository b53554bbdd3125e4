#include "srtc/io/atomic_file.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "srtc/core/error.hpp"
#include "temp_dir.hpp"

namespace srtc::io {
namespace {

using testing::TempDir;

TEST(AtomicFile, TemporaryNameAndCommit) {
  TempDir dir;
  const std::string path = dir.file("a.txt");
  AtomicFile f(path);
  EXPECT_EQ(f.temp_path().rfind(path + ".tmp." + std::to_string(::getpid()) + ".", 0), 0u) << f.temp_path();
  std::ofstream(f.temp_path()) << "hello";
  EXPECT_FALSE(std::filesystem::exists(path));
  f.commit();
  EXPECT_TRUE(f.committed());
  EXPECT_FALSE(std::filesystem::exists(f.temp_path()));
  EXPECT_EQ(read_text_file(path), "hello");
  EXPECT_THROW(f.commit(), IoError);
}

TEST(AtomicFile, ExceptionMidWriteLeavesOldContentAndNoTemporary) {
  TempDir dir;
  const std::string path = dir.file("b.txt");
  write_text_file(path, "old");
  try {
    AtomicFile f(path);
    std::ofstream(f.temp_path()) << "half of the new con";
    throw std::runtime_error("disk full");
  } catch (const std::runtime_error&) {
  }
  EXPECT_EQ(read_text_file(path), "old");
  EXPECT_EQ(dir.count(), 1);
}

TEST(AtomicFile, Errors) {
  EXPECT_THROW(write_text_file("/nonexistent-folder/x.txt", "x"), IoError);
  EXPECT_THROW(read_text_file("/nonexistent-folder/x.txt"), IoError);
  EXPECT_THROW(AtomicFile(""), IoError);
  TempDir dir;
  create_directories(dir.file("p/q/r"));
  EXPECT_TRUE(path_exists(dir.file("p/q/r")));
  std::ofstream(dir.file("file")) << "x";
  EXPECT_THROW(create_directories(dir.file("file/sub")), IoError);
}

}  // namespace
}  // namespace srtc::io
