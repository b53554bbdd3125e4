#pragma once
// A complete small closed-loop system for the sim tests, the validate CLI test and benchmarks:
// the 798-segment ELT pupil on a coarse PWFS grid (testing::sample_options) calibrated by the
// shipped chain, pipeline::calibrate (IM, MMSE reconstructor, force-aware KL modes of the coarse M4
// with floored variances, the symmetrised fitting cache), the CM of cm::CmUpdater at rotation 0
// and the loop inputs of pipeline::make_loop_inputs. Builds in about a second for 16 x 16
// subapertures.
#include <Eigen/Core>
#include <memory>
#include <string>

#include "srtc/basis/kl_basis.hpp"
#include "srtc/io/config.hpp"
#include "srtc/pipeline/calibrate.hpp"
#include "srtc/sim/closed_loop.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"
#include "testing/sample_systems.hpp"

namespace srtc::testing {

struct SmallLoopOptions {
  int n_subapertures = 16;
  /// Modes kept (0 = all that the pupil sees).
  int n_modes = 0;
  /// Modulation radius [lambda/D].
  double modulation_lambda_over_d = 3.0;
  /// Reconstructor regularisation alpha (baseline 0.1).
  double alpha = 0.1;
  /// r0 at 500 nm at zenith of the turbulence (and of the priors of the reconstructor and the
  /// modes) [m]. METIS has d / r0 = 0.44 m / 0.83 m = 0.5 at 2.2 um (median seeing, 30 deg); the
  /// 16 x 16 system has d = 2.5 m, so the same d / r0 needs r0(2.2 um) = 5 m, i.e. r0 = 0.8 m at
  /// 500 nm: the PWFS then works in the same (linear) regime as at full scale.
  double r0_m = 0.8;
  double L0_m = 25.0;
  double zenith_deg = 30.0;
};

/// The configuration of the small loop: the sample system of options.n_subapertures, the actual
/// pupil at rotation 0 as calibration pupil, no noise, one thread, kSmallLoopLayers layers.
io::Config small_loop_config(const SmallLoopOptions& options = {});

struct SmallLoop {
  SmallLoopOptions options;
  io::Config config;                           ///< small_loop_config(options).
  pipeline::CalibrationResult calibration;     ///< pipeline::calibrate(config).
  std::unique_ptr<SampleSystem> system;
  wfs::PyramidOptions wfs;         ///< PWFS options of the calibration (noise off): config.wfs.
  basis::ModalBasis basis;
  Eigen::MatrixXf s2m;             ///< n_modes x n_signals.
  Eigen::MatrixXf m2c;             ///< n_act x n_modes.
  wfs::BoolMap valid;              ///< Valid subapertures of the calibration.
  Eigen::SparseMatrix<double> c2p; ///< M4 on the pupil grid at rotation 0 (model IFs).

  /// Loop inputs with this CM (pipeline::make_loop_inputs): no noise, 3 layers of the median profile.
  sim::LoopInputs loop_inputs() const;
  /// OPD [m] on the pupil grid of the model M4 shape with modal coefficients a (n_modes).
  geometry::Map mode_opd(const Eigen::VectorXd& a) const;
};

std::unique_ptr<SmallLoop> make_small_loop(const SmallLoopOptions& options = {});
/// The default small loop, built once per process (the sim tests share it).
const SmallLoop& shared_small_loop();

/// The problems SimOptions::validate reports for `o` under the path "validation", as one string
/// ("" when valid): the sim tests' check that a bad key is named.
std::string validation_problems(const sim::SimOptions& o);

}  // namespace srtc::testing
