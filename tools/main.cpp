// srtc command-line tool. One file per subcommand (cmd_<name>.cpp) registers itself here.
#include <CLI/CLI.hpp>
#include <iostream>

#include "cli_common.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/version.hpp"
#include "srtc/linalg/blas.hpp"

int main(int argc, char** argv) {
  srtc::linalg::select_fast_kernel(argc, argv);
  CLI::App app{"srtc: command matrices for the METIS SCAO system, and their closed-loop validation"};
  app.require_subcommand(1);
  app.fallthrough();
  app.set_version_flag("--version", [] { return srtc::cli::version_text(); });
  srtc::cli::GlobalOptions global;
  app.add_flag("--json", global.json, "One JSON document on stdout (human text goes to stderr or is not printed)");
  app.add_flag("--progress", global.progress, "Show progress with ETA on stderr even when it is not a terminal");
  srtc::cli::register_all(app, global);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return srtc::cli::exit_on_parse_error(app, e, argc, argv);
  }
  return global.exit_code;
}
