#include "srtc/io/imat_cache.hpp"

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <vector>

#include "srtc/core/error.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/hdf5.hpp"
#include "srtc/io/provenance.hpp"

namespace srtc::io {

std::string imat_hash(const Config& config) { return section_hash(config, {"pupil", "wfs", "vdm", "calibration"}); }

std::string imat_cache_path(const std::string& dir, const Config& config) {
  return (std::filesystem::path(dir) / ("imat-" + imat_hash(config) + ".h5")).string();
}

std::optional<ImatFileSummary> read_imat_summary(const std::string& path, const std::string& hash) {
  if (!std::filesystem::exists(path)) return std::nullopt;
  try {
    Hdf5Reader r(path);
    if (stored_section_hash(r, "imat_hash") != hash || !r.has("v2s") || !r.has("kept")) return std::nullopt;
    const Eigen::MatrixXd v2s = r.read_matrix("v2s");
    const Eigen::VectorXi kept = r.read_vector_int("kept");
    if (kept.size() != v2s.cols()) return std::nullopt;
    ImatFileSummary s;
    s.rows = v2s.rows();
    s.cols = v2s.cols();
    s.n_valid_subapertures = r.int_attribute("", "n_valid_subapertures");
    s.n_signals = r.int_attribute("", "n_signals");
    s.n_valid_actuators = r.int_attribute("", "n_valid_actuators");
    s.time_s = r.double_attribute("", "time_s");
    s.method = r.string_attribute("", "method");
    if (s.n_signals != s.rows) return std::nullopt;
    return s;
  } catch (const Error&) {
    return std::nullopt;  // corrupt or truncated: recompute
  }
}

std::optional<calibration::ImResult> read_cached_im(const std::string& dir, const Config& config,
                                                    const wfs::PyramidWfs& wfs, const dm::VirtualDm& vdm) {
  if (dir.empty()) return std::nullopt;
  const std::string hash = imat_hash(config);
  const std::string path = imat_cache_path(dir, config);
  if (!std::filesystem::exists(path)) return std::nullopt;
  try {
    Hdf5Reader r(path);
    if (stored_section_hash(r, "imat_hash") != hash) return std::nullopt;
    calibration::ImResult im;
    im.v2s = r.read_matrix("v2s");
    const Eigen::VectorXi kept = r.read_vector_int("kept");
    const Eigen::VectorXi vdm_valid = r.read_vector_int("vdm_valid_indices");
    im.column_norms = r.read_vector("column_norms");
    im.reference = r.read_vector("reference");
    const bool same_vdm = vdm_valid.size() == vdm.n_valid() &&
                          std::equal(vdm.valid_indices().begin(), vdm.valid_indices().end(), vdm_valid.data());
    if (im.v2s.rows() != wfs.n_signals() || kept.size() != im.v2s.cols() || !same_vdm) return std::nullopt;
    im.kept.assign(kept.data(), kept.data() + kept.size());
    im.report.method = "cached (" + path + ")";
    im.report.status = Status::kSuccess;  // read and checked against this PWFS and VDM
    im.report.n_valid_actuators = vdm.n_valid();
    im.report.n_kept = static_cast<int>(im.kept.size());
    im.report.n_signals = wfs.n_signals();
    im.report.n_valid_subapertures = wfs.n_valid_subapertures();
    return im;
  } catch (const Error&) {
    return std::nullopt;  // unreadable or stale: recompute
  }
}

void write_imat(const std::string& path, const Config& config, const calibration::ImResult& im,
                const wfs::PyramidWfs& wfs, const dm::VirtualDm& vdm, double time_s) {
  Hdf5Writer w(path);
  w.write("v2s", im.v2s);
  w.write("kept", im.kept);
  w.write("column_norms", im.column_norms);
  w.write("reference", im.reference);
  w.write("valid_subapertures", wfs.valid_subaperture_indices());
  std::vector<int> vdm_valid(vdm.valid_indices());
  w.write("vdm_valid_indices", vdm_valid);
  w.set_attribute("v2s", "units", "signal units per metre of OPD at the actuator");
  w.set_attribute("kept", "meaning", "indices into vdm_valid_indices of the columns of v2s");
  w.set_attribute("valid_subapertures", "meaning", "subaperture index iy + n_sub ix; signals: all Sx then all Sy");
  w.set_attribute("", "n_valid_subapertures", static_cast<std::int64_t>(wfs.n_valid_subapertures()));
  w.set_attribute("", "n_signals", static_cast<std::int64_t>(wfs.n_signals()));
  w.set_attribute("", "n_valid_actuators", static_cast<std::int64_t>(vdm.n_valid()));
  w.set_attribute("", "method", im.report.method);
  w.set_attribute("", "time_s", time_s);
  w.set_attribute("", "fft_size", static_cast<std::int64_t>(wfs.layout().n_fft));
  w.set_attribute("", "n_modulation_points", static_cast<std::int64_t>(wfs.n_modulation_points()));
  w.set_attribute("", "imat_hash", imat_hash(config));
  w.set_provenance(make_provenance(
      config_hash(config), {{"method", im.report.method},
                            {"norm_threshold", option_text(config.calibration.norm_threshold)},
                            {"push_amplitude_m", option_text(config.vdm.push_amplitude_m)},
                            {"calibration_pupil", std::string(calibration::to_string(config.calibration.pupil))},
                            {"rotation_deg", option_text(config.calibration.rotation_deg)},
                            {"edge_tolerance", option_text(config.calibration.edge_tolerance)}}));
  w.commit();
}

}  // namespace srtc::io
