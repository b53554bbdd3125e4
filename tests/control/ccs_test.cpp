// Tests of control/ccs.hpp on a 1-D shell: actuators on a line, cosine modes ordered by spatial
// frequency, thin-plate stiffness K = kappa D2^T D2 (forces grow as the fourth power of the
// frequency, as on M4).
#include "srtc/control/ccs.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <vector>

#include "testing/allocation_counter.hpp"
#include "srtc/core/error.hpp"

namespace srtc::control {
namespace {

constexpr int kActuators = 160;
constexpr int kModes = 150;
/// One unit of modal coefficient = 1 um of surface (peak of the cosine mode).
constexpr double kModeUnitM = 1e-6;
/// Stiffness scale [N/m]: the highest modes cost ~16 kappa x, ~1.6 N per um.
constexpr double kKappaNPerM = 1e5;
constexpr double kPeriodS = 1e-3;

struct Shell {
  Eigen::MatrixXf m2c;
  Eigen::SparseMatrix<double> k;
  Eigen::MatrixXd m2c_d;
  Shell() : m2c(kActuators, kModes), k(kActuators, kActuators), m2c_d(kActuators, kModes) {
    for (int j = 0; j < kModes; ++j)
      for (int i = 0; i < kActuators; ++i)
        m2c_d(i, j) = kModeUnitM * std::cos(std::numbers::pi * j * (i + 0.5) / kActuators);
    m2c = m2c_d.cast<float>();
    // D2: second differences (n - 2) x n; K = kappa D2^T D2 is symmetric PSD, with piston and
    // tilt in its null space.
    Eigen::SparseMatrix<double> d2(kActuators - 2, kActuators);
    std::vector<Eigen::Triplet<double>> t;
    for (int i = 0; i < kActuators - 2; ++i) {
      t.emplace_back(i, i, 1.0);
      t.emplace_back(i, i + 1, -2.0);
      t.emplace_back(i, i + 2, 1.0);
    }
    d2.setFromTriplets(t.begin(), t.end());
    k = kKappaNPerM * (Eigen::SparseMatrix<double>(d2.transpose()) * d2);
  }
  /// Independent double-precision checks of a modal command.
  Eigen::VectorXd positions(const Eigen::VectorXf& a) const { return m2c_d * a.cast<double>(); }
  double max_force(const Eigen::VectorXf& a) const { return (k * positions(a)).cwiseAbs().maxCoeff(); }
};

/// Float evaluation of x and f: a few epsilons relative to the sum of the terms.
double rel_tol() { return 1e-5; }

TEST(Ccs, ForceAboveTheLimitIsCutUntilItMeetsIt) {
  Shell shell;
  CcsOptions seed;
  seed.min_modes_kept_fraction = 0;  // the seed's scheme: cut as deep as needed
  Ccs ccs(seed);
  ccs.prepare(shell.m2c, shell.k, kPeriodS);
  Eigen::VectorXf request = Eigen::VectorXf::Constant(kModes, 0.08f);  // gap < 12 um, forces > 1.2 N
  ASSERT_GT(shell.max_force(request), 1.2);
  Eigen::VectorXf applied(kModes);
  const CcsFrame frame = ccs.apply(request, applied);
  EXPECT_FALSE(frame.dropped);
  EXPECT_EQ(frame.scale, 1.0f);
  ASSERT_GT(frame.modes_cut, 0);
  EXPECT_EQ(frame.modes_cut % 40, 0);  // whole iterations of 40 modes (150 modes: 40, 80 or 120)
  // What was applied is the request with its top modes_cut modes removed, nothing else changed.
  const int kept = kModes - frame.modes_cut;
  EXPECT_EQ(applied.head(kept), request.head(kept));
  EXPECT_TRUE(applied.tail(frame.modes_cut).isZero(0));
  // It meets the limit, and one iteration fewer would not have (the cut is minimal).
  EXPECT_LE(shell.max_force(applied), 1.2 * (1 + rel_tol()));
  Eigen::VectorXf one_less = request;
  one_less.tail(frame.modes_cut - 40).setZero();
  EXPECT_GT(shell.max_force(one_less), 1.2);
  EXPECT_NEAR(frame.applied_force_n, shell.max_force(applied), 1.2 * rel_tol());
  EXPECT_NEAR(frame.requested_force_n, shell.max_force(request), shell.max_force(request) * rel_tol());
  EXPECT_EQ(ccs.counters().cut_frames, 1);
  EXPECT_EQ(ccs.counters().max_modes_cut, frame.modes_cut);
  EXPECT_NEAR(ccs.counters().max_requested_force_n, shell.max_force(request), shell.max_force(request) * rel_tol());
}

TEST(Ccs, WithCuttingDisabledTheRequiredForceIsMeasuredAndApplied) {
  Shell shell;
  CcsOptions o;
  o.cut_modes = false;
  Ccs ccs(o);
  ccs.prepare(shell.m2c, shell.k, kPeriodS);
  const Eigen::VectorXf request = Eigen::VectorXf::Constant(kModes, 0.08f);
  Eigen::VectorXf applied(kModes);
  const CcsFrame frame = ccs.apply(request, applied);
  EXPECT_EQ(frame.modes_cut, 0);
  EXPECT_EQ(applied, request);
  const double required = shell.max_force(request);
  EXPECT_GT(required, 1.2);
  EXPECT_NEAR(ccs.counters().max_requested_force_n, required, required * rel_tol());
  EXPECT_NEAR(ccs.counters().max_force_n, required, required * rel_tol());
}

// The CCS splits K into its connected blocks (the petals of M4) held dense: a K made of two
// interleaved blocks (even and odd actuators, so neither block is contiguous) and an isolated
// actuator must give the forces of the plain sparse product, before and after cutting.
TEST(Ccs, BlockStiffnessMatchesTheSparseProduct) {
  Shell shell;
  Eigen::SparseMatrix<double> k(kActuators, kActuators);
  std::vector<Eigen::Triplet<double>> t;
  for (int parity = 0; parity < 2; ++parity)
    for (int i = parity; i + 4 < kActuators - 1; i += 2) {  // second differences within one parity
      const double c = kKappaNPerM * (1.0 + 0.3 * parity);
      const int idx[3] = {i, i + 2, i + 4};
      const double d[3] = {1.0, -2.0, 1.0};
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) t.emplace_back(idx[a], idx[b], c * d[a] * d[b]);
    }
  t.emplace_back(kActuators - 1, kActuators - 1, 2.0 * kKappaNPerM);  // a block of its own
  k.setFromTriplets(t.begin(), t.end());
  CcsOptions o;
  o.cut_modes = false;
  Ccs ccs(o);
  ccs.prepare(shell.m2c, k, kPeriodS);
  Eigen::VectorXf request(kModes);
  for (int j = 0; j < kModes; ++j) request[j] = 0.05f * std::cos(0.37f * j);
  Eigen::VectorXf applied(kModes);
  ccs.apply(request, applied);
  const Eigen::VectorXd f = k * shell.positions(request);
  const double scale = f.cwiseAbs().maxCoeff();
  ASSERT_GT(scale, 0);
  EXPECT_LT((ccs.applied_forces().cast<double>() - f).cwiseAbs().maxCoeff(), rel_tol() * scale);
  EXPECT_LT((ccs.applied_positions().cast<double>() - shell.positions(request)).cwiseAbs().maxCoeff(),
            rel_tol() * shell.positions(request).cwiseAbs().maxCoeff());
  // With cutting: the incremental updates of x and f equal a fresh evaluation of the result.
  CcsOptions seed;
  seed.min_modes_kept_fraction = 0;  // the seed's cut-only scheme
  Ccs cutting(seed);
  cutting.prepare(shell.m2c, k, kPeriodS);
  const Eigen::VectorXf big = 20.0f * request;
  const CcsFrame frame = cutting.apply(big, applied);
  ASSERT_GT(frame.modes_cut, 0);
  const Eigen::VectorXd fa = k * shell.positions(applied);
  EXPECT_LT((cutting.applied_forces().cast<double>() - fa).cwiseAbs().maxCoeff(), 20 * rel_tol() * scale);
  EXPECT_LE(fa.cwiseAbs().maxCoeff(), 1.2 + 20 * rel_tol() * scale);  // [N]
}

// When the force comes from the lowest modes, the seed's scheme cuts into them (at full METIS scale
// down to nothing: the mirror went flat); with min_modes_kept_fraction, when cutting down to them
// would not meet the limit, nothing is cut and the whole request is scaled to the limit.
TEST(Ccs, ForceOfTheLowestModesIsScaledNotCutToNothing) {
  Shell shell;
  // Gap and speed out of the way: only the force logic acts.
  CcsOptions o;
  o.max_gap_m = 1.0;
  o.max_speed_m_per_s = 1e6;
  Eigen::VectorXf request = Eigen::VectorXf::Zero(kModes);
  request.segment(30, 20).setConstant(40.0f);  // modes 30-49: strong, above 1.2 N on their own
  request.segment(60, 30).setConstant(0.01f);
  Eigen::VectorXf low = Eigen::VectorXf::Zero(kModes);
  low.head(50) = request.head(50);
  ASSERT_GT(shell.max_force(low), 1.2);
  Eigen::VectorXf applied(kModes);
  CcsOptions seed = o;
  seed.min_modes_kept_fraction = 0;
  Ccs all(seed);
  all.prepare(shell.m2c, shell.k, kPeriodS);
  const CcsFrame f0 = all.apply(request, applied);
  EXPECT_GT(f0.modes_cut, kModes - 50);  // the seed's scheme cuts into the lowest modes
  EXPECT_EQ(f0.force_scale, 1.0f);
  Ccs kept(o);  // default: keep at least half of the modes (75 of 150)
  kept.prepare(shell.m2c, shell.k, kPeriodS);
  const CcsFrame f1 = kept.apply(request, applied);
  EXPECT_EQ(f1.modes_cut, 0);  // nothing cut: the whole request is scaled
  EXPECT_LT(f1.force_scale, 1.0f);
  EXPECT_GT(f1.force_scale, 0.0f);
  EXPECT_LE(shell.max_force(applied), 1.2 * (1 + rel_tol()));
  EXPECT_NEAR(shell.max_force(applied), 1.2, 1.2 * 1e-3);  // met with equality (up to the margin)
  EXPECT_LT((applied - f1.force_scale * request).cwiseAbs().maxCoeff(), 1e-5f * 40.0f);
  EXPECT_EQ(kept.counters().force_scaled_frames, 1);
}

TEST(Ccs, GapExceededInTheFirst50ModesIsScaled) {
  Shell shell;
  Ccs ccs;
  ccs.prepare(shell.m2c, shell.k, kPeriodS);
  Eigen::VectorXf request = Eigen::VectorXf::Zero(kModes);
  request(0) = 100.0f;  // 100 um piston: no force, gap 100 um > 30 um
  request(3) = 10.0f;   // adds 10 um at the ends
  Eigen::VectorXf applied(kModes);
  const CcsFrame frame = ccs.apply(request, applied);
  EXPECT_FALSE(frame.dropped);
  // The whole vector is scaled by s = 30 um / max|x| (less the documented 8-epsilon margin).
  const double s = 30e-6 / shell.positions(request).cwiseAbs().maxCoeff();
  EXPECT_NEAR(frame.scale, s, s * 1e-5);
  EXPECT_LE((applied - frame.scale * request).cwiseAbs().maxCoeff(), 110 * std::numeric_limits<float>::epsilon());
  EXPECT_LE(shell.positions(applied).cwiseAbs().maxCoeff(), 30e-6 * (1 + rel_tol()));
  EXPECT_GT(shell.positions(applied).cwiseAbs().maxCoeff(), 30e-6 * (1 - 1e-5));
  EXPECT_EQ(ccs.counters().scaled_frames, 1);
}

TEST(Ccs, SpeedExceededInTheFirst50ModesIsScaled) {
  Shell shell;
  Ccs ccs;
  const double period = 4e-6;  // 2.5 m/s * 4 us = 10 um per frame
  ccs.prepare(shell.m2c, shell.k, period);
  Eigen::VectorXf request = Eigen::VectorXf::Zero(kModes);
  request(0) = 20.0f;  // 20 um piston: within the gap, twice the speed limit from rest
  Eigen::VectorXf applied(kModes);
  CcsFrame frame = ccs.apply(request, applied);
  EXPECT_NEAR(frame.scale, 0.5, 1e-5);
  EXPECT_NEAR(ccs.applied_positions().cwiseAbs().maxCoeff(), 10e-6, 10e-6 * 1e-5);
  // The next frame starts from 10 um (less the margin): 19 um is within 10 um per frame and is
  // applied unscaled.
  request(0) = 19.0f;
  frame = ccs.apply(request, applied);
  EXPECT_EQ(frame.scale, 1.0f);
  EXPECT_EQ(applied, request);
  EXPECT_EQ(ccs.counters().scaled_frames, 1);
  EXPECT_LE(ccs.counters().max_speed_m_per_s, 2.5 * (1 + rel_tol()));
}

TEST(Ccs, GapOrSpeedExceededBeyondTheFirst50ModesDropsTheFrame) {
  Shell shell;
  CcsOptions o;
  o.max_force_n = 1e9;  // isolate the gap/speed checks of step 3
  Ccs ccs(o);
  ccs.prepare(shell.m2c, shell.k, kPeriodS);
  Eigen::VectorXf first = Eigen::VectorXf::Zero(kModes), applied(kModes);
  first(1) = 5.0f;
  ccs.apply(first, applied);
  ASSERT_EQ(applied, first);
  // Mode 60 is outside the gap analysis of step 1: 40 um of it passes step 1, fails step 3.
  Eigen::VectorXf request = first;
  request(60) = 40.0f;
  const CcsFrame frame = ccs.apply(request, applied);
  EXPECT_TRUE(frame.dropped);
  EXPECT_EQ(frame.scale, 1.0f);
  EXPECT_EQ(applied, first);  // the last command is re-applied
  EXPECT_LE((ccs.applied_positions().cast<double>() - shell.positions(first)).cwiseAbs().maxCoeff(), 5e-6 * rel_tol());
  EXPECT_EQ(ccs.counters().dropped_frames, 1);
  // Speed: 2.5 m/s * 4 us = 10 um per frame; 15 um of mode 70 in one frame is too fast.
  Ccs fast(o);
  fast.prepare(shell.m2c, shell.k, 4e-6);
  Eigen::VectorXf jump = Eigen::VectorXf::Zero(kModes);
  jump(70) = 15.0f;
  EXPECT_TRUE(fast.apply(jump, applied).dropped);
  EXPECT_TRUE(applied.isZero(0));
}

TEST(Ccs, EchoEqualsWhatWasApplied) {
  Shell shell;
  Ccs ccs;
  ccs.prepare(shell.m2c, shell.k, kPeriodS);
  Eigen::VectorXf applied(kModes);
  for (int k = 0; k < 20; ++k) {
    Eigen::VectorXf request = Eigen::VectorXf::Random(kModes) * (0.02f * k);
    ccs.apply(request, applied);
    EXPECT_EQ(applied, ccs.last_applied());
    // The echo is the command whose shape and forces the CCS reports.
    EXPECT_LE((ccs.applied_positions().cast<double>() - shell.positions(applied)).cwiseAbs().maxCoeff(),
              30e-6 * rel_tol());
    EXPECT_LE(shell.positions(applied).cwiseAbs().maxCoeff(), 30e-6 * (1 + rel_tol()));
    EXPECT_LE(shell.max_force(applied), 1.2 * (1 + rel_tol()));
  }
  EXPECT_EQ(ccs.counters().frames, 20);
  EXPECT_GT(ccs.counters().cut_frames + ccs.counters().scaled_frames + ccs.counters().dropped_frames, 0);
}

TEST(Ccs, DisabledPassesThrough) {
  Shell shell;
  CcsOptions o;
  o.enabled = false;
  Ccs ccs(o);
  ccs.prepare(shell.m2c, shell.k, kPeriodS);
  Eigen::VectorXf request = Eigen::VectorXf::Constant(kModes, 1.0f), applied(kModes);
  const CcsFrame frame = ccs.apply(request, applied);
  EXPECT_EQ(applied, request);
  EXPECT_FALSE(frame.dropped);
  EXPECT_GT(frame.requested_force_n, 1.2f);
}

TEST(Ccs, ApplyDoesNotAllocate) {
  SRTC_REQUIRE_ALLOCATION_COUNTER();
  Shell shell;
  Ccs ccs;
  ccs.prepare(shell.m2c, shell.k, kPeriodS);
  // Requests that exercise every step: cut (forces), scaled (gap), dropped (mode 60), zero.
  std::vector<Eigen::VectorXf> requests(4, Eigen::VectorXf::Zero(kModes));
  requests[0].setConstant(0.08f);
  requests[1](0) = 100.0f;
  requests[2](60) = 40.0f;
  CcsOptions no_force_limit;
  no_force_limit.max_force_n = 1e9;  // so that mode 60 reaches step 3 and is dropped
  Ccs dropping(no_force_limit);
  dropping.prepare(shell.m2c, shell.k, kPeriodS);
  Eigen::VectorXf applied(kModes);
  srtc::testing::AllocationWindow window;
  for (int k = 0; k < 50; ++k) {
    ccs.apply(requests[k % 4], applied);
    dropping.apply(requests[k % 4], applied);
  }
  EXPECT_EQ(window.close(), 0);
  EXPECT_GT(ccs.counters().cut_frames, 0);
  EXPECT_GT(ccs.counters().scaled_frames, 0);
  EXPECT_GT(dropping.counters().dropped_frames, 0);
}

TEST(Ccs, PrepareChecksShapesAndOptions) {
  Shell shell;
  Ccs ccs;
  EXPECT_THROW(ccs.prepare(shell.m2c, Eigen::SparseMatrix<double>(3, 3), kPeriodS), DimensionMismatch);
  EXPECT_THROW(ccs.prepare(shell.m2c, shell.k, 0.0), InvalidArgument);
  CcsOptions bad;
  bad.max_gap_m = -1;
  bad.modes_cut_per_iteration = 0;
  Problems p;
  bad.validate(p, "ccs");
  EXPECT_EQ(p.size(), 2u) << p.to_string();
  EXPECT_NE(p.to_string().find("ccs.max_gap_m"), std::string::npos);
  EXPECT_THROW(Ccs{bad}, ConfigError);
}

}  // namespace
}  // namespace srtc::control
