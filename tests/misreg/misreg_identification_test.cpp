// Tests of the mis-registration identification (srtc/misreg/misreg_identification.hpp) on the
// 16 x 16 small ELT: recovery of each parameter alone and of all together from the model's own IM
// (the Gauss-Newton must return the injected point to its tolerance), from the physical push-pull
// through the PWFS (model error: the VDM fit), with noise (the error within the reported
// covariance), with an optical gain; and the clear errors.
#include "srtc/misreg/misreg_identification.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <memory>
#include <random>

#include "misreg_system.hpp"
#include "srtc/core/error.hpp"
#include "srtc/misreg/modal_im_measurement.hpp"

namespace srtc::misreg {
namespace {

using testing_misreg::MisregSystem;
using Vec5 = Eigen::Matrix<double, kNumParameters, 1>;

/// Broyden's estimate of a noisy measurement agrees with the exact variant's within this many of
/// the exact estimate's standard deviations. Not within one: Broyden stops where its approximate
/// sensitivities S_B are orthogonal to the residual, S_B^T Wn r = 0, not S^T Wn r = 0, so the noise
/// moves its estimate by (S_B^T Wn S)^-1 S_B^T Wn n instead of exact's (S^T Wn S)^-1 S^T Wn n. On
/// this system, all five parameters at 0.25-0.4 edge subaperture from the start point where S_B
/// was computed, 12 draws at 2 % and at 10 % noise gave rms |broyden - exact| / sigma_exact of
/// 0.7-0.9 (shifts, magnification x), 1.2-1.3 (magnification y) and 1.7-1.8 (rotation), the same
/// at both noise levels (a property of S_B, not of the noise): 3 is that worst rms with a margin
/// for the three draws of the test.
constexpr double kBroydenAgreementStd = 3.0;

const MisregSystem& system() {
  static const MisregSystem s;
  return s;
}

/// Error of the estimate in edge units (one unit = one subaperture at the pupil edge).
Vec5 edge_error(const ParameterScale& sc, const geometry::Misregistration& est, const geometry::Misregistration& truth) {
  return sc.to_edge_units(est) - sc.to_edge_units(truth);
}

/// The injected mis-registrations: each parameter alone, then all together (edge units).
std::vector<Vec5> injections() {
  std::vector<Vec5> out;
  const double a[kNumParameters] = {0.4, -0.3, 0.35, 0.3, -0.25};
  for (int i = 0; i < kNumParameters; ++i) {
    Vec5 x = Vec5::Zero();
    x(i) = a[i];
    out.push_back(x);
  }
  Vec5 all;
  all << 0.4, -0.3, 0.35, 0.3, -0.25;
  out.push_back(all);
  return out;
}

TEST(MisregIdentification, RecoversEachParameterAndAllTogetherFromTheModelIm) {
  Identifier id(system().model_inputs(), IdentificationOptions{});
  const std::vector<int> modes = select_modes(id.model(), id.options());
  // The automatic selection gives the configured count of distinct candidates.
  ASSERT_EQ(modes.size(), static_cast<size_t>(id.options().n_modes));
  EXPECT_TRUE(std::adjacent_find(modes.begin(), modes.end()) == modes.end());
  EXPECT_LT(modes.back(), id.options().n_candidate_modes);
  const ParameterScale& sc = id.model().scale();
  for (const Vec5& x : injections()) {
    const geometry::Misregistration truth = sc.to_misregistration(x);
    const MeasuredIm m{id.model().im(truth, modes), modes, {}};
    const IdentificationResult r = id.identify(m);
    ASSERT_TRUE(r.report.converged) << r.report.message;
    const Vec5 e = edge_error(sc, r.misregistration, truth);
    // The model's own IM: the residual vanishes at the truth, so GN returns it to well within
    // 10 x its step tolerance.
    EXPECT_LT(e.cwiseAbs().maxCoeff(), 10 * id.options().tolerance_edge_subapertures) << x.transpose() << " -> " << e.transpose();
    EXPECT_NEAR(r.gains(0), 1.0, 1e-4);
    EXPECT_LT(r.report.residual_rel, 1e-4);
    EXPECT_GT(r.report.rcond, 0.0);
  }
  EXPECT_TRUE(id.cached(modes));
}

// The three ways the sensitivities follow the iterate. On the model's own IM exact and broyden
// reach the truth for every injection, broyden with one evaluation of D per iteration (counted
// through the model's c2p) where exact takes 11, and in a bounded multiple of exact's
// iterations; on the injection of all five parameters together, where the curvature of D matters,
// broyden needs fewer iterations than the fixed start-point sensitivities (the secant update adds
// the curvature they ignore). With noise, broyden stops where exact does, within a fraction of
// the estimate's standard deviation (its stationary point is that of approximate sensitivities,
// so not exactly exact's).
TEST(MisregIdentification, BroydenUpdateConvergesWithOneEvaluationPerIteration) {
  IdentificationOptions exact_o, fixed_o, broyden_o;
  exact_o.jacobian = Jacobian::kExact;
  fixed_o.jacobian = Jacobian::kFixed;
  broyden_o.jacobian = Jacobian::kBroyden;
  auto evaluations = std::make_shared<int>(0);
  const auto counted = [&evaluations](ModelInputs in) {
    auto c2p = in.c2p;
    auto n = evaluations;
    in.c2p = [c2p, n](const geometry::Misregistration& p) {
      ++*n;
      return c2p(p);
    };
    return in;
  };
  Identifier exact(counted(system().model_inputs()), exact_o), fixed(system().model_inputs(), fixed_o),
      broyden(counted(system().model_inputs()), broyden_o);
  const std::vector<int> modes = select_modes(broyden.model(), broyden.options());
  const ParameterScale& sc = broyden.model().scale();
  broyden.sensitivities(modes);  // the start point's, cached: not counted below
  exact.sensitivities(modes);
  for (const Vec5& x : injections()) {
    const geometry::Misregistration truth = sc.to_misregistration(x);
    const MeasuredIm m{broyden.model().im(truth, modes), modes, {}};
    *evaluations = 0;
    const IdentificationResult rb = broyden.identify(m);
    const int broyden_evaluations = *evaluations;
    *evaluations = 0;
    const IdentificationResult re = exact.identify(m);
    const int exact_evaluations = *evaluations;
    const IdentificationResult rf = fixed.identify(m);
    std::cout << "injected " << x.transpose() << ": broyden " << rb.report.iterations << " iterations ("
              << broyden_evaluations << " evaluations of D), exact " << re.report.iterations << " ("
              << exact_evaluations << "), fixed " << rf.report.iterations
              << (rf.report.converged ? "" : " (not converged)") << "\n";
    ASSERT_TRUE(rb.report.converged) << x.transpose() << ": " << rb.report.message;
    ASSERT_TRUE(re.report.converged) << x.transpose() << ": " << re.report.message;
    const Vec5 e = edge_error(sc, rb.misregistration, truth);
    EXPECT_LT(e.cwiseAbs().maxCoeff(), 10 * broyden.options().tolerance_edge_subapertures) << x.transpose();
    EXPECT_NEAR(rb.gains(0), 1.0, 1e-4);
    // One evaluation per iteration (iterations 2.. and the final residual), 11 for exact.
    EXPECT_EQ(broyden_evaluations, rb.report.iterations) << x.transpose();
    EXPECT_EQ(exact_evaluations, 11 * re.report.iterations) << x.transpose();
    // Superlinear, not linear, convergence: a bounded multiple of exact Gauss-Newton's iterations.
    EXPECT_LE(rb.report.iterations, 3 * re.report.iterations) << x.transpose();
  }
  {
    const geometry::Misregistration truth = sc.to_misregistration(injections().back());
    const MeasuredIm m{broyden.model().im(truth, modes), modes, {}};
    EXPECT_LT(broyden.identify(m).report.iterations, fixed.identify(m).report.iterations);
  }
  // Noisy measurements of the model IM (variances given, 10 % of the largest entry): the two
  // estimates agree within kBroydenAgreementStd of exact's sigma.
  const geometry::Misregistration truth = sc.to_misregistration(injections().back());
  const Eigen::MatrixXd d = broyden.model().im(truth, modes);
  const double sigma = 0.1 * d.cwiseAbs().maxCoeff();
  const Vec5 f = sc.natural_per_edge_unit();
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n01;
  double worst = 0;
  for (int draw = 0; draw < 3; ++draw) {
    MeasuredIm m{d, modes, Eigen::MatrixXd::Constant(d.rows(), d.cols(), sigma * sigma)};
    for (Eigen::Index j = 0; j < m.d.cols(); ++j)
      for (Eigen::Index i = 0; i < m.d.rows(); ++i) m.d(i, j) += sigma * n01(rng);
    const IdentificationResult rb = broyden.identify(m), re = exact.identify(m);
    ASSERT_TRUE(rb.report.converged && re.report.converged) << rb.report.message << re.report.message;
    const Vec5 diff = edge_error(sc, rb.misregistration, re.misregistration);
    for (int i = 0; i < kNumParameters; ++i) {
      const double ratio = std::abs(diff(i)) / (re.std_dev[i] / f(i));
      worst = std::max(worst, ratio);
      EXPECT_LT(ratio, kBroydenAgreementStd) << parameter_name(i) << " draw " << draw;
    }
    EXPECT_LE(rb.report.iterations, 3 * re.report.iterations) << "draw " << draw;
  }
  std::cout << "noisy: |broyden - exact| <= " << worst << " sigma\n";
  Jacobian j;
  EXPECT_TRUE(parse("broyden", j));
  EXPECT_EQ(j, Jacobian::kBroyden);
  EXPECT_FALSE(parse("newton", j));
}

TEST(MisregIdentification, RecoversAPhysicalPushPullMeasurement) {
  const MisregSystem& s = system();
  Identifier id(s.model_inputs(), IdentificationOptions{});
  const std::vector<int> modes = select_modes(id.model(), id.options());
  const ParameterScale& sc = id.model().scale();
  std::mt19937_64 rng(1);
  for (const Vec5& x : injections()) {
    const geometry::Misregistration truth = sc.to_misregistration(x);
    wfs::PyramidWfs pwfs = s.true_wfs(false, 0.0);
    const MeasuredIm m = measure_modal_im(pwfs, s.m4->c2p(s.grid, 0.0, truth), s.basis.m2c, modes, {}, rng);
    const IdentificationResult r = id.identify(m);
    ASSERT_TRUE(r.report.converged) << r.report.message;
    const Vec5 e = edge_error(sc, r.misregistration, truth);
    std::cout << "physical, injected " << x.transpose() << ": error [edge subap] " << e.transpose() << ", gain "
              << r.gains(0) << ", residual " << r.report.residual_rel << "\n";
    // Model error (VDM fit of M4 vs the PWFS's own propagation) at 16 x 16: the 0.05
    // subaperture with noise holds noise-free here.
    EXPECT_LT(e.cwiseAbs().maxCoeff(), 0.05) << x.transpose();
  }
  // Photon and read noise of a magnitude-8 star, one push-pull per mode, and an optical gain 0.7
  // in the measurement: within 0.05 edge subaperture still (the noisy target).
  const Vec5 x = injections().back();
  const geometry::Misregistration truth = sc.to_misregistration(x);
  const Eigen::SparseMatrix<double> c2p_true = s.m4->c2p(s.grid, 0.0, truth);
  wfs::PyramidWfs noisy = s.true_wfs(true, 8.0);
  MeasurementOptions mo;
  mo.optical_gain = 0.7;
  const MeasuredIm m = measure_modal_im(noisy, c2p_true, s.basis.m2c, modes, mo, rng);
  const IdentificationResult r = id.identify(m);
  ASSERT_TRUE(r.report.converged) << r.report.message;
  const Vec5 e = edge_error(sc, r.misregistration, truth);
  EXPECT_LT(e.cwiseAbs().maxCoeff(), 0.05);
  // The gain. The identified gain is the optical gain times the model's own scale error: the
  // model IM (through the VDM fit) is a few percent stronger than the PWFS's propagation of the
  // M4 OPD, more so for the higher-order modes of the 50-mode set, so a noise-free measurement at
  // gain 1 comes out at g1 < 1 (0.966 here), and 0.7 g1 is what the gain-0.7 measurement should
  // give. g1 is taken with the same noise weights as the noisy fit (the weights change which
  // modes' scale error dominates), from the noise-free push-pull of the same truth.
  wfs::PyramidWfs clean = s.true_wfs(false, 0.0);
  MeasuredIm m1 = measure_modal_im(clean, c2p_true, s.basis.m2c, modes, {}, rng);
  m1.noise_variance = m.noise_variance;
  const IdentificationResult r1 = id.identify(m1);
  ASSERT_TRUE(r1.report.converged) << r1.report.message;
  MeasuredIm m07 = measure_modal_im(clean, c2p_true, s.basis.m2c, modes, mo, rng);
  m07.noise_variance = m.noise_variance;
  const IdentificationResult r07 = id.identify(m07);
  ASSERT_TRUE(r07.report.converged) << r07.report.message;
  std::cout << "physical, mK 8, gain 0.7: error [edge subap] " << e.transpose() << ", gain " << r.gains(0) << " +- "
            << r.gain_std_dev(0) << "; noise-free: gain 1 -> " << r1.gains(0) << ", gain 0.7 -> " << r07.gains(0)
            << " (ratio " << r07.gains(0) / r1.gains(0) << "); 1-sigma shift x " << r.std_dev[0] / sc.subaperture_m
            << " subap\n";
  // The scale error is a few percent, not more (a model gone wrong would show here) ...
  EXPECT_NEAR(r1.gains(0), 1.0, 0.05);
  // ... the gain is proportional to the optical gain (to the PWFS's linearity over 0.7 x the push:
  // half-amplitude pushes agree to 0.6 %, modal_im_measurement_test) ...
  EXPECT_NEAR(r07.gains(0) / r1.gains(0), 0.7, 0.7 * 0.01);
  // ... and the noisy estimate is the noise-free one within 4 of its reported standard deviations.
  EXPECT_GT(r.gain_std_dev(0), 0.0);
  EXPECT_LT(std::abs(r.gains(0) - r07.gains(0)), 4 * r.gain_std_dev(0));
}

// Noise of known variance on the model's IM: the error stays within the reported covariance
// (|e_i| < 4 sigma_i for every parameter of every draw) and sigma scales with the noise.
TEST(MisregIdentification, ErrorWithNoiseIsWithinTheReportedCovariance) {
  Identifier id(system().model_inputs(), IdentificationOptions{});
  const std::vector<int> modes = select_modes(id.model(), id.options());
  const ParameterScale& sc = id.model().scale();
  Vec5 x;
  x << 0.4, -0.3, 0.35, 0.3, -0.25;
  const geometry::Misregistration truth = sc.to_misregistration(x);
  const Eigen::MatrixXd d = id.model().im(truth, modes);
  const double sigma = 0.05 * d.cwiseAbs().maxCoeff();  // 5 % of the largest entry: a faint star
  std::mt19937_64 rng(3);
  std::normal_distribution<double> n01;
  double sd_shift = 0;
  for (int draw = 0; draw < 4; ++draw) {
    MeasuredIm m{d, modes, Eigen::MatrixXd::Constant(d.rows(), d.cols(), sigma * sigma)};
    for (Eigen::Index j = 0; j < m.d.cols(); ++j)
      for (Eigen::Index i = 0; i < m.d.rows(); ++i) m.d(i, j) += sigma * n01(rng);
    const IdentificationResult r = id.identify(m);
    ASSERT_TRUE(r.report.converged) << r.report.message;
    EXPECT_TRUE(r.report.noise_given);
    const geometry::Misregistration& e = r.misregistration;
    const double err[kNumParameters] = {e.shift_x_m - truth.shift_x_m, e.shift_y_m - truth.shift_y_m,
                                        e.rotation_deg - truth.rotation_deg, e.magnification_x - truth.magnification_x,
                                        e.magnification_y - truth.magnification_y};
    for (int i = 0; i < kNumParameters; ++i) {
      EXPECT_GT(r.std_dev[i], 0.0) << parameter_name(i);
      EXPECT_LT(std::abs(err[i]), 4 * r.std_dev[i]) << parameter_name(i) << " draw " << draw;
    }
    // The residual-based noise estimate finds the injected sigma.
    EXPECT_NEAR(r.report.noise_sigma, sigma, 0.1 * sigma);
    sd_shift = r.std_dev[0];
  }
  std::cout << "noise sigma " << sigma << ": 1-sigma shift " << sd_shift / sc.subaperture_m << " subaperture\n";
  // The same fit without the variances: the covariance from the residual agrees within 10 %.
  MeasuredIm m{d, modes, {}};
  for (Eigen::Index j = 0; j < m.d.cols(); ++j)
    for (Eigen::Index i = 0; i < m.d.rows(); ++i) m.d(i, j) += sigma * n01(rng);
  const IdentificationResult r = id.identify(m);
  EXPECT_FALSE(r.report.noise_given);
  EXPECT_NEAR(r.std_dev[0], sd_shift, 0.1 * sd_shift);
}

// The noise rule of convergence: with a noisy measurement the iterate stops once its step is below
// a tenth of its standard deviation (chi^2 then changes by ~0.01 per parameter), where the absolute
// rule (1e-4 edge subaperture) goes on, or never stops: here, with a residual that is 99 % noise,
// the exact Gauss-Newton ends in a cycle of steps of 0.0005-0.003 edge subaperture (0.01-0.04
// sigma). The estimate it stops at agrees with the absolute rule's (where that converges) to a
// fraction of sigma and with the truth within the covariance; noise-free the rule never fires.
TEST(MisregIdentification, NoisyMeasurementStopsAtAFractionOfItsStandardDeviation) {
  IdentificationOptions with_rule, strict;
  strict.tolerance_std_fraction = 0.0;
  strict.max_iterations = 40;
  Identifier id(system().model_inputs(), with_rule), ids(system().model_inputs(), strict);
  const std::vector<int> modes = select_modes(id.model(), id.options());
  const ParameterScale& sc = id.model().scale();
  const Vec5 f = sc.natural_per_edge_unit();
  Vec5 x;
  x << 0.4, -0.3, 0.35, 0.3, -0.25;
  const geometry::Misregistration truth = sc.to_misregistration(x);
  const Eigen::MatrixXd d = id.model().im(truth, modes);
  // A faint star: the 1-sigma error is several hundredths of an edge subaperture, so a tenth of it
  // is far above the absolute tolerance (as at full METIS scale with a magnitude-8 star).
  const double sigma = 0.3 * d.cwiseAbs().maxCoeff();
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n01;
  int fewer = 0;
  for (int draw = 0; draw < 3; ++draw) {
    for (const bool given : {true, false}) {
      MeasuredIm m{d, modes, given ? Eigen::MatrixXd::Constant(d.rows(), d.cols(), sigma * sigma) : Eigen::MatrixXd()};
      for (Eigen::Index j = 0; j < m.d.cols(); ++j)
        for (Eigen::Index i = 0; i < m.d.rows(); ++i) m.d(i, j) += sigma * n01(rng);
      const IdentificationResult r = id.identify(m);
      const IdentificationResult rs = ids.identify(m);
      ASSERT_TRUE(r.report.converged) << r.report.message;
      EXPECT_LT(r.report.history.back().step_std, with_rule.tolerance_std_fraction);
      EXPECT_FALSE(rs.report.converged_on_noise);
      const Vec5 e = edge_error(sc, r.misregistration, truth);
      for (int i = 0; i < kNumParameters; ++i)
        EXPECT_LT(std::abs(e(i)), 4 * r.std_dev[i] / f(i)) << parameter_name(i) << " draw " << draw;
      if (rs.report.converged) {
        EXPECT_LE(r.report.iterations, rs.report.iterations);
        const Vec5 diff = edge_error(sc, r.misregistration, rs.misregistration);
        for (int i = 0; i < kNumParameters; ++i)
          EXPECT_LT(std::abs(diff(i)), 0.2 * rs.std_dev[i] / f(i)) << parameter_name(i) << " draw " << draw;
      }
      if (!rs.report.converged || r.report.iterations < rs.report.iterations) {
        ++fewer;
        EXPECT_TRUE(r.report.converged_on_noise);
      }
      std::cout << "draw " << draw << (given ? " (variances given)" : " (variances from the residual)")
                << ": sigma_x " << r.std_dev[0] / f(0) << " edge subaperture; iterations " << r.report.iterations
                << " with the noise rule, " << rs.report.iterations << (rs.report.converged ? "" : " (not converged)")
                << " with the absolute tolerance alone\n";
    }
  }
  EXPECT_GT(fewer, 0) << "the noise rule never shortened the iteration: the test does not exercise it";
  // Noise-free the absolute tolerance decides.
  const IdentificationResult r0 = id.identify({d, modes, {}});
  ASSERT_TRUE(r0.report.converged);
  EXPECT_FALSE(r0.report.converged_on_noise);
  EXPECT_LT(edge_error(sc, r0.misregistration, truth).cwiseAbs().maxCoeff(), 10 * with_rule.tolerance_edge_subapertures);
}

// An optical gain 0.7 in the measurement (scalar or per mode) leaves the estimate unchanged.
TEST(MisregIdentification, OpticalGainOfTheMeasurementDoesNotBiasTheEstimate) {
  const MisregSystem& s = system();
  IdentificationOptions scalar, per_mode, none;
  per_mode.gain = GainModel::kPerMode;
  none.gain = GainModel::kNone;
  Identifier id(s.model_inputs(), scalar), idm(s.model_inputs(), per_mode), id0(s.model_inputs(), none);
  const std::vector<int> modes = select_modes(id.model(), id.options());
  const ParameterScale& sc = id.model().scale();
  Vec5 x;
  x << 0.4, -0.3, 0.35, 0.3, -0.25;
  const geometry::Misregistration truth = sc.to_misregistration(x);
  const Eigen::MatrixXd d = id.model().im(truth, modes);
  const IdentificationResult r1 = id.identify({0.7 * d, modes, {}});
  ASSERT_TRUE(r1.report.converged);
  EXPECT_NEAR(r1.gains(0), 0.7, 1e-4);
  EXPECT_LT(edge_error(sc, r1.misregistration, truth).cwiseAbs().maxCoeff(), 10 * scalar.tolerance_edge_subapertures);
  // Per-mode gains between 0.5 and 0.9.
  Eigen::VectorXd g(modes.size());
  for (Eigen::Index k = 0; k < g.size(); ++k) g(k) = 0.5 + 0.4 * double(k) / double(g.size() - 1);
  const IdentificationResult r2 = idm.identify({d * g.asDiagonal(), modes, {}});
  ASSERT_TRUE(r2.report.converged);
  EXPECT_LT((r2.gains - g).cwiseAbs().maxCoeff(), 1e-3);
  EXPECT_LT(edge_error(sc, r2.misregistration, truth).cwiseAbs().maxCoeff(), 10 * per_mode.tolerance_edge_subapertures);
  // Without the gain in the model, a gain 0.7 biases the magnification (it mimics a demagnified
  // M4): the joint gain is what removes that bias.
  bool biased = false;
  try {
    const IdentificationResult r0 = id0.identify({0.7 * d, modes, {}});
    biased = !r0.report.converged ||
             edge_error(sc, r0.misregistration, truth).cwiseAbs().maxCoeff() > 100 * none.tolerance_edge_subapertures;
  } catch (const NumericalError&) {
    biased = true;
  }
  EXPECT_TRUE(biased);
}

TEST(MisregIdentification, RejectsWrongSizeNanAndModeSetsBlindToAParameter) {
  const MisregSystem& s = system();
  Identifier id(s.model_inputs(), IdentificationOptions{});
  const std::vector<int> modes = select_modes(id.model(), id.options());
  const Eigen::MatrixXd d = id.model().im({}, modes);
  EXPECT_THROW(id.identify({d.leftCols(d.cols() - 1), modes, {}}), DimensionMismatch);
  EXPECT_THROW(id.identify({d.topRows(d.rows() - 2), modes, {}}), DimensionMismatch);
  Eigen::MatrixXd bad = d;
  bad(3, 2) = std::nan("");
  try {
    id.identify({bad, modes, {}});
    ADD_FAILURE() << "NaN accepted";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("(3, 2)"), std::string::npos) << e.what();
  }
  EXPECT_THROW(id.identify({Eigen::MatrixXd::Zero(d.rows(), d.cols()), modes, {}}), InvalidArgument);
  std::vector<int> repeated = modes;
  repeated[1] = repeated[0];
  EXPECT_THROW(id.identify({d, repeated, {}}), InvalidArgument);
  EXPECT_THROW(id.identify({d, modes, Eigen::MatrixXd::Ones(2, 2)}), DimensionMismatch);
  // A mode set that cannot see a rotation of M4: the model of a mirror on which a rotation
  // changes nothing (c2p ignores rotation_deg; on the real coarse M4 even a focus-like mode sees
  // a rotation through its discrete actuator edge). The error names rotation_deg, and only it.
  ModelInputs in = s.model_inputs();
  const dm::M4* m4 = s.m4.get();
  const geometry::SquareGrid grid = s.grid;
  in.c2p = [m4, grid](const geometry::Misregistration& p) {
    geometry::Misregistration q = p;
    q.rotation_deg = 0;
    return m4->c2p(grid, 0.0, q);
  };
  Identifier blind(in, IdentificationOptions{});
  try {
    const IdentificationResult r = blind.identify({blind.model().im({}, modes), modes, {}});
    ADD_FAILURE() << "a mode set blind to rotation was accepted, rotation visibility " << r.report.visibility[2];
  } catch (const InvalidArgument& e) {
    const std::string w = e.what();
    EXPECT_NE(w.find("rotation_deg"), std::string::npos) << w;
    EXPECT_EQ(w.find("shift_x_m"), std::string::npos) << w;
    EXPECT_EQ(w.find("magnification_x"), std::string::npos) << w;
  }
  // Options out of range name the field.
  IdentificationOptions wrong;
  wrong.step_edge_subapertures = 0;
  try {
    Identifier bad_options(s.model_inputs(), wrong);
    ADD_FAILURE();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("step_edge_subapertures"), std::string::npos) << e.what();
  }
}

TEST(MisregIdentification, ParameterScaleRoundTripsAndModeSelectionCoversEveryParameter) {
  const ParameterScale sc{2.5, 19.0};
  Vec5 x;
  x << 0.1, -0.2, 0.3, -0.4, 0.5;
  EXPECT_LT((sc.to_edge_units(sc.to_misregistration(x)) - x).cwiseAbs().maxCoeff(), 1e-12);
  // One edge unit of rotation moves the pupil edge by one subaperture.
  const geometry::Misregistration r = sc.to_misregistration((Vec5() << 0, 0, 1, 0, 0).finished());
  EXPECT_NEAR(r.rotation_deg * M_PI / 180 * 19.0, 2.5, 1e-12);
  Identifier id(system().model_inputs(), IdentificationOptions{});
  IdentificationOptions o;
  o.n_modes = 10;
  const std::vector<int> modes = select_modes(id.model(), o);
  EXPECT_EQ(modes.size(), 10u);
  EXPECT_TRUE(std::is_sorted(modes.begin(), modes.end()));
  o.n_modes = 5000;
  o.n_candidate_modes = 5000;
  EXPECT_THROW(select_modes(id.model(), o), InvalidArgument);
}

// `measure-imat --modes`: a count or a list of indices and ranges; the list checked against the
// basis (range, repeats) with errors that name the item.
TEST(MisregIdentification, ModeRequestIsACountOrAListOfCheckedIndices) {
  ModeRequest r = parse_mode_request("50", "--modes");
  EXPECT_EQ(r.count, 50);
  EXPECT_TRUE(r.modes.empty());
  r = parse_mode_request("7, 3,12-14", "--modes");
  EXPECT_EQ(r.count, 0);
  EXPECT_EQ(r.modes, (std::vector<int>{7, 3, 12, 13, 14}));  // in the order given
  r = parse_mode_request("7,", "--modes");
  EXPECT_EQ(r.modes, (std::vector<int>{7}));
  r = parse_mode_request("2-5", "--modes");  // one range alone is a list, not a count
  EXPECT_EQ(r.count, 0);
  EXPECT_EQ(r.modes, (std::vector<int>{2, 3, 4, 5}));
  const auto message = [](const std::string& text) {
    try {
      parse_mode_request(text, "--modes");
    } catch (const InvalidArgument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_NE(message("0").find("1 .."), std::string::npos) << message("0");
  EXPECT_NE(message("5000").find("1000"), std::string::npos) << message("5000");
  EXPECT_NE(message("thirty").find("'thirty'"), std::string::npos);
  EXPECT_NE(message("3,,4").find("empty item"), std::string::npos);
  EXPECT_NE(message(",").find("empty item"), std::string::npos);
  EXPECT_NE(message("3,x").find("'x'"), std::string::npos);
  EXPECT_NE(message("3,-2").find("'-2'"), std::string::npos);
  EXPECT_NE(message("9-4,").find("descending"), std::string::npos);
  EXPECT_NE(message("9-4").find("descending"), std::string::npos);
  EXPECT_NE(message("-3").find("'-3'"), std::string::npos) << message("-3");
  EXPECT_NE(message("0-5000,").find("at most 1000"), std::string::npos);
  EXPECT_NE(message("").find("empty"), std::string::npos);
  const auto check = [](const std::vector<int>& modes) {
    try {
      check_mode_set(modes, 60, "--modes");
    } catch (const InvalidArgument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_EQ(check({0, 59, 3}), "accepted");
  EXPECT_NE(check({3, 60}).find("0 .. 59"), std::string::npos) << check({3, 60});
  EXPECT_NE(check({3, 60}).find("position 1"), std::string::npos) << check({3, 60});
  EXPECT_NE(check({4, 8, 4}).find("positions 0 and 2"), std::string::npos) << check({4, 8, 4});
  EXPECT_NE(check({}).find("no modes"), std::string::npos);
  // A measured IM of a hand-picked list identifies like the automatic one (here: the automatic
  // set, reversed), and identify() refuses the list's errors with the same names.
  Identifier id(system().model_inputs(), IdentificationOptions{});
  std::vector<int> modes = select_modes(id.model(), id.options());
  std::reverse(modes.begin(), modes.end());
  const ParameterScale& sc = id.model().scale();
  const geometry::Misregistration truth = sc.to_misregistration(injections().back());
  const IdentificationResult res = id.identify({id.model().im(truth, modes), modes, {}});
  ASSERT_TRUE(res.report.converged) << res.report.message;
  EXPECT_EQ(res.modes, modes);
  EXPECT_LT(edge_error(sc, res.misregistration, truth).cwiseAbs().maxCoeff(), 10 * id.options().tolerance_edge_subapertures);
  // Sensitivities installed from elsewhere (the CLI's on-disk cache) give the same estimate as
  // the ones the identifier builds; wrong shapes or another step are refused.
  {
    Identifier fresh(system().model_inputs(), IdentificationOptions{});
    Sensitivities sens = id.sensitivities(modes);
    fresh.set_sensitivities(sens);
    EXPECT_TRUE(fresh.cached(modes));
    const IdentificationResult again = fresh.identify({id.model().im(truth, modes), modes, {}});
    EXPECT_EQ(again.report.time_sensitivities_s, 0.0);
    EXPECT_EQ(sc.to_edge_units(again.misregistration), sc.to_edge_units(res.misregistration));
    Sensitivities bad = sens;
    bad.d[3] = bad.d[3].leftCols(2).eval();  // eval: a block of itself (aliasing)
    EXPECT_THROW(fresh.set_sensitivities(bad), DimensionMismatch);
    bad = sens;
    bad.step_edge_subapertures *= 2;
    EXPECT_THROW(fresh.set_sensitivities(bad), InvalidArgument);
  }
  std::vector<int> out_of_range = modes;
  out_of_range[2] = static_cast<int>(id.model().n_modes());
  try {
    id.identify({id.model().im({}, modes), out_of_range, {}});
    ADD_FAILURE() << "an out-of-range mode was accepted";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("position 2"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace srtc::misreg
