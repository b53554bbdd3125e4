// Tests of the per-angle reconstructor of an angle table (srtc/cm/table_reconstructor.hpp)
// against the MMSE solved directly on the interpolated (and mirrored) IM, with synthetic entries.
#include "srtc/cm/table_reconstructor.hpp"

#include <gtest/gtest.h>

#include <cstdlib>

#include "srtc/core/error.hpp"

namespace srtc::cm {
namespace {

// A 4 x 4 subaperture set (all valid, mirror-symmetric), 5 x 5 VDM, slopes.
struct Synthetic {
  std::shared_ptr<AngleTable> table = std::make_shared<AngleTable>();
  std::vector<calibration::TableEntry> entries;
  int loads = 0;
  Synthetic() {
    std::srand(3);
    wfs::BoolMap valid = wfs::BoolMap::Constant(4, 4, true);
    std::vector<int> grid(25);
    for (int i = 0; i < 25; ++i) grid[i] = i;
    table->angles_deg = {0, 10, 20, 30};
    table->symmetry.period_deg = 60;
    table->symmetry.mirror = true;
    table->mirror = calibration::make_mirror_map(valid, wfs::SignalType::kSlopes, grid, 5);
    const Eigen::MatrixXd a = Eigen::MatrixXd::Random(25, 25);
    table->prior_inverse = a * a.transpose() + 25 * Eigen::MatrixXd::Identity(25, 25);
    // A prior of mirror-symmetric positions is invariant under the VDM permutation (von Karman is).
    Eigen::MatrixXd pm(25, 25);
    for (int i = 0; i < 25; ++i)
      for (int j = 0; j < 25; ++j) pm(i, j) = table->prior_inverse(table->mirror.vdm[i], table->mirror.vdm[j]);
    table->prior_inverse = 0.5 * (table->prior_inverse + pm);
    table->alpha = 0.3;
    table->hash = "synthetic";
    for (double d : table->angles_deg) {
      calibration::TableEntry e;
      e.angle_deg = d;
      e.v2s = Eigen::MatrixXf::Random(32, 25);
      e.noise_variance = 0.5 + Eigen::ArrayXd::Random(32).abs();
      e.reference = Eigen::VectorXd::Random(32);
      entries.push_back(e);
    }
  }
  TableReconstructor make() {
    return TableReconstructor(table, [this](int i) {
      ++loads;
      return entries.at(i);
    });
  }
  Eigen::MatrixXd mmse(const calibration::TableEntry& e) const {
    return reconstruction::compute_mmse_with_prior(Eigen::MatrixXd(e.v2s.cast<double>()), e.noise_variance,
                                                   table->prior_inverse, table->alpha)
        .s2v;
  }
};

TEST(TableReconstructor, EqualsTheMmseOfTheInterpolatedEntry) {
  Synthetic s;
  TableReconstructor r = s.make();
  const TableReconstruction t = r.at(14.0);
  ASSERT_TRUE(t.report.ok());
  EXPECT_EQ(t.use.lo, 1);
  EXPECT_EQ(t.use.hi, 2);
  EXPECT_NEAR(t.use.weight, 0.4, 1e-12);
  EXPECT_FALSE(t.use.mirrored);
  const calibration::TableEntry in = calibration::interpolate(s.entries[1], s.entries[2], 0.4);
  EXPECT_LT((t.s2v.cast<double>() - s.mmse(in)).norm() / s.mmse(in).norm(), 1e-5);
  EXPECT_LT((t.reference - in.reference).norm(), 1e-12);
  // Periodic images give the same reconstructor; the two entries were read once.
  const TableReconstruction t2 = r.at(74.0);
  EXPECT_LT((t2.s2v - t.s2v).norm() / t.s2v.norm(), 1e-6);
  EXPECT_EQ(s.loads, 2);
}

// The single-precision triangular solve (the default) agrees with the double one to float
// precision; the double path is exact to the rounding of the float32 result.
TEST(TableReconstructor, SinglePrecisionSolveAgreesWithTheDoubleSolve) {
  Synthetic s;
  TableReconstructor f = s.make();
  const Eigen::MatrixXf sf = f.at(14.0).s2v;
  s.table->single_precision_solve = false;
  TableReconstructor d = s.make();
  const Eigen::MatrixXf sd = d.at(14.0).s2v;
  const Eigen::MatrixXd ref = s.mmse(calibration::interpolate(s.entries[1], s.entries[2], 0.4));
  EXPECT_LT((sd.cast<double>() - ref).norm() / ref.norm(), 1e-7);
  EXPECT_LT((sf.cast<double>() - ref).norm() / ref.norm(), 1e-5);
}

TEST(TableReconstructor, MirroredAnglesUseTheMirroredEntries) {
  Synthetic s;
  TableReconstructor r = s.make();
  const TableReconstruction t = r.at(46.0);  // 60 - 46 = 14, mirrored
  EXPECT_TRUE(t.use.mirrored);
  EXPECT_NEAR(t.use.domain_angle_deg, 14.0, 1e-12);
  const calibration::TableEntry in =
      calibration::mirrored(calibration::interpolate(s.entries[1], s.entries[2], 0.4), s.table->mirror);
  EXPECT_LT((t.s2v.cast<double>() - s.mmse(in)).norm() / s.mmse(in).norm(), 1e-5);
  // The mirrored reconstructor is the permuted, signed one: s2v(-theta) = Pi_v s2v(theta) (D Pi_s)^T.
  const TableReconstruction u = r.at(14.0);
  Eigen::MatrixXf expect(u.s2v.rows(), u.s2v.cols());
  const auto& m = s.table->mirror;
  for (Eigen::Index j = 0; j < expect.rows(); ++j)
    for (Eigen::Index c = 0; c < expect.cols(); ++c) expect(j, c) = m.sign[c] * u.s2v(m.vdm[j], m.signal[c]);
  EXPECT_LT((t.s2v - expect).norm() / t.s2v.norm(), 1e-5);
}

TEST(TableReconstructor, NearestEntryFallbackAndErrors) {
  Synthetic s;
  TableReconstructor r = s.make();
  const TableReconstruction t = r.at(14.0, true);
  EXPECT_TRUE(t.use.nearest_only);
  EXPECT_EQ(t.use.lo, 1);
  EXPECT_LT((t.s2v.cast<double>() - s.mmse(s.entries[1])).norm() / s.mmse(s.entries[1]).norm(), 1e-5);
  EXPECT_THROW(r.at(std::nan("")), InvalidArgument);
  // A table over a sub-range refuses angles outside it.
  s.table->angles_deg = {0, 10, 20};
  TableReconstructor sub = s.make();
  EXPECT_THROW(sub.at(25.0), InvalidArgument);
  // An entry of the wrong size is refused with the entry named.
  s.entries[0].v2s.conservativeResize(32, 24);
  TableReconstructor bad = s.make();
  EXPECT_THROW(bad.at(1.0), DimensionMismatch);
  EXPECT_THROW(TableReconstructor(nullptr, [](int) { return calibration::TableEntry{}; }), InvalidArgument);
}

}  // namespace
}  // namespace srtc::cm
