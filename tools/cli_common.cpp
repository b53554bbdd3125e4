#include "cli_common.hpp"

#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <iostream>
#include <memory>
#include <sstream>
#include <vector>

#include "srtc/core/version.hpp"
#include "srtc/linalg/blas.hpp"

namespace srtc::cli {
namespace {
std::vector<RegisterFn>& registry() {
  static std::vector<RegisterFn> fns;
  return fns;
}
}  // namespace

Registrar::Registrar(RegisterFn fn) { registry().push_back(std::move(fn)); }

void register_all(CLI::App& app, GlobalOptions& global) {
  for (auto& fn : registry()) fn(app, global);
}

void run_guarded(GlobalOptions& global, const std::function<int()>& body) {
  try {
    global.exit_code = body();
  } catch (const srtc::Error& e) {
    std::cerr << "srtc: error: " << e.what() << "\n";
    switch (e.category()) {
      case ErrorCategory::kUsage: global.exit_code = kExitUsage; break;
      case ErrorCategory::kInvalidConfiguration: global.exit_code = kExitConfig; break;
      case ErrorCategory::kNumerical: global.exit_code = kExitNumerical; break;
      case ErrorCategory::kIo: global.exit_code = kExitIo; break;
      default: global.exit_code = kExitInternal; break;
    }
  } catch (const std::exception& e) {
    std::cerr << "srtc: internal error: " << e.what() << "\n";
    global.exit_code = kExitInternal;
  }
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

std::string json_escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\t': out += "\\t"; break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", c);
          out += buf;
        } else {
          out += c;
        }
    }
  }
  return out;
}

}  // namespace srtc::cli
