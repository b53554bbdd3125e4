#pragma once
// The interaction-matrix cache of `srtc imat` (DIR/imat-<hash>.h5), read by `srtc calibrate
// --imat-cache` and `srtc pipeline`: <hash> = section_hash(config, {pupil, wfs, vdm, calibration}),
// the sections that change the IM. The file holds v2s, kept, column_norms, reference,
// valid_subapertures, vdm_valid_indices and the root attributes listed in
// libsrtc/doc/file_formats.md; written atomically.
#include <optional>
#include <string>

#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/dm/virtual_dm.hpp"
#include "srtc/io/config.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace srtc::io {

/// section_hash(config, {"pupil", "wfs", "vdm", "calibration"}): what the IM depends on.
std::string imat_hash(const Config& config);

/// DIR/imat-<imat_hash(config)>.h5.
std::string imat_cache_path(const std::string& dir, const Config& config);

/// What a cached IM file says of itself (root attributes and the shape of v2s).
struct ImatFileSummary {
  long long rows = 0, cols = 0;
  long long n_valid_subapertures = 0, n_signals = 0, n_valid_actuators = 0;
  double time_s = 0.0;
  std::string method;
};

/// The summary of path when it is a readable IM file of hash whose v2s has one column per kept
/// actuator and the rows its n_signals attribute says; nothing when it is missing, stale (another hash), unreadable or
/// inconsistent (the IM is then recomputed).
std::optional<ImatFileSummary> read_imat_summary(const std::string& path, const std::string& hash);

/// The IM cached in dir for config when it is there, was made from the same sections (its
/// imat_hash) and matches the PWFS signals and VDM actuators given (wfs.n_signals() rows, the same
/// vdm.valid_indices()); nothing otherwise. Its report.method is "cached (<path>)". dir "": nothing.
std::optional<calibration::ImResult> read_cached_im(const std::string& dir, const Config& config,
                                                    const wfs::PyramidWfs& wfs, const dm::VirtualDm& vdm);

/// Writes path (atomically) with im and what it was made with; time_s is recorded as the build time.
void write_imat(const std::string& path, const Config& config, const calibration::ImResult& im,
                const wfs::PyramidWfs& wfs, const dm::VirtualDm& vdm, double time_s);

}  // namespace srtc::io
