#pragma once
// Shared pieces of the srtc CLI: global flags, exit codes per error category, subcommand
// registration, guarded execution, progress with ETA.
#include <CLI/CLI.hpp>
#include <functional>
#include <string>

#include "srtc/core/error.hpp"
#include "srtc/core/progress.hpp"

namespace srtc::cli {

/// Exit codes, one per error category (documented in the README).
inline constexpr int kExitOk = 0;
inline constexpr int kExitUsage = 2;           ///< Bad command line.
inline constexpr int kExitConfig = 3;          ///< Invalid configuration or argument value.
inline constexpr int kExitNumerical = 4;       ///< A numerical computation failed.
inline constexpr int kExitIo = 5;              ///< Missing, unreadable, corrupt or unwritable file.
inline constexpr int kExitValidationFailed = 6;///< `srtc validate`: the CM failed its thresholds.
inline constexpr int kExitInternal = 70;       ///< Anything else (a bug).

struct GlobalOptions {
  bool json = false;
  bool progress = false;
  int exit_code = 0;
};

using RegisterFn = std::function<void(CLI::App&, GlobalOptions&)>;
/// Each cmd_<name>.cpp defines `static srtc::cli::Registrar reg([](CLI::App& app, GlobalOptions& g) {...});`
struct Registrar {
  explicit Registrar(RegisterFn fn);
};
void register_all(CLI::App& app, GlobalOptions& global);

/// Runs body, mapping srtc::Error categories to exit codes and printing one clear line on stderr.
void run_guarded(GlobalOptions& global, const std::function<int()>& body);

/// A progress callback that prints "stage: 42% ETA 12 s" on stderr when stderr is a terminal or
/// --progress was given; empty otherwise.
ProgressFn make_progress(const GlobalOptions& global);

/// `srtc --version` text: version, git revision, BLAS kernel.
std::string version_text();

/// Minimal JSON writing helpers.
std::string json_escape(const std::string& s);

}  // namespace srtc::cli
