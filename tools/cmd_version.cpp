// `srtc info`: what this build runs on (version, BLAS library and kernel, verification).
#include <iostream>

#include "cli_common.hpp"
#include "srtc/core/version.hpp"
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
        std::cout << "{\"version\": \"" << srtc::version() << "\", \"git_revision\": \"" << srtc::git_revision()
                  << "\", \"blas_kernel\": \"" << info.kernel << "\", \"cpu\": \"" << info.cpu
                  << "\", \"blas_threads\": " << info.n_threads << ", \"kernel_verified\": " << (ok ? "true" : "false")
                  << ", \"mpi\": " << (srtc::parallel::Ranks::built_with_mpi() ? "true" : "false") << "}\n";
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
