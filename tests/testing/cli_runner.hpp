#pragma once
// Running the built `srtc` binary from the CLI tests: its output goes to a file that the test reads.
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace srtc::testing {

/// Runs `prefix SRTC_CLI args > out 2>&1` and returns the exit code (-1 when killed by a signal).
inline int run_cli(const std::string& cli, const std::string& args, const std::filesystem::path& out,
                   const std::string& prefix = "") {
  const std::string cmd = prefix + cli + " " + args + " > " + out.string() + " 2>&1";
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

/// The whole text of a file ("" when it cannot be read).
inline std::string read_text(const std::filesystem::path& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

}  // namespace srtc::testing
