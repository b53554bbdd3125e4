// `srtc info`: what this build runs on (version, BLAS library and kernel, verification).
#include <iostream>

#include "cli_common.hpp"
#include "srtc/core/version.hpp"
#include "srtc/io/json.hpp"
#include "srtc/linalg/blas.hpp"
#include "srtc/parallel/ranks.hpp"

namespace {
srtc::cli::Registrar reg([](CLI::App& app, srtc::cli::GlobalOptions& global) {
  auto* cmd = app.add_subcommand("info", "Print the version, the BLAS kernel in use and verify it");
  cmd->callback([&global] {
    srtc::cli::run_guarded(global, [&global] {
      const bool ok = srtc::linalg::verify_kernel();
      const auto info = srtc::linalg::blas_info();
      if (global.json) {
        srtc::io::Json j = srtc::io::Json::object();
        j["version"] = srtc::version();
        j["git_revision"] = srtc::git_revision();
        j["blas_kernel"] = info.kernel;
        j["cpu"] = info.cpu;
        j["blas_threads"] = info.n_threads;
        j["kernel_verified"] = ok;
        j["mpi"] = srtc::parallel::Ranks::built_with_mpi();
        std::cout << srtc::io::json_text(j) << "\n";
      } else {
        std::cout << srtc::cli::version_text() << "\n"
                  << "MPI: " << (srtc::parallel::Ranks::built_with_mpi() ? "yes (Open MPI; mpirun -np N spreads angle-table builds)" : "no (serial only)")
                  << "\n";
      }
      return ok ? 0 : srtc::cli::kExitNumerical;
    });
  });
});
}  // namespace
