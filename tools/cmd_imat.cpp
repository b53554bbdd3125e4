// `srtc imat CONFIG --out DIR [--method fast|brute]`: the synthetic interaction matrix of the VDM
// through the PWFS model, cached as DIR/imat-<hash>.h5 where <hash> covers the configuration
// sections that affect it (pupil, wfs, vdm, calibration). A valid cached file is reused.
// The IM and its cache are pipeline::write_imat_cache's; this file maps the flags and prints.
#include <iostream>
#include <string>

#include "cli_common.hpp"
#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/imat_cache.hpp"
#include "srtc/io/json.hpp"
#include "srtc/pipeline/imat.hpp"

namespace {
using namespace srtc;

struct ImatArgs {
  std::string config_path, out_dir, method;
  bool force = false;
};

int run_imat(const ImatArgs& args, cli::GlobalOptions& global) {
  io::Config config = io::load_config(args.config_path);
  if (!args.method.empty() && !calibration::parse(args.method, config.calibration.method))
    throw InvalidArgument("--method: expected fast or brute, got '" + args.method + "'");
  const pipeline::ImatFile made = pipeline::write_imat_cache(config, args.out_dir, args.force, cli::make_progress(global));
  const io::ImatFileSummary& s = made.summary;
  const std::string& file = made.path;
  if (global.json) {
    io::Json j = io::Json::object();
    j["file"] = file;
    j["cached"] = made.reused;
    j["imat_hash"] = io::imat_hash(config);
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
    std::cout << (made.reused ? "reused " : "wrote ") << file << "\n"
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
