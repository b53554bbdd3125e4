#pragma once
// The interaction matrix of a configuration as one library call (issue 13): stage 1 of
// pipeline::calibrate, `srtc imat` and the Python module's imat all build the calibration pupil,
// the PWFS and the VDM on it and v2s through them here, so the IM the tests check is the one that
// ships.
//
//   pupil  calibration::calibration_pupil(pupil, WFS grid, calibration): the envelope, or the
//          actual pupil at calibration.rotation_deg (the union over the angles of a table);
//   wfs    wfs::PyramidWfs on that pupil (its valid subapertures and noise variance);
//   vdm    dm::VirtualDm on that pupil (its valid actuators: the IM's candidate columns);
//   v2s    calibration::compute_interaction_matrix(wfs, vdm, calibration): push-pull columns of the
//          valid actuators, the weak ones filtered (libsrtc/doc/interaction_matrix.md).
// Not for the real-time path; throws srtc::Error subclasses on bad input.
#include <string>

#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/core/progress.hpp"
#include "srtc/dm/virtual_dm.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/imat_cache.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace srtc::pipeline {

/// The IM of a configuration and the PWFS and VDM it was measured with.
struct ImBuild {
  wfs::PyramidWfs wfs;       ///< The PWFS on the calibration pupil.
  dm::VirtualDm vdm;         ///< The VDM on the calibration pupil.
  calibration::ImResult im;  ///< v2s (n_signals x n_kept), kept, column_norms, reference, report.
  bool from_cache = false;   ///< im was read from an `srtc imat` file (io::read_cached_im).
  double time_s = 0.0;       ///< Wall-clock time of the PWFS, the VDM and the IM [s].
};

/// The IM of config (the chain in the header comment): the one cached in cache_dir when it matches
/// (io::read_cached_im: same imat_hash, signals and VDM actuators), else computed with
/// config.calibration (method, threads). cache_dir "": always computed. progress: of the IM.
ImBuild build_im(const io::Config& config, const std::string& cache_dir = "", const ProgressFn& progress = {});

/// What `srtc imat` made or found.
struct ImatFile {
  std::string path;             ///< out_dir/imat-<io::imat_hash(config)>.h5.
  bool reused = false;          ///< A valid file of the same hash was already there (not rewritten).
  io::ImatFileSummary summary;  ///< Its shape, counts, method and build time.
};

/// `srtc imat`: the IM of config (build_im) written to out_dir/imat-<hash>.h5 (io::write_imat,
/// atomic; out_dir is created), unless a valid file of the same hash is there
/// (io::read_imat_summary) and force is false: then that file is reused as it is.
ImatFile write_imat_cache(const io::Config& config, const std::string& out_dir, bool force = false,
                          const ProgressFn& progress = {});

}  // namespace srtc::pipeline
