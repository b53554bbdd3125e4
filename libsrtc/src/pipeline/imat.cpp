#include "srtc/pipeline/imat.hpp"

#include <optional>
#include <utility>

#include "srtc/core/timer.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/atomic_file.hpp"

namespace srtc::pipeline {

ImBuild build_im(const io::Config& config, const std::string& cache_dir, const ProgressFn& progress) {
  Timer timer;
  const geometry::WfsGrid grid(config.wfs.grid);
  const geometry::Map pupil = calibration::calibration_pupil(config.pupil, grid, config.calibration);
  ImBuild b{wfs::PyramidWfs(pupil, config.wfs), dm::VirtualDm(grid, pupil, config.vdm), {}, false, 0.0};
  std::optional<calibration::ImResult> cached = io::read_cached_im(cache_dir, config, b.wfs, b.vdm);
  b.from_cache = cached.has_value();
  b.im = cached ? std::move(*cached) : calibration::compute_interaction_matrix(b.wfs, b.vdm, config.calibration, progress);
  b.time_s = timer.elapsed_s();
  return b;
}

ImatFile write_imat_cache(const io::Config& config, const std::string& out_dir, bool force, const ProgressFn& progress) {
  ImatFile f;
  io::create_directories(out_dir);
  f.path = io::imat_cache_path(out_dir, config);
  if (!force) {
    if (std::optional<io::ImatFileSummary> cached = io::read_imat_summary(f.path, io::imat_hash(config))) {
      f.reused = true;
      f.summary = *cached;
      return f;
    }
  }
  const ImBuild b = build_im(config, "", progress);
  io::ImatFileSummary& s = f.summary;
  s.rows = b.im.v2s.rows();
  s.cols = b.im.v2s.cols();
  s.n_valid_subapertures = b.wfs.n_valid_subapertures();
  s.n_signals = b.wfs.n_signals();
  s.n_valid_actuators = b.vdm.n_valid();
  s.method = b.im.report.method;
  s.time_s = b.time_s;
  io::write_imat(f.path, config, b.im, b.wfs, b.vdm, s.time_s);
  return f;
}

}  // namespace srtc::pipeline
