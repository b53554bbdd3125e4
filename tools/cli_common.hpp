#pragma once
// Shared pieces of the srtc CLI: global flags, exit codes per error category, subcommand
// registration, guarded execution, command-line errors with "did you mean" hints, checks of
// input files, angles and batch sizes, progress with ETA, the bash completion script.
#include <CLI/CLI.hpp>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "srtc/core/error.hpp"
#include "srtc/core/progress.hpp"

namespace srtc::cli {

/// Exit codes, one per error category (documented in the README, "Exit codes"). Every subcommand
/// gets them from the category of the error: run_guarded (srtc::Error) and exit_on_parse_error
/// (CLI11's command-line errors) are the only places that choose a code.
inline constexpr int kExitOk = 0;
inline constexpr int kExitUsage = 2;           ///< Bad command line (unknown subcommand or option, missing argument).
inline constexpr int kExitConfig = 3;          ///< Invalid configuration or argument value.
inline constexpr int kExitNumerical = 4;       ///< A numerical computation failed.
inline constexpr int kExitIo = 5;              ///< Missing, unreadable, corrupt, wrong-shape or unwritable file; disk full.
inline constexpr int kExitValidationFailed = 6;///< `srtc validate`: the CM failed its thresholds.
inline constexpr int kExitInternal = 70;       ///< Anything else (a bug).

/// The exit code of an error category, and its name in the JSON error document ("usage",
/// "invalid_value", "numerical", "io", "internal").
int exit_code_of(ErrorCategory category) noexcept;
const char* error_class_name(int exit_code) noexcept;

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
/// Registers every subcommand, then applies what all of them share: defaults shown in --help, the
/// angle checks of every `--*-deg` option (check_angle_options) and the finiteness of every other
/// number option (check_finite_options).
void register_all(CLI::App& app, GlobalOptions& global);

/// Runs body, mapping srtc::Error categories to exit codes and printing one clear line on stderr
/// (`srtc: error: ...`); with --json also one JSON document on stdout:
/// {"ok": false, "exit_code": N, "error_class": "...", "error": "..."}.
void run_guarded(GlobalOptions& global, const std::function<int()>& body);

/// The exit code and message of a CLI11 parse error: help and --version exit 0 (text on stdout);
/// an unknown subcommand or option exits kExitUsage with "did you mean ...?" when a known name is
/// near (core/suggest.hpp); a value that fails its check or does not convert exits kExitConfig;
/// any other command-line error kExitUsage.
int exit_on_parse_error(CLI::App& app, const CLI::ParseError& e, int argc, const char* const* argv);

/// The hint for an unknown subcommand or option among args (argv without the program name), or ""
/// when every subcommand and option is known. Exposed for the tests' sake.
std::string unknown_name_hint(const CLI::App& app, const std::vector<std::string>& args);

/// Largest |angle| accepted by every `--*-deg` option [deg]: one turn either way. Angles are not
/// wrapped: 372 is refused (give 12), so that a file name or a log never shows another angle than
/// the one the CM was made for.
inline constexpr double kTurnDeg = 360.0;
inline constexpr double kMaxAngleDeg = kTurnDeg;

/// The problem with an angle argument, "" when there is none: every number finite and within
/// [-kMaxAngleDeg, kMaxAngleDeg]; with allow_range also START:STOP:STEP (step > 0, and stop >=
/// start unless !ordered, for a STOP < 0 that means "automatic").
std::string angle_problem(const std::string& text, bool allow_range, bool ordered = true);

/// Adds the angle check to every option whose long name ends in "-deg" (ranges allowed where the
/// option is text, i.e. takes START:STOP:STEP).
void check_angle_options(CLI::App& app);

/// Checks of a number option that print the bound readably (CLI11's PositiveNumber and
/// NonNegativeNumber print DBL_MAX with its 309 digits) and refuse NaN and Inf; their help text
/// is the same (":POSITIVE", ":NONNEGATIVE").
CLI::Validator positive_number();
CLI::Validator non_negative_number();

/// The problem with a number option's text, "" when it is a finite number (NaN and Inf are no
/// value of any srtc option: `--shift-x-m nan` went into a CM).
std::string finite_number_problem(const std::string& text);

/// Adds the finiteness check to every floating-point option of app and its subcommands (the
/// `--*-deg` options have theirs in check_angle_options).
void check_finite_options(CLI::App& app);

/// Throws IoError (exit code 5) naming the option when path is not an existing regular file (or,
/// with directory, an existing directory): every subcommand reports a missing input the same way.
void require_input(const std::string& option, const std::string& path, bool directory = false);

/// Refuses at once a file given as a CM (`--cm`, `--initial-cm`) that is not one: an m2c file
/// (FILE_m2c.fits, or an m2c-shaped FITS), a calibration.h5 or an IM; IoError naming what it is
/// and what is expected.
void require_cm_file(const std::string& option, const std::string& path);

/// Provenance of an input file (a CM, a calibration): unless force, refuses one computed for
/// another configuration (ConfigError, exit 3, both hashes named, the hint --force-foreign);
/// with force, prints the mismatch as a warning on stderr and appends it to notes (for the
/// sheet). Returns true when the hashes match.
bool check_input_provenance(const std::string& what, const std::string& expected_hash, const std::string& got_hash,
                            bool force, std::vector<std::string>* notes = nullptr);

/// The most files one `srtc cm` run writes unless --max-files says otherwise.
inline constexpr long kDefaultMaxFiles = 1000;

/// Refuses a batch before anything is written: n_files over max_files is an InvalidArgument
/// (exit 3); n_files x bytes_per_file over the free space of the file system of out_path an
/// IoError (exit 5). what names the request in the message ("--rotation-deg 0:360:0.01").
void check_batch(const std::string& what, long n_files, std::uintmax_t bytes_per_file, long max_files,
                 const std::string& out_path);
/// "1.2 GB"-style text of a byte count.
std::string bytes_text(std::uintmax_t bytes);

/// The bash completion script of app (subcommands and their options), from the app itself so
/// that it follows every change of the CLI: `srtc completion bash`.
std::string bash_completion(const CLI::App& app);

/// A progress callback that prints "stage: 42% ETA 12 s" on stderr when stderr is a terminal or
/// --progress was given; empty otherwise.
ProgressFn make_progress(const GlobalOptions& global);

/// `srtc --version` text: version, git revision, BLAS kernel.
std::string version_text();

/// Exit status of a stage process whose exec failed (as a shell's "command not found").
inline constexpr int kExitExecFailed = 127;

/// Where a stage process of run_self writes, and with which environment.
struct StageIo {
  std::string log_path;           ///< Not "": stdout and stderr appended to this file.
  bool stdout_to_stderr = false;  ///< With no log: the stage's stdout goes to this process's stderr.
  /// Without the MPI launcher's variables (OMPI_*, PMIX_*, PMI_*): the stage is a serial srtc that
  /// never joins the MPI world of the rank that started it.
  bool serial = false;
};

/// Runs this srtc (/proc/self/exe) with args as a stage process (`srtc pipeline`, `srtc sweep`)
/// and returns its exit code (128 + signal when killed, kExitExecFailed when it could not start).
/// The stage dies with this process: the child asks the kernel for SIGKILL when its parent dies
/// (prctl PR_SET_PDEATHSIG), so a `kill -9` of the caller leaves no stage running and writing.
/// caller names the subcommand in errors (Error when fork fails or the child is lost; IoError when
/// the log cannot be opened).
int run_self(const std::vector<std::string>& args, const StageIo& io, const std::string& caller);

}  // namespace srtc::cli
