#include "cli_common.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <memory>
#include <sstream>
#include <vector>

#include "srtc/core/problems.hpp"
#include "srtc/core/suggest.hpp"
#include "srtc/core/version.hpp"
#include "srtc/io/atomic_file.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/hdf5.hpp"
#include "srtc/io/json.hpp"
#include "srtc/linalg/blas.hpp"

extern char** environ;  // the environment a stage process inherits (run_self)

namespace srtc::cli {
namespace fs = std::filesystem;
namespace {
std::vector<RegisterFn>& registry() {
  static std::vector<RegisterFn> fns;
  return fns;
}
}  // namespace

Registrar::Registrar(RegisterFn fn) { registry().push_back(std::move(fn)); }

void register_all(CLI::App& app, GlobalOptions& global) {
  // Every option shows its default in --help (options added from here on copy this setting).
  app.option_defaults()->always_capture_default();
  for (auto& fn : registry()) fn(app, global);
  // An empty list has no default worth showing ("[]"), nor has a required option (its initial value
  // is never used).
  std::function<void(CLI::App&)> tidy = [&](CLI::App& a) {
    for (CLI::Option* o : a.get_options())
      if (o->get_default_str() == "[]" || o->get_required()) o->default_str("");
    for (CLI::App* s : a.get_subcommands([](CLI::App*) { return true; })) tidy(*s);
  };
  tidy(app);
  check_angle_options(app);
  check_finite_options(app);
}

int exit_code_of(ErrorCategory category) noexcept {
  switch (category) {
    case ErrorCategory::kUsage: return kExitUsage;
    case ErrorCategory::kInvalidConfiguration: return kExitConfig;
    case ErrorCategory::kNumerical: return kExitNumerical;
    case ErrorCategory::kIo: return kExitIo;
    case ErrorCategory::kInternal: return kExitInternal;
  }
  return kExitInternal;
}

const char* error_class_name(int exit_code) noexcept {
  switch (exit_code) {
    case kExitOk: return "ok";
    case kExitUsage: return "usage";
    case kExitConfig: return "invalid_value";
    case kExitNumerical: return "numerical";
    case kExitIo: return "io";
    case kExitValidationFailed: return "validation_failed";
    default: return "internal";
  }
}

namespace {
/// With --json, the one JSON document on stdout of a run that failed.
void print_json_error(int code, const std::string& message) {
  io::Json j = io::Json::object();
  j["ok"] = false;
  j["exit_code"] = code;
  j["error_class"] = error_class_name(code);
  j["error"] = message;
  std::cout << srtc::io::json_text(j) << "\n";
}

/// Long option names ("--out") of app, help included.
std::vector<std::string> long_names(const CLI::App& app) {
  std::vector<std::string> names;
  for (const CLI::Option* o : app.get_options())
    for (const auto& n : o->get_lnames()) names.push_back("--" + n);
  return names;
}

std::vector<const CLI::App*> subcommands_of(const CLI::App& app) {
  return app.get_subcommands([](const CLI::App* s) { return !s->get_name().empty(); });
}

std::string join(const std::vector<std::string>& v, const char* sep) {
  std::string s;
  for (std::size_t i = 0; i < v.size(); ++i) s += (i ? sep : "") + v[i];
  return s;
}
}  // namespace

std::string unknown_name_hint(const CLI::App& root, const std::vector<std::string>& args) {
  const CLI::App* cur = &root;
  for (const std::string& tok : args) {
    if (tok == "--") break;
    if (tok.starts_with("--")) {
      const std::string name = tok.substr(0, tok.find('='));
      if (cur->get_option_no_throw(name) || root.get_option_no_throw(name)) continue;
      std::vector<std::string> known = long_names(*cur);
      if (cur != &root)
        for (auto& n : long_names(root)) known.push_back(n);
      const std::string where = cur == &root ? "srtc" : "srtc " + cur->get_name();
      std::string hint = where + ": unknown option '" + name + "'";
      if (const auto best = closest_match(name, known)) hint += "; did you mean '" + *best + "'?";
      return hint + " (see " + where + " --help)";
    }
    if (tok.starts_with("-")) continue;  // short flags, negative numbers
    if (cur != &root) continue;           // a value or positional of the subcommand
    std::vector<std::string> names;
    for (const CLI::App* s : subcommands_of(root)) {
      if (s->get_name() == tok) {
        cur = s;
        break;
      }
      if (!s->get_group().empty()) names.push_back(s->get_name());  // hidden ones are not offered
    }
    if (cur != &root) continue;
    std::string hint = "unknown subcommand '" + tok + "'";
    if (const auto best = closest_match(tok, names)) hint += "; did you mean '" + *best + "'?";
    return hint + " (subcommands: " + join(names, ", ") + ")";
  }
  return "";
}

int exit_on_parse_error(CLI::App& app, const CLI::ParseError& e, int argc, const char* const* argv) {
  if (e.get_exit_code() == static_cast<int>(CLI::ExitCodes::Success)) return app.exit(e);  // --help, --version
  std::vector<std::string> args(argv + std::min(argc, 1), argv + argc);
  const bool json = std::find(args.begin(), args.end(), "--json") != args.end();
  std::string message = unknown_name_hint(app, args);
  int code = kExitUsage;
  if (message.empty()) {
    message = e.what();
    if (dynamic_cast<const CLI::ValidationError*>(&e) || dynamic_cast<const CLI::ConversionError*>(&e))
      code = kExitConfig;  // a value outside its rule is an invalid argument value, as in the library
    // `srtc analyze --json FILE` (the option's old name): say what --json is now.
    if (dynamic_cast<const CLI::ExtrasError*>(&e))
      for (std::size_t i = 0; i + 1 < args.size(); ++i)
        if (args[i] == "--json" && !args[i + 1].starts_with("-") && message.find(args[i + 1]) != std::string::npos)
          message += " (--json takes no value: it is the global flag, JSON on stdout; `srtc analyze` writes a JSON "
                     "file with --json-out FILE)";
  }
  std::cerr << "srtc: error: " << message << "\n";
  if (json) print_json_error(code, message);
  return code;
}

void run_guarded(GlobalOptions& global, const std::function<int()>& body) {
  std::string message;
  try {
    global.exit_code = body();
    return;
  } catch (const srtc::Error& e) {
    message = e.what();
    std::cerr << "srtc: error: " << message << "\n";
    global.exit_code = exit_code_of(e.category());
  } catch (const std::filesystem::filesystem_error& e) {
    message = e.what();
    std::cerr << "srtc: error: " << message << "\n";
    global.exit_code = kExitIo;
  } catch (const std::exception& e) {
    message = e.what();
    std::cerr << "srtc: internal error: " << message << "\n";
    global.exit_code = kExitInternal;
  }
  if (global.json) print_json_error(global.exit_code, message);
}

// ---- angles ----

std::string angle_problem(const std::string& text, bool allow_range, bool ordered) {
  std::vector<std::string> parts;
  {
    std::stringstream ss(text);
    for (std::string p; std::getline(ss, p, ':');) parts.push_back(p);
    if (!text.empty() && text.back() == ':') parts.push_back("");
  }
  const std::string range = "[-" + value_text(kMaxAngleDeg) + ", " + value_text(kMaxAngleDeg) + "] deg";
  if (parts.size() != 1 && !(allow_range && parts.size() == 3))
    return "got '" + text + "': expected " + std::string(allow_range ? "an angle or START:STOP:STEP" : "an angle") +
           " in degrees";
  const char* role[3] = {"START", "STOP", "STEP"};
  double v[3] = {};
  for (std::size_t i = 0; i < parts.size(); ++i) {
    const std::string what = parts.size() == 1 ? "got '" + text + "'" : role[i] + std::string(" '") + parts[i] + "' of '" + text + "'";
    const char* s = parts[i].c_str();
    char* end = nullptr;
    v[i] = std::strtod(s, &end);
    if (parts[i].empty() || end != s + parts[i].size()) return what + ": expected a number of degrees";
    if (!std::isfinite(v[i])) return what + ": expected a finite number of degrees (NaN and Inf are not angles)";
    if (i < 2 && std::abs(v[i]) > kMaxAngleDeg)
      return what + ": expected an angle within " + range + " (angles are not wrapped: give " +
             value_text(std::remainder(v[i], kTurnDeg)) + ", the same pupil angle)";
  }
  if (parts.size() == 3) {
    if (!(v[2] > 0)) return "STEP '" + parts[2] + "' of '" + text + "': expected a step > 0 deg";
    if (ordered && v[1] < v[0]) return "'" + text + "': expected STOP >= START";
  }
  return "";
}

void check_angle_options(CLI::App& app) {
  for (CLI::Option* o : app.get_options()) {
    const auto& names = o->get_lnames();
    if (!std::any_of(names.begin(), names.end(), [](const std::string& n) { return n.ends_with("-deg"); })) continue;
    const bool allow_range = o->get_type_name() == "TEXT";
    o->check(CLI::Validator(
        [allow_range](std::string& value) { return angle_problem(value, allow_range); },
        "", "angle"));
  }
  for (CLI::App* s : app.get_subcommands([](CLI::App*) { return true; })) check_angle_options(*s);
}

// ---- numbers ----

namespace {
bool parse_number(const std::string& text, double& v) {
  const char* s = text.c_str();
  char* end = nullptr;
  errno = 0;
  v = std::strtod(s, &end);
  return !text.empty() && end == s + text.size();
}

CLI::Validator number_check(double bound, bool strict, const char* name) {
  return CLI::Validator(
      [bound, strict](std::string& text) -> std::string {
        double v = 0;
        if (!parse_number(text, v)) return "expected a number, got '" + text + "'";
        if (!std::isfinite(v)) return "expected a finite number, got '" + text + "' (NaN and Inf are not accepted)";
        if (strict ? !(v > bound) : !(v >= bound))
          return "expected a number " + std::string(strict ? "> " : ">= ") + value_text(bound) + ", got " + value_text(v);
        return "";
      },
      name, name);
}
}  // namespace

CLI::Validator positive_number() { return number_check(0.0, true, "POSITIVE"); }
CLI::Validator non_negative_number() { return number_check(0.0, false, "NONNEGATIVE"); }

std::string finite_number_problem(const std::string& text) {
  double v = 0;
  if (!parse_number(text, v)) return "";  // not a number: CLI11's conversion says so
  if (!std::isfinite(v)) return "expected a finite number, got '" + text + "' (NaN and Inf are not accepted)";
  return "";
}

void check_finite_options(CLI::App& app) {
  for (CLI::Option* o : app.get_options()) {
    const auto& names = o->get_lnames();
    if (std::any_of(names.begin(), names.end(), [](const std::string& n) { return n.ends_with("-deg"); })) continue;
    if (o->get_type_name().rfind("FLOAT", 0) != 0) continue;
    o->check(CLI::Validator([](std::string& value) { return finite_number_problem(value); }, "", "finite"));
  }
  for (CLI::App* s : app.get_subcommands([](CLI::App*) { return true; })) check_finite_options(*s);
}

// ---- input files ----

void require_input(const std::string& option, const std::string& path, bool directory) {
  std::error_code ec;
  const fs::file_status st = fs::status(path, ec);
  if (!fs::exists(st))
    throw IoError(option + " " + path + ": " + (directory ? "directory" : "file") + " not found");
  if (directory && !fs::is_directory(st)) throw IoError(expected_got(option + " " + path, "a directory", "a file"));
  if (!directory && fs::is_directory(st)) throw IoError(expected_got(option + " " + path, "a file", "a directory"));
}

void require_cm_file(const std::string& option, const std::string& path) {
  require_input(option, path);
  const std::string what = option + " " + path;
  const std::string expected = "a CM written by `srtc cm` (s2m: modes x signals, or s2c)";
  if (io::is_fits_file(path)) {
    const auto hdus = io::list_fits_hdus(path);
    const io::FitsHeader& h = hdus.front().header;
    const auto& ax = hdus.front().naxes;
    const bool m2c_name = fs::path(path).stem().string().ends_with("_m2c");
    if (!h.has("CMKIND") || !h.has("NMODES"))
      throw IoError(expected_got(what, expected, m2c_name ? "an m2c file without CMKIND / NMODES" : "a FITS file without the CMKIND and NMODES keywords"));
    // The m2c beside a FITS CM carries the CM's header: n_act x n_modes (NAXIS1 = NMODES), where an
    // s2m is n_modes x n_signals (NAXIS2 = NMODES) and an s2c n_act x n_signals. Only when the shape
    // cannot tell (n_signals = n_modes) does the name FILE_m2c.fits decide.
    const std::int64_t n_modes = h.get_int("NMODES");
    const bool modal = h.get_string("CMKIND") == "modal";
    const bool is_m2c = ax.size() == 2 && ax[0] == n_modes && (m2c_name || !modal || ax[1] != n_modes);
    if (is_m2c) {
      std::string stem = fs::path(path).stem().string();
      if (m2c_name) stem.resize(stem.size() - std::string("_m2c").size());
      throw IoError(expected_got(what, expected,
                                 "the modal basis m2c (" + std::to_string(ax[1]) + " actuators x " + std::to_string(ax[0]) +
                                     " modes) that `srtc cm` writes beside a FITS CM",
                                 m2c_name ? "give the CM itself, " + (fs::path(path).parent_path() / (stem + ".fits")).string()
                                          : "give the CM file written with it (FILE.fits beside FILE_m2c.fits)"));
    }
    return;
  }
  if (io::is_hdf5_file(path)) {
    const io::Hdf5Reader r(path);
    if (r.has("s2m") || r.has("s2c")) return;
    const std::string got = r.has("s2v") && r.has("m2c") ? "a calibration file (s2v, m2c: the output of `srtc calibrate`)"
                            : r.has("m2c")               ? "an m2c file (the modal basis, no s2m)"
                            : r.has("v2s")               ? "an interaction matrix (v2s: the output of `srtc imat`)"
                                                         : "an HDF5 file with no dataset s2m or s2c";
    throw IoError(expected_got(what, expected, got, "give the .h5 or .fits file of `srtc cm`"));
  }
  throw IoError(expected_got(what, expected + " in FITS or HDF5", "neither a FITS nor an HDF5 file"));
}

// ---- batches ----

std::string bytes_text(std::uintmax_t bytes) {
  const char* unit[] = {"B", "kB", "MB", "GB", "TB"};
  double v = static_cast<double>(bytes);
  int k = 0;
  while (v >= 1000.0 && k < 4) v /= 1000.0, ++k;
  std::ostringstream os;
  os.precision(3);
  os << v << " " << unit[k];
  return os.str();
}

void check_batch(const std::string& what, long n_files, std::uintmax_t bytes_per_file, long max_files,
                 const std::string& out_path) {
  const std::uintmax_t total = static_cast<std::uintmax_t>(n_files) * bytes_per_file;
  if (n_files > max_files)
    throw InvalidArgument(expected_got(what, "at most --max-files " + std::to_string(max_files) + " files",
                                       std::to_string(n_files) + " files" +
                                           (total > 0 ? " (about " + bytes_text(total) + ")" : std::string()),
                                       "use a coarser step or a shorter range, or raise --max-files"));
  if (bytes_per_file == 0) return;
  // The free space of the file system that will hold the files: that of the nearest existing folder.
  fs::path dir = fs::absolute(out_path).parent_path();
  std::error_code ec;
  while (!dir.empty() && !fs::exists(dir, ec) && dir != dir.root_path()) dir = dir.parent_path();
  const fs::space_info space = fs::space(dir, ec);
  if (ec) return;  // unknown (e.g. a special file system): the writes will tell
  if (total > space.available)
    throw IoError(expected_got(what, "at most the " + bytes_text(space.available) + " free on " + dir.string(),
                               std::to_string(n_files) + " files of about " + bytes_text(bytes_per_file) + " = " +
                                   bytes_text(total),
                               "free some space or write elsewhere (--out)"));
}

// ---- completion ----

std::string bash_completion(const CLI::App& app) {
  const auto words = [](const CLI::App& a, bool with_values) {
    std::vector<std::string> out;
    for (const CLI::Option* o : a.get_options()) {
      if (o->get_lnames().empty()) continue;
      const bool takes_value = o->get_type_size() != 0;
      if (takes_value != with_values) continue;
      for (const auto& n : o->get_lnames()) out.push_back("--" + n);
    }
    return join(out, " ");
  };
  std::vector<std::string> subs;
  for (const CLI::App* s : subcommands_of(app))
    if (!s->get_group().empty()) subs.push_back(s->get_name());
  std::ostringstream os;
  os << "# bash completion of srtc " << srtc::version() << ", generated by `srtc completion bash` from the CLI itself.\n"
     << "# Enable: source <(srtc completion bash), or install it as\n"
     << "# <prefix>/share/bash-completion/completions/srtc (cmake --install does).\n"
     << "_srtc() {\n"
     << "  local cur=\"${COMP_WORDS[COMP_CWORD]}\" prev=\"\" sub=\"\" i\n"
     << "  ((COMP_CWORD > 0)) && prev=\"${COMP_WORDS[COMP_CWORD-1]}\"\n"
     << "  local global_flags=\"" << words(app, false) << "\"\n"
     << "  for ((i = 1; i < COMP_CWORD; i++)); do\n"
     << "    case \"${COMP_WORDS[i]}\" in -*) ;; *) sub=\"${COMP_WORDS[i]}\"; break ;; esac\n"
     << "  done\n"
     << "  if [[ -z \"$sub\" ]]; then\n"
     << "    COMPREPLY=($(compgen -W \"" << join(subs, " ") << " $global_flags\" -- \"$cur\"))\n"
     << "    return\n"
     << "  fi\n"
     << "  local flags=\"\" valued=\"\"\n"
     << "  case \"$sub\" in\n";
  for (const CLI::App* s : subcommands_of(app)) {
    os << "    " << s->get_name() << ") flags=\"" << words(*s, false) << "\"; valued=\"" << words(*s, true)
       << "\" ;;\n";
  }
  os << "  esac\n"
     << "  # After an option that takes a value, complete file names (-o default).\n"
     << "  if [[ \" $valued \" == *\" $prev \"* ]]; then COMPREPLY=(); return; fi\n"
     << "  if [[ \"$cur\" == -* ]]; then\n"
     << "    COMPREPLY=($(compgen -W \"$flags $valued $global_flags\" -- \"$cur\"))\n"
     << "  else\n"
     << "    COMPREPLY=()\n"
     << "  fi\n"
     << "}\n"
     << "complete -o default -F _srtc srtc\n";
  return os.str();
}

ProgressFn make_progress(const GlobalOptions& global) {
  if (!global.progress && !isatty(STDERR_FILENO)) return {};
  struct State {
    std::string stage;
    std::chrono::steady_clock::time_point start;
    std::chrono::steady_clock::time_point last_print;
  };
  auto state = std::make_shared<State>();
  return [state](std::string_view stage, double fraction) {
    const auto now = std::chrono::steady_clock::now();
    if (state->stage != stage) {
      if (!state->stage.empty()) std::fprintf(stderr, "\n");
      state->stage = std::string(stage);
      state->start = now;
      state->last_print = now - std::chrono::seconds(1);
    }
    if (now - state->last_print < std::chrono::milliseconds(200) && fraction < 1.0) return;
    state->last_print = now;
    const double elapsed = std::chrono::duration<double>(now - state->start).count();
    const double eta = fraction > 1e-6 ? elapsed * (1.0 - fraction) / fraction : 0.0;
    std::fprintf(stderr, "\r%s: %5.1f%%  elapsed %.1f s  ETA %.1f s   ", state->stage.c_str(), 100.0 * fraction,
                 elapsed, eta);
    if (fraction >= 1.0) {
      std::fprintf(stderr, "\n");
      state->stage.clear();
    }
    std::fflush(stderr);
  };
}

std::string version_text() {
  const auto info = srtc::linalg::blas_info();
  std::ostringstream os;
  os << "srtc " << srtc::version() << " (git " << srtc::git_revision() << ")\n"
     << "BLAS: " << info.library << "\n"
     << "BLAS kernel: " << info.kernel << (info.kernel_forced ? " (selected by OPENBLAS_CORETYPE)" : "")
     << ", CPU: " << info.cpu << ", threads: " << info.n_threads
     << (info.verified ? ", verified against a reference product" : "");
  return os.str();
}

bool check_input_provenance(const std::string& what, const std::string& expected_hash, const std::string& got_hash,
                            bool force, std::vector<std::string>* notes) {
  if (expected_hash == got_hash) return true;
  const std::string message = what + " was computed for another configuration: configuration hash '" + got_hash +
                              "' (calibration_hash), this configuration has '" + expected_hash + "'";
  if (!force)
    throw ConfigError(message + " (hint: recompute it for this configuration, or pass --force-foreign to use it anyway; "
                                "the output then says so)");
  std::cerr << "srtc: warning: --force-foreign: " << message << "\n";
  if (notes) notes->push_back("foreign input (--force-foreign): " + message);
  return false;
}

int run_self(const std::vector<std::string>& args, const StageIo& io, const std::string& caller) {
  std::vector<std::string> copy = args, env;
  for (char** e = environ; *e; ++e) {
    const std::string v = *e;
    if (io.serial && (v.rfind("OMPI_", 0) == 0 || v.rfind("PMIX_", 0) == 0 || v.rfind("PMI_", 0) == 0)) continue;
    env.push_back(v);
  }
  std::string self = "/proc/self/exe";
  std::vector<char*> argv = {self.data()}, envp;
  for (auto& a : copy) argv.push_back(a.data());
  argv.push_back(nullptr);
  for (auto& e : env) envp.push_back(e.data());
  envp.push_back(nullptr);
  int fd = -1;
  if (!io.log_path.empty()) {
    fd = ::open(io.log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
    if (fd < 0) throw IoError(caller + ": cannot open the log " + io.log_path + ": " + std::strerror(errno));
  }
  const pid_t parent = getpid();
  const pid_t pid = fork();
  if (pid < 0) {
    if (fd >= 0) ::close(fd);
    throw Error(caller + ": could not start a stage process: " + std::string(std::strerror(errno)));
  }
  if (pid == 0) {
    // Child: async-signal-safe calls only until execve.
    if (prctl(PR_SET_PDEATHSIG, SIGKILL) != 0) _exit(kExitExecFailed);
    if (getppid() != parent) _exit(kExitExecFailed);  // the parent died before prctl took effect
    if (fd >= 0 && (dup2(fd, STDOUT_FILENO) < 0 || dup2(fd, STDERR_FILENO) < 0)) _exit(kExitExecFailed);
    if (fd < 0 && io.stdout_to_stderr && dup2(STDERR_FILENO, STDOUT_FILENO) < 0) _exit(kExitExecFailed);
    execve("/proc/self/exe", argv.data(), envp.data());
    _exit(kExitExecFailed);
  }
  if (fd >= 0) ::close(fd);
  int status = 0;
  while (waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) throw Error(caller + ": lost the stage process: " + std::string(std::strerror(errno)));
  }
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return kExitInternal;
}

}  // namespace srtc::cli
