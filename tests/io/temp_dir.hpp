#pragma once
// Helpers of the io tests: a fresh folder per test under the system temporary directory, removed
// afterwards, and the message of an expected IoError.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <string>

#include "srtc/core/error.hpp"

namespace srtc::io::testing {

class TempDir {
 public:
  TempDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    const std::string name = info ? std::string(info->test_suite_name()) + "." + info->name() : "srtc";
    path_ = std::filesystem::temp_directory_path() / ("srtc_io_" + std::to_string(::getpid()) + "_" + name);
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  std::string file(const std::string& name) const { return (path_ / name).string(); }
  const std::filesystem::path& path() const { return path_; }
  /// Number of entries in the folder (to check that nothing stray was left behind).
  int count() const {
    int n = 0;
    for ([[maybe_unused]] const auto& e : std::filesystem::directory_iterator(path_)) ++n;
    return n;
  }

 private:
  std::filesystem::path path_;
};

/// Message of the IoError thrown by f, or "" when none.
template <class F>
std::string io_error(F&& f) {
  try {
    f();
  } catch (const IoError& e) {
    return e.what();
  }
  return "";
}

}  // namespace srtc::io::testing
