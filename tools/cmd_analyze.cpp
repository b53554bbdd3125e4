// `srtc analyze --phase CUBE.fits --pupil PUPIL.fits --pixel-scale-m P [--unit nm] [--wavelength-m L]
//  [--psf-size N] [--loop-hz F] [--n-zernike J] [--json-out OUT.json] [--plots DIR]`: AOSAT's metrics (PSF, PHS, TVC,
// FRG, ZRN; libsrtc/doc/metrics.md) on residual wavefronts a user already has. The cube holds
// the frames along NAXIS3 (NAXIS1 = x, NAXIS2 = y), the pupil is a 2-D mask or transmission map
// of the same size. Frames are streamed from the file (io::FitsCubeReader, one frame in memory)
// into metrics::MetricsAccumulator.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>

#include "cli_common.hpp"
#include "srtc/core/error.hpp"
#include "srtc/io/atomic_file.hpp"
#include "srtc/io/analysis.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/json.hpp"
#include "srtc/io/summary.hpp"
#include "srtc/metrics/metrics_accumulator.hpp"

namespace {

struct AnalyzeArgs {
  std::string phase_path, pupil_path, json_path, unit = "nm";
  double pixel_scale_m = 0.0;
  double wavelength_m = 3.7e-6;  ///< METIS L band (MetricsOptions default).
  int psf_size = 512;
  double loop_hz = 1000.0;       ///< Frame rate of the cube (time axis of the report).
  int n_zernike = 21;
  std::string plots_dir;          ///< Folder of the plots (empty: none).
  double diameter_m = 0.0;        ///< D of lambda/D [m]; 0 = the pupil's outer diameter.
  double control_radius_lambda_d = 0.0;  ///< Marked on the TVC plot [lambda/D]; 0 = not marked.
};

/// Outer diameter of a pupil map: twice the distance of the farthest transmitting pixel centre
/// from the grid centre, plus one pixel [m].
double outer_diameter_m(const Eigen::MatrixXd& pupil, double pixel_m) {
  const int n = static_cast<int>(pupil.rows());
  double r2 = 0.0;
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy)
      if (pupil(iy, ix) > 0) {
        const double x = ix - 0.5 * (n - 1), y = iy - 0.5 * (n - 1);
        r2 = std::max(r2, x * x + y * y);
      }
  return (2.0 * std::sqrt(r2) + 1.0) * pixel_m;
}

/// The library's options of the analysis from the flags.
srtc::io::AnalysisOptions analysis_options(const AnalyzeArgs& a) {
  srtc::io::AnalysisOptions o;
  o.pixel_scale_m = a.pixel_scale_m;
  o.unit = a.unit;
  o.wavelength_m = a.wavelength_m;
  o.psf_size = a.psf_size;
  o.loop_hz = a.loop_hz;
  o.n_zernike = a.n_zernike;
  return o;
}

int run_analyze(const AnalyzeArgs& a, const srtc::cli::GlobalOptions& global) {
  using namespace srtc;
  cli::require_input("--phase", a.phase_path);
  cli::require_input("--pupil", a.pupil_path);
  const io::AnalysisOptions options = analysis_options(a);
  const double to_m = io::metres_per_unit(a.unit, a.wavelength_m);
  const io::FitsImage pupil = io::read_fits_image(a.pupil_path);
  // The checks of the pupil and the bounds of --n-zernike and --psf-size, before the cube is read.
  metrics::MetricsAccumulator acc = io::make_analysis(options, pupil.data, "--pupil " + a.pupil_path);
  io::FitsCubeReader cube(a.phase_path);  // streamed: one frame in memory
  const int n = static_cast<int>(pupil.data.rows());
  acc.reserve(cube.n_frames());
  const auto progress = cli::make_progress(global);
  if (cube.rows() != n || cube.cols() != n)
    throw IoError(expected_got("--phase frame size", std::to_string(n) + " x " + std::to_string(n) + " (the pupil's)",
                               std::to_string(cube.cols()) + " x " + std::to_string(cube.rows())));
  Eigen::ArrayXXd f, f_m;  // the frame as read, in metres (reused: no allocation per frame)
  // Progress on stderr (a terminal or --progress): fraction, elapsed and ETA of the N frames.
  const std::string stage = "analyze " + std::to_string(cube.n_frames()) + " frames";
  for (long k = 0; k < cube.n_frames(); ++k) {
    cube.read(k, f);
    f_m = f * to_m;
    acc.add(f_m);
    if (progress) progress(stage, static_cast<double>(k + 1) / static_cast<double>(cube.n_frames()));
  }
  if (acc.n_frames() == 0) throw IoError(expected_got("--phase " + a.phase_path, "at least one frame", "0"));
  const auto s = acc.summary();
  const std::string text = srtc::io::json_text(io::analysis_json(s, options), 2) + "\n";
  if (!a.json_path.empty()) {
    io::write_text_file(a.json_path, text);  // atomic, every step checked; the error names the file
  }
  if (!a.plots_dir.empty()) {
    sim::ValidationResult r;
    r.metrics = s;
    r.n_frames = static_cast<int>(s.n_frames);
    r.science_wavelength_m = a.wavelength_m;
    r.frame_period_s = 1.0 / a.loop_hz;
    r.pupil_pixel_m = a.pixel_scale_m;
    r.pupil = pupil.data.array();
    r.lambda_over_d_diameter_m = a.diameter_m > 0 ? a.diameter_m : outer_diameter_m(pupil.data, a.pixel_scale_m);
    r.control_radius_lambda_d = a.control_radius_lambda_d;
    r.thresholds = sim::ThresholdOptions{};  // no gate in analyze: every check off
    r.thresholds.min_strehl = r.thresholds.max_petal_piston_nm = r.thresholds.max_wavefront_rms_nm = 0.0;
    r.thresholds.max_tt_jitter_mas = r.thresholds.max_warmup_residual_ratio = 0.0;
    r.thresholds.max_dropped_fraction = -1.0;
    const auto files = io::write_analysis_plots(
        a.plots_dir, r, "srtc analyze of " + std::filesystem::path(a.phase_path).filename().string());
    if (!global.json) std::cout << "plots: " << files.size() << " files in " << a.plots_dir << "\n";
  }
  if (global.json) {
    std::cout << text;
  } else {
    std::cout << "frames " << s.n_frames << " at " << a.wavelength_m * 1e6 << " um: Strehl (peak) " << s.strehl_peak
              << ", Strehl (wavefront) " << s.strehl_wavefront << ", wavefront rms " << s.wavefront_rms_nm
              << " nm, tip-tilt jitter " << s.tt_jitter_wf_mas << " mas (wavefront), " << s.tt_jitter_psf_mas
              << " mas (PSF), " << s.fragments.size() << " fragments\n";
  }
  return cli::kExitOk;
}

srtc::cli::Registrar reg([](CLI::App& app, srtc::cli::GlobalOptions& global) {
  auto args = std::make_shared<AnalyzeArgs>();
  auto* cmd = app.add_subcommand("analyze", "AOSAT metrics (PSF, PHS, TVC, FRG, ZRN) of a residual wavefront cube");
  cmd->add_option("--phase", args->phase_path, "Residual cube (FITS, frames along NAXIS3)")->required();
  cmd->add_option("--pupil", args->pupil_path, "Pupil mask or transmission (FITS, same size)")->required();
  cmd->add_option("--pixel-scale-m", args->pixel_scale_m, "Pupil pixel size [m]")->required()->check(srtc::cli::positive_number());
  cmd->add_option("--unit", args->unit, "Unit of the cube: m, um, nm or rad (phase at the wavelength)")
      ->check(CLI::IsMember({"m", "um", "nm", "rad"}));
  cmd->add_option("--wavelength-m", args->wavelength_m, "Wavelength of the metrics [m]")->check(srtc::cli::positive_number());
  cmd->add_option("--psf-size", args->psf_size, "PSF array side [px] (pupil zero-padded, centred)")->check(srtc::cli::non_negative_number());
  cmd->add_option("--loop-hz", args->loop_hz, "Frame rate of the cube [Hz]")->check(srtc::cli::positive_number());
  cmd->add_option("--n-zernike", args->n_zernike, "Zernike coefficients (Noll j = 1..J)")->check(srtc::cli::non_negative_number());
  // Not --json: that is the global flag (JSON on stdout), which works here as everywhere.
  cmd->add_option("--json-out", args->json_path, "Also write the metrics as JSON to this file");
  cmd->add_option("--plots", args->plots_dir,
                  "Also write the plots of the validation sheet (PSF, residual maps, TVC, Zernike, fragments, sheet.png/pdf) "
                  "into this folder");
  cmd->add_option("--diameter-m", args->diameter_m, "D of lambda/D for the plots [m] (0 = the pupil's outer diameter)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--control-radius-lambda-d", args->control_radius_lambda_d,
                  "Control radius marked on the TVC plot [lambda/D] (0 = not marked)")
      ->check(CLI::NonNegativeNumber);
  cmd->callback([args, &global] { srtc::cli::run_guarded(global, [&] { return run_analyze(*args, global); }); });
});

}  // namespace
