// srtc_bench main: chooses the fast OpenBLAS kernel (re-executes with OPENBLAS_CORETYPE when the
// library would run its generic kernels), verifies it against a reference product, records the
// kernel and library in the benchmark context, then runs every registered benchmark.
//
// SRTC_NO_KERNEL_SELECTION=1 OPENBLAS_CORETYPE=Prescott srtc_bench ... measures the generic kernel.
#include <benchmark/benchmark.h>

#include <cstdio>

#include "srtc/linalg/blas.hpp"

int main(int argc, char** argv) {
  srtc::linalg::select_fast_kernel(argc, argv);  // may not return (re-exec with the kernel set)
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  const bool verified = srtc::linalg::verify_kernel();
  const srtc::linalg::BlasInfo info = srtc::linalg::blas_info();
  benchmark::AddCustomContext("blas_kernel", info.kernel);
  benchmark::AddCustomContext("blas_library", info.library);
  benchmark::AddCustomContext("blas_threads", std::to_string(info.n_threads));
  benchmark::AddCustomContext("blas_kernel_forced", info.kernel_forced ? "yes" : "no");
  benchmark::AddCustomContext("blas_kernel_verified", verified ? "yes" : "NO");
  if (!verified) std::fprintf(stderr, "srtc_bench: the BLAS kernel %s failed verification\n", info.kernel.c_str());
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return verified ? 0 : 2;
}
