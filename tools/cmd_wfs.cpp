// `srtc wfs CONFIG --phase PHASE.fits [--out DIR] [--noise-free]`: runs the PWFS forward model on
// an OPD map (metres, on the pupil grid, NAXIS1 = x) through the actual pupil, and writes the
// detector image (DIR/wfs_image.fits, photons, the four pupil images as on the detector) and the
// signals (DIR/wfs_signals.fits, one column, reference subtracted).
#include <filesystem>
#include <iostream>
#include <random>
#include <string>

#include "cli_common.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/json.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace {
using namespace srtc;

struct WfsArgs {
  std::string config_path, phase_path, out_dir = ".";
  bool noise_free = false;
};

int run_wfs(const WfsArgs& args, cli::GlobalOptions& global) {
  const io::Config config = io::load_config(args.config_path);
  const geometry::WfsGrid grid(config.wfs.grid);
  const geometry::SquareGrid pg = grid.pupil_grid();
  cli::require_input("--phase", args.phase_path);
  const io::FitsImage phase = io::read_fits_image(args.phase_path);
  if (phase.data.rows() != pg.n || phase.data.cols() != pg.n)
    throw IoError(expected_got("--phase " + args.phase_path, std::to_string(pg.n) + " x " + std::to_string(pg.n) +
                                                                         " pixels (the pupil grid)",
                                         std::to_string(phase.data.cols()) + " x " + std::to_string(phase.data.rows()),
                                         "the OPD [m] must be sampled on wfs.n_subapertures x "
                                         "wfs.pixels_per_subaperture pixels per side over wfs.grid_span_m"));
  const geometry::Map pupil = geometry::ElPupil(config.pupil).sample(pg);
  wfs::PyramidWfs wfs(pupil, config.wfs);
  Eigen::ArrayXXd image = wfs.detector_image(phase.data.array());
  if (!args.noise_free && config.wfs.noise.enabled) {
    std::mt19937_64 rng(static_cast<std::uint64_t>(config.wfs.noise.seed));
    wfs.add_noise(image, rng);
  }
  const Eigen::VectorXd s = wfs.signals(image);
  std::filesystem::create_directories(args.out_dir);
  const std::string image_path = (std::filesystem::path(args.out_dir) / "wfs_image.fits").string();
  const std::string signals_path = (std::filesystem::path(args.out_dir) / "wfs_signals.fits").string();
  io::FitsHeader h;
  h.set("BUNIT", "photon", "Photons per frame");
  h.set("NSUB", wfs.layout().n_sub, "Subapertures per side");
  h.set("NFFT", wfs.layout().n_fft, "FFT size of the model");
  h.set("NMOD", wfs.n_modulation_points(), "Modulation points");
  h.set("QUADS", "1=TR 2=TL 3=BL 4=BR", "Pupil images (x right, y up)");
  io::write_fits_image(image_path, Eigen::MatrixXd(image.matrix()), h);
  io::FitsHeader hs;
  hs.set("SIGNAL", std::string(wfs::to_string(config.wfs.signal)), "Signal type");
  hs.set("NVALID", wfs.n_valid_subapertures(), "Valid subapertures");
  hs.set("ORDER", "Sx block then Sy block", "Valid subapertures by index iy + nsub ix");
  io::write_fits_image(signals_path, Eigen::MatrixXd(s), hs);
  if (global.json) {
    io::Json j = io::Json::object();
    j["image"] = image_path;
    j["signals"] = signals_path;
    j["n_signals"] = static_cast<long long>(s.size());
    j["n_valid_subapertures"] = wfs.n_valid_subapertures();
    j["photons"] = image.sum();
    j["signal_rms"] = std::sqrt(s.squaredNorm() / std::max<Eigen::Index>(s.size(), 1));
    std::cout << srtc::io::json_text(j) << "\n";
  } else {
    std::cout << "wrote " << image_path << " (" << image.rows() << " x " << image.cols() << ", " << image.sum()
              << " photons) and " << signals_path << " (" << s.size() << " signals, "
              << wfs.n_valid_subapertures() << " valid subapertures)\n";
  }
  return cli::kExitOk;
}

cli::Registrar reg([](CLI::App& app, cli::GlobalOptions& global) {
  auto args = std::make_shared<WfsArgs>();
  auto* cmd = app.add_subcommand("wfs", "Run the PWFS forward model on an OPD map (FITS, metres on the pupil grid)");
  cmd->add_option("config", args->config_path, "Configuration (YAML)")->required();
  cmd->add_option("--phase", args->phase_path, "OPD map [m] on the pupil grid (FITS)")->required();
  cmd->add_option("--out", args->out_dir, "Output folder (default: current)");
  cmd->add_flag("--noise-free", args->noise_free, "Do not add photon and read noise");
  cmd->callback([args, &global] { cli::run_guarded(global, [&] { return run_wfs(*args, global); }); });
});

}  // namespace
