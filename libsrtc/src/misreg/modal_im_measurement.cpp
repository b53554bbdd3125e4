#include "srtc/misreg/modal_im_measurement.hpp"

#include <cmath>

#include "srtc/core/error.hpp"

namespace srtc::misreg {

namespace {
/// Most push-pull pairs averaged per mode (a measurement of hours at 1 kHz is not a use case).
constexpr int kMaxAverage = 100000;
}  // namespace

void MeasurementOptions::validate(Problems& problems, const std::string& path) const {
  check_range(problems, join_path(path, "opd_rms_m"), opd_rms_m, 1e-12, 1e-6);
  check_range(problems, join_path(path, "n_average"), n_average, 1, kMaxAverage);
  check_range(problems, join_path(path, "optical_gain"), optical_gain, 0.01, 10.0);
}

MeasuredIm measure_modal_im(wfs::PyramidWfs& wfs, const Eigen::SparseMatrix<double>& c2p_true,
                            const Eigen::MatrixXd& m2c, const std::vector<int>& modes,
                            const MeasurementOptions& options, std::mt19937_64& rng, const ProgressFn& progress,
                            const Eigen::MatrixXd& background_opd_m) {
  Problems problems;
  options.validate(problems, "measurement");
  problems.throw_if_any("modal IM measurement options");
  const int n = wfs.layout().n_pupil;
  const Eigen::Index n_pix = Eigen::Index(n) * n;
  if (c2p_true.rows() != n_pix || c2p_true.cols() != m2c.rows())
    throw DimensionMismatch(expected_got("modal IM measurement: c2p_true",
                                         std::to_string(n_pix) + " x " + std::to_string(m2c.rows()) +
                                             " (PWFS pupil pixels x M4 actuators of m2c)",
                                         std::to_string(c2p_true.rows()) + " x " + std::to_string(c2p_true.cols())));
  for (int k : modes)
    if (k < 0 || k >= m2c.cols())
      throw InvalidArgument(expected_got("modal IM measurement: mode index", "0 .. " + std::to_string(m2c.cols() - 1),
                                         std::to_string(k)));
  const Eigen::Index n_background = background_opd_m.cols();
  if (n_background > 0 && background_opd_m.rows() != n_pix)
    throw DimensionMismatch(expected_got("modal IM measurement: background_opd_m rows",
                                         std::to_string(n_pix) + " (PWFS pupil pixels)",
                                         std::to_string(background_opd_m.rows())));
  for (Eigen::Index f = 0; f < n_background; ++f)
    if (!background_opd_m.col(f).allFinite())
      throw InvalidArgument("modal IM measurement: background_opd_m frame " + std::to_string(f) +
                            " holds a non-finite value (NaN or Inf)");
  const Eigen::Map<const Eigen::VectorXd> w(wfs.pupil().data(), n_pix);
  const double sw = w.sum();
  const bool noisy = wfs.options().noise.enabled;
  const Eigen::VectorXd var_s = noisy ? wfs.noise_variance() : Eigen::VectorXd::Zero(wfs.n_signals());

  MeasuredIm out;
  out.modes = modes;
  out.d.resize(wfs.n_signals(), static_cast<Eigen::Index>(modes.size()));
  out.noise_variance.resize(wfs.n_signals(), static_cast<Eigen::Index>(modes.size()));
  geometry::Map opd(n, n);
  for (size_t k = 0; k < modes.size(); ++k) {
    const Eigen::VectorXd b = c2p_true * m2c.col(modes[k]);  // OPD per mode unit
    const double mean = w.dot(b) / sw;
    const double rms = std::sqrt((w.array() * (b.array() - mean).square()).sum() / sw);
    if (!(rms > 0))
      throw InvalidArgument("modal IM measurement: mode " + std::to_string(modes[k]) + " has no OPD in the pupil");
    const double a = options.opd_rms_m / rms;  // a_k [mode units]
    Eigen::VectorXd acc = Eigen::VectorXd::Zero(wfs.n_signals());
    for (int r = 0; r < options.n_average; ++r) {
      for (const double sign : {+1.0, -1.0}) {
        Eigen::Map<Eigen::VectorXd> o(opd.data(), n_pix);
        o = sign * options.optical_gain * a * b;
        if (n_background > 0) o += background_opd_m.col(r % n_background);
        Eigen::ArrayXXd image = wfs.detector_image(opd);
        if (noisy) wfs.add_noise(image, rng);
        acc += sign * wfs.signals(image);
      }
    }
    out.d.col(k) = acc / (2.0 * a * options.n_average);
    out.noise_variance.col(k) = 2.0 * var_s / ((2.0 * a) * (2.0 * a) * options.n_average);
    report_progress(progress, "modal IM", double(k + 1) / double(modes.size()));
  }
  return out;
}

Eigen::VectorXd modal_optical_gains(const MeasuredIm& measured, const MeasuredIm& reference) {
  if (measured.d.rows() != reference.d.rows() || measured.d.cols() != reference.d.cols() ||
      measured.modes != reference.modes)
    throw DimensionMismatch(expected_got("modal_optical_gains: measured IM",
                                         std::to_string(reference.d.rows()) + " x " + std::to_string(reference.d.cols()) +
                                             " of the reference's modes",
                                         std::to_string(measured.d.rows()) + " x " + std::to_string(measured.d.cols())));
  Eigen::VectorXd g(reference.d.cols());
  for (Eigen::Index k = 0; k < g.size(); ++k) {
    const double n2 = reference.d.col(k).squaredNorm();
    if (!(n2 > 0))
      throw InvalidArgument("modal_optical_gains: the reference column of mode " +
                            std::to_string(reference.modes.empty() ? int(k) : reference.modes[k]) + " is zero");
    g(k) = measured.d.col(k).dot(reference.d.col(k)) / n2;
  }
  return g;
}

}  // namespace srtc::misreg
