// Tests of the synthetic interaction matrix: fast vs brute force, push-pull, symmetry, filter.
#include "srtc/calibration/interaction_matrix.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <string>

#include "srtc/core/error.hpp"
#include "testing/sample_systems.hpp"

namespace srtc::calibration {
namespace {

/// The fast method is exact; both run in single precision: agreement to ~1e-5 is expected and
/// the requirement is 1e-3 (relative column error).
constexpr double kRequiredAgreement = 1e-3;
/// Symmetries hold to the single-precision rounding of the optical model.
constexpr double kFloatTol = 1e-4;

/// A small annular system: 10 subapertures of 2 px over 8 m, r_mod = 3 lambda/D.
struct Annular {
  wfs::PyramidOptions options;
  geometry::Map pupil;
  std::unique_ptr<geometry::WfsGrid> grid;
  std::unique_ptr<dm::VirtualDm> vdm;
  std::unique_ptr<wfs::PyramidWfs> wfs;
  explicit Annular(int n_sub = 10) {
    options.grid.n_subapertures = n_sub;
    options.grid.grid_span_m = 8.0;
    options.grid.pixels_per_subaperture = 2;
    options.lambda_over_d_diameter_m = 7.6;
    options.modulation_radius_lambda_over_d = 3.0;
    options.n_threads = 1;
    const int n = n_sub * 2;
    pupil = srtc::testing::annulus(n, 8.0 / n, 3.8, 1.0);
    grid = std::make_unique<geometry::WfsGrid>(options.grid);
    vdm = std::make_unique<dm::VirtualDm>(*grid, pupil, dm::VdmOptions{});
    wfs = std::make_unique<wfs::PyramidWfs>(pupil, options);
  }
};

double max_relative_column_error(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  double e = 0.0;
  for (Eigen::Index j = 0; j < a.cols(); ++j) e = std::max(e, (a.col(j) - b.col(j)).norm() / b.col(j).norm());
  return e;
}

std::vector<int> all_actuators(const dm::VirtualDm& vdm) {
  std::vector<int> a(vdm.n_valid());
  for (int j = 0; j < vdm.n_valid(); ++j) a[j] = j;
  return a;
}

TEST(InteractionMatrix, FastAgreesWithBruteForceOnTheElPupil) {
  // The real ELT pupil (spiders, gaps, fractional edges): most actuators need edge corrections.
  auto sys = testing::small_elt_16();
  wfs::PyramidOptions o;
  o.grid = sys->options.wfs;
  o.n_threads = 1;
  wfs::PyramidWfs w(sys->pupil_map, o);
  const auto acts = all_actuators(sys->vdm);
  const ImColumns fast_im = interaction_columns(w, sys->vdm, acts, ImMethod::kFast, 2);
  const ImReport& report = fast_im.report;
  const Eigen::MatrixXd& fast = fast_im.v2s;
  const Eigen::MatrixXd brute = interaction_columns(w, sys->vdm, acts, ImMethod::kBrute).v2s;
  EXPECT_TRUE(report.ok()) << to_string(report.status);
  EXPECT_EQ(report.method, "fast");
  EXPECT_EQ(report.n_signals, w.n_signals());
  ASSERT_EQ(fast.rows(), w.n_signals());
  ASSERT_EQ(fast.cols(), sys->vdm.n_valid());
  EXPECT_GT(report.n_edge_actuators, 0);
  const double err = max_relative_column_error(fast, brute);
  EXPECT_LT(err, kRequiredAgreement);
  RecordProperty("max_relative_column_error", std::to_string(err));
  if (std::getenv("SRTC_IM_DEBUG")) {
    const double med = fast.colwise().norm().mean();
    for (Eigen::Index j = 0; j < fast.cols(); ++j) {
      const double e = (fast.col(j) - brute.col(j)).norm() / brute.col(j).norm();
      if (e > 1e-5) std::printf("col %ld err %.3g norm/mean %.3g\n", (long)j, e, brute.col(j).norm() / med);
    }
  }
}

TEST(InteractionMatrix, FastAgreesWithBruteForceOnAnAnnulus) {
  Annular a;
  const auto acts = all_actuators(*a.vdm);
  const Eigen::MatrixXd fast = interaction_columns(*a.wfs, *a.vdm, acts, ImMethod::kFast, 2).v2s;
  const Eigen::MatrixXd brute = interaction_columns(*a.wfs, *a.vdm, acts, ImMethod::kBrute).v2s;
  EXPECT_LT(max_relative_column_error(fast, brute), kRequiredAgreement);
}

TEST(InteractionMatrix, MirroredActuatorsGiveMirroredColumns) {
  Annular a;
  const auto& vdm = *a.vdm;
  const Eigen::MatrixXd v2s = interaction_columns(*a.wfs, vdm, all_actuators(vdm), ImMethod::kFast, 2).v2s;
  const int ns = a.wfs->layout().n_sub, nv = a.wfs->n_valid_subapertures(), side = vdm.n_side();
  const auto& vi = a.wfs->valid_subaperture_indices();
  auto as_map = [&](const Eigen::VectorXd& c, int b) {
    Eigen::ArrayXXd m = Eigen::ArrayXXd::Zero(ns, ns);
    for (int v = 0; v < nv; ++v) m(vi[v] % ns, vi[v] / ns) = c[b * nv + v];
    return m;
  };
  auto find = [&](int ix, int iy) {
    for (int j = 0; j < vdm.n_valid(); ++j)
      if (vdm.grid_position(j) == Eigen::Vector2i(ix, iy)) return j;
    return -1;
  };
  const double scale = v2s.cwiseAbs().maxCoeff();
  int pairs = 0;
  double err = 0.0;
  for (int j = 0; j < vdm.n_valid(); ++j) {
    const Eigen::Vector2i g = vdm.grid_position(j);
    const int jx = find(side - 1 - g.x(), g.y());  // mirror across the y axis (x -> -x)
    const int jy = find(g.x(), side - 1 - g.y());  // mirror across the x axis (y -> -y)
    ASSERT_GE(jx, 0);
    ASSERT_GE(jy, 0);
    const Eigen::ArrayXXd sx = as_map(v2s.col(j), 0), sy = as_map(v2s.col(j), 1);
    const Eigen::ArrayXXd mx = as_map(v2s.col(jx), 0), my = as_map(v2s.col(jx), 1);
    const Eigen::ArrayXXd nx = as_map(v2s.col(jy), 0), ny = as_map(v2s.col(jy), 1);
    for (int bx = 0; bx < ns; ++bx)
      for (int by = 0; by < ns; ++by) {
        err = std::max({err, std::abs(mx(by, bx) + sx(by, ns - 1 - bx)), std::abs(my(by, bx) - sy(by, ns - 1 - bx)),
                        std::abs(nx(by, bx) - sx(ns - 1 - by, bx)), std::abs(ny(by, bx) + sy(ns - 1 - by, bx))});
      }
    ++pairs;
  }
  EXPECT_GT(pairs, 50);
  EXPECT_LT(err, kFloatTol * scale);
}

TEST(InteractionMatrix, PushPullDiffersFromSingleSidedByTheSecondOrderTerm) {
  Annular a;
  auto& w = *a.wfs;
  const auto& vdm = *a.vdm;
  const double amp = vdm.options().push_amplitude_m;
  const int np = w.layout().n_pupil;
  auto signal = [&](int j, double c) {
    geometry::Map opd = geometry::Map::Zero(np, np);
    for (Eigen::SparseMatrix<double>::InnerIterator it(vdm.v2p(), j); it; ++it)
      opd(it.row() % np, it.row() / np) = c * it.value();
    return Eigen::VectorXd(w.signals(w.detector_image(opd)));
  };
  for (int j : {0, vdm.n_valid() / 3, vdm.n_valid() / 2}) {
    const Eigen::VectorXd sp = signal(j, amp), sm = signal(j, -amp), sp2 = signal(j, 2 * amp), sm2 = signal(j, -2 * amp);
    const Eigen::VectorXd push_pull = (sp - sm) / (2 * amp);
    const Eigen::VectorXd single = sp / amp;  // s(0) = 0 after the reference subtraction
    // single - push_pull = (s(a) + s(-a)) / (2a) = (a / 2) s'' + O(a^3); the same from +-2a is
    // twice as large, so half of it predicts the difference up to O(a^3) terms.
    const Eigen::VectorXd diff = single - push_pull;
    const Eigen::VectorXd predicted = 0.5 * (sp2 + sm2) / (2 * 2 * amp);
    EXPECT_GT(diff.norm(), 1e-4 * push_pull.norm()) << "the second-order term must be visible";
    EXPECT_LT((diff - predicted).norm(), 0.1 * diff.norm());
    EXPECT_LT(diff.norm(), 0.1 * push_pull.norm());
    // The IM column is the push-pull difference.
    const Eigen::MatrixXd col = interaction_columns(w, vdm, {j}, ImMethod::kFast, 1).v2s;
    EXPECT_LT((col.col(0) - push_pull).norm(), kRequiredAgreement * push_pull.norm());
  }
}

TEST(InteractionMatrix, PredictsTheSignalOfASmallVdmShape) {
  // v2s c equals the WFS signal of the OPD v2p c in the linear regime: checks the scale (per
  // metre of OPD) and the column order.
  Annular a;
  auto& w = *a.wfs;
  const auto& vdm = *a.vdm;
  const Eigen::MatrixXd v2s = interaction_columns(w, vdm, all_actuators(vdm), ImMethod::kFast, 2).v2s;
  const double t = 0.02 * a.options.wavelength_m / a.options.lambda_over_d_diameter_m;  // rad
  Eigen::VectorXd c(vdm.n_valid());
  for (int j = 0; j < vdm.n_valid(); ++j) c[j] = t * vdm.position_m(j).x() + 0.5 * t * vdm.position_m(j).y();
  const Eigen::VectorXd opd_vec = vdm.v2p() * c;
  const int np = w.layout().n_pupil;
  const geometry::Map opd = Eigen::Map<const Eigen::ArrayXXd>(opd_vec.data(), np, np);
  const Eigen::VectorXd s = w.signals(w.detector_image(opd));
  EXPECT_LT((v2s * c - s).norm(), 2e-2 * s.norm());
}

TEST(InteractionMatrix, NormFilterKeepsColumnsAboveTheThreshold) {
  Annular a;
  ImOptions o;
  o.norm_threshold = 0.8;
  const ImResult r = compute_interaction_matrix(*a.wfs, *a.vdm, o);
  ASSERT_EQ(r.v2s.rows(), a.wfs->n_signals());
  ASSERT_EQ(r.v2s.cols(), static_cast<Eigen::Index>(r.kept.size()));
  EXPECT_LT(r.kept.size(), static_cast<std::size_t>(a.vdm->n_valid()));
  EXPECT_GT(r.kept.size(), 0u);
  for (std::size_t c = 0; c < r.kept.size(); ++c) {
    EXPECT_GE(r.column_norms[r.kept[c]], 0.8 * r.report.median_column_norm);
    EXPECT_DOUBLE_EQ(r.v2s.col(c).norm(), r.column_norms[r.kept[c]]);
  }
  int dropped = 0;
  for (int j = 0; j < a.vdm->n_valid(); ++j)
    if (r.column_norms[j] < 0.8 * r.report.median_column_norm) ++dropped;
  EXPECT_EQ(dropped + static_cast<int>(r.kept.size()), a.vdm->n_valid());
  EXPECT_EQ(r.reference.size(), a.wfs->n_signals());
  EXPECT_EQ(r.report.n_kept, static_cast<int>(r.kept.size()));
}

/// A figure for RecordProperty, three significant digits.
std::string figure(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.3g", v);
  return b;
}

/// Relative Frobenius error |a - b|_F / |b|_F.
double relative_frobenius_error(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) { return (a - b).norm() / b.norm(); }

TEST(InteractionMatrix, RoundOffEdgeToleranceIsExact) {
  // The envelope pupil's interior pixels come out of the area sampling within round-off of 1:
  // skipping them (the default tolerance) must not change the IM beyond single precision.
  auto sys = testing::small_elt_16();
  ImOptions o;
  const geometry::Map env = calibration_pupil(sys->options.pupil, sys->wfs, o);
  wfs::PyramidOptions wo;
  wo.grid = sys->options.wfs;
  wo.n_threads = 1;
  wfs::PyramidWfs w(env, wo);
  const dm::VirtualDm vdm(sys->wfs, env, dm::VdmOptions{});
  const auto acts = all_actuators(vdm);
  o.edge_tolerance = 0.0;
  const auto [exact, exact_report] = interaction_columns(w, vdm, acts, o);
  o.edge_tolerance = ImOptions{}.edge_tolerance;
  const auto [fast, default_report] = interaction_columns(w, vdm, acts, o);
  EXPECT_LE(default_report.n_edge_entries, exact_report.n_edge_entries);
  RecordProperty("edge_entries_exact", std::to_string(exact_report.n_edge_entries));
  RecordProperty("edge_entries_default", std::to_string(default_report.n_edge_entries));
  // Single-precision agreement: the dropped corrections are ~1e-12 relative, far below float rounding.
  const double err = max_relative_column_error(fast, exact);
  RecordProperty("max_relative_column_error", figure(err));
  EXPECT_LT(err, kFloatTol);
}

TEST(InteractionMatrix, GapToleranceErrorIsBoundedByTheDroppedTransmissionDeficit) {
  // edge_tolerance = kGapTolerance treats the segment-gap pixels (A close to 1) as clear and keeps
  // the spiders and edges exact. The IM is linear in the pushed field A tau to first order, so the
  // relative error of a column is at most of the order of the largest dropped |A - 1|.
  constexpr double kGapTolerance = 0.05;
  auto sys = testing::small_elt_16();
  wfs::PyramidOptions wo;
  wo.grid = sys->options.wfs;
  wo.n_threads = 1;
  wfs::PyramidWfs w(sys->pupil_map, wo);
  const auto acts = all_actuators(sys->vdm);
  double max_dropped = 0.0;
  for (Eigen::Index i = 0; i < sys->pupil_map.size(); ++i) {
    const double d = std::abs(sys->pupil_map.data()[i] - 1.0);
    if (d <= kGapTolerance) max_dropped = std::max(max_dropped, d);
  }
  ImOptions o;
  const auto [exact, exact_report] = interaction_columns(w, sys->vdm, acts, o);
  o.edge_tolerance = kGapTolerance;
  const auto [approx, approx_report] = interaction_columns(w, sys->vdm, acts, o);
  EXPECT_LT(approx_report.n_edge_entries, exact_report.n_edge_entries);
  const double err = max_relative_column_error(approx, exact);
  RecordProperty("max_relative_column_error", figure(err));
  RecordProperty("relative_frobenius_error", figure(relative_frobenius_error(approx, exact)));
  RecordProperty("max_dropped_deficit", figure(max_dropped));
  EXPECT_GT(max_dropped, 0.0) << "the sample pupil must have gap pixels";
  EXPECT_LT(err, max_dropped);
}

TEST(InteractionMatrix, EdgeToleranceOutOfRangeIsRefusedByName) {
  Annular a;
  for (double bad : {-1e-3, 0.9}) {
    ImOptions o;
    o.edge_tolerance = bad;
    try {
      interaction_columns(*a.wfs, *a.vdm, {0}, o);
      ADD_FAILURE() << "edge_tolerance " << bad << " accepted";
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find("calibration.edge_tolerance"), std::string::npos) << e.what();
    }
  }
}

TEST(InteractionMatrix, MismatchedGridsAreRefused) {
  Annular a(10), b(12);
  EXPECT_THROW(interaction_columns(*a.wfs, *b.vdm, {0}, ImMethod::kFast), DimensionMismatch);
  EXPECT_THROW(interaction_columns(*a.wfs, *a.vdm, {a.vdm->n_valid()}, ImMethod::kFast), InvalidArgument);
  ImOptions o;
  o.norm_threshold = -1.0;
  EXPECT_THROW(compute_interaction_matrix(*a.wfs, *a.vdm, o), ConfigError);
}

TEST(InteractionMatrix, CalibrationPupilIsTheEnvelopeOrTheActualPupil) {
  auto sys = testing::small_elt_16();
  ImOptions o;
  const geometry::Map env = calibration_pupil(sys->options.pupil, sys->wfs, o);
  o.pupil = CalibrationPupil::kActual;
  const geometry::Map act = calibration_pupil(sys->options.pupil, sys->wfs, o);
  EXPECT_EQ(env.rows(), sys->wfs.pupil_grid().n);
  // The envelope has no spiders or gaps: it transmits at least as much everywhere.
  EXPECT_GE((env - act).minCoeff(), -1e-9);
  EXPECT_GT(env.sum(), act.sum());
}

}  // namespace
}  // namespace srtc::calibration
