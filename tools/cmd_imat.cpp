// `srtc imat CONFIG --out DIR [--method fast|brute]`: the synthetic interaction matrix of the VDM
// through the PWFS model, cached as DIR/imat-<hash>.h5 where <hash> covers the configuration
// sections that affect it (pupil, wfs, vdm, calibration). A valid cached file is reused.
#include <filesystem>
#include <iostream>
#include <map>
#include <string>

#include "cli_common.hpp"
#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/dm/virtual_dm.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/hdf5.hpp"
#include "srtc/io/json.hpp"
#include "srtc/io/provenance.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace {
using namespace srtc;

struct ImatArgs {
  std::string config_path, out_dir, method;
  bool force = false;
};

struct ImatSummary {
  std::string file;
  bool cached = false;
  Eigen::Index rows = 0, cols = 0;
  std::int64_t n_valid_subapertures = 0, n_signals = 0, n_valid_actuators = 0;
  double time_s = 0.0;
  std::string method;
};

/// Reads the summary of a cached IM; false when the file is missing, unreadable or stale.
bool read_cached(const std::string& path, const std::string& hash, ImatSummary& s) {
  if (!std::filesystem::exists(path)) return false;
  try {
    io::Hdf5Reader r(path);
    if (io::stored_section_hash(r, "imat_hash") != hash || !r.has("v2s") || !r.has("kept")) return false;
    const Eigen::MatrixXd v2s = r.read_matrix("v2s");
    const Eigen::VectorXi kept = r.read_vector_int("kept");
    if (kept.size() != v2s.cols()) return false;
    s.rows = v2s.rows();
    s.cols = v2s.cols();
    s.n_valid_subapertures = r.int_attribute("", "n_valid_subapertures");
    s.n_signals = r.int_attribute("", "n_signals");
    s.n_valid_actuators = r.int_attribute("", "n_valid_actuators");
    s.time_s = r.double_attribute("", "time_s");
    s.method = r.string_attribute("", "method");
    return s.n_signals == s.rows;
  } catch (const Error&) {
    return false;  // corrupt or truncated: recompute
  }
}

int run_imat(const ImatArgs& args, cli::GlobalOptions& global) {
  io::Config config = io::load_config(args.config_path);
  if (!args.method.empty() && !calibration::parse(args.method, config.calibration.method))
    throw InvalidArgument("--method: expected fast or brute, got '" + args.method + "'");
  const std::string hash = io::section_hash(config, {"pupil", "wfs", "vdm", "calibration"});
  std::filesystem::create_directories(args.out_dir);
  ImatSummary s;
  s.file = (std::filesystem::path(args.out_dir) / ("imat-" + hash + ".h5")).string();
  s.cached = !args.force && read_cached(s.file, hash, s);
  if (!s.cached) {
    Timer timer;
    const geometry::WfsGrid grid(config.wfs.grid);
    const geometry::Map pupil = calibration::calibration_pupil(config.pupil, grid, config.calibration);
    wfs::PyramidWfs wfs(pupil, config.wfs);
    const dm::VirtualDm vdm(grid, pupil, config.vdm);
    const calibration::ImResult im =
        calibration::compute_interaction_matrix(wfs, vdm, config.calibration, cli::make_progress(global));
    s.rows = im.v2s.rows();
    s.cols = im.v2s.cols();
    s.n_valid_subapertures = wfs.n_valid_subapertures();
    s.n_signals = wfs.n_signals();
    s.n_valid_actuators = vdm.n_valid();
    s.method = im.report.method;
    s.time_s = timer.elapsed_s();
    io::Hdf5Writer w(s.file);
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
    w.set_attribute("", "n_valid_subapertures", static_cast<std::int64_t>(s.n_valid_subapertures));
    w.set_attribute("", "n_signals", static_cast<std::int64_t>(s.n_signals));
    w.set_attribute("", "n_valid_actuators", static_cast<std::int64_t>(s.n_valid_actuators));
    w.set_attribute("", "method", s.method);
    w.set_attribute("", "time_s", s.time_s);
    w.set_attribute("", "fft_size", static_cast<std::int64_t>(wfs.layout().n_fft));
    w.set_attribute("", "n_modulation_points", static_cast<std::int64_t>(wfs.n_modulation_points()));
    w.set_attribute("", "imat_hash", hash);
    w.set_provenance(io::make_provenance(
        io::config_hash(config), {{"method", s.method},
               {"norm_threshold", io::option_text(config.calibration.norm_threshold)},
               {"push_amplitude_m", io::option_text(config.vdm.push_amplitude_m)},
               {"calibration_pupil", std::string(calibration::to_string(config.calibration.pupil))},
               {"rotation_deg", io::option_text(config.calibration.rotation_deg)},
               {"edge_tolerance", io::option_text(config.calibration.edge_tolerance)}}));
    w.commit();
  }
  if (global.json) {
    io::Json j = io::Json::object();
    j["file"] = s.file;
    j["cached"] = s.cached;
    j["imat_hash"] = hash;
    j["config_hash"] = io::config_hash(config);
    j["shape"] = io::Json::array({static_cast<long long>(s.rows), static_cast<long long>(s.cols)});
    j["n_valid_subapertures"] = static_cast<long long>(s.n_valid_subapertures);
    j["n_signals"] = static_cast<long long>(s.n_signals);
    j["n_valid_actuators"] = static_cast<long long>(s.n_valid_actuators);
    j["n_kept"] = static_cast<long long>(s.cols);
    j["method"] = s.method;
    j["time_s"] = s.time_s;
    std::cout << srtc::io::json_text(j) << "\n";
  } else {
    std::cout << (s.cached ? "reused " : "wrote ") << s.file << "\n"
              << "  v2s " << s.rows << " x " << s.cols << " (" << s.n_signals << " signals of "
              << s.n_valid_subapertures << " valid subapertures; " << s.cols << " of " << s.n_valid_actuators
              << " VDM actuators kept), method " << s.method << ", " << s.time_s << " s\n";
  }
  return cli::kExitOk;
}

cli::Registrar reg([](CLI::App& app, cli::GlobalOptions& global) {
  auto args = std::make_shared<ImatArgs>();
  auto* cmd = app.add_subcommand("imat", "Synthetic interaction matrix of the virtual DM (cached by configuration hash)");
  cmd->add_option("config", args->config_path, "Configuration (YAML)")->required();
  cmd->add_option("--out", args->out_dir, "Folder of the cached IM (imat-<hash>.h5)")->required();
  cmd->add_option("--method", args->method, "fast (default, exact) or brute (one propagation per push)");
  cmd->add_flag("--force", args->force, "Recompute even when a valid cached IM exists");
  cmd->callback([args, &global] { cli::run_guarded(global, [&] { return run_imat(*args, global); }); });
});

}  // namespace
