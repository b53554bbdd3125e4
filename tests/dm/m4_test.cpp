#include "srtc/dm/m4.hpp"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <iostream>
#include <limits>
#include <numbers>

#include "testing/sample_systems.hpp"
#include "srtc/core/error.hpp"

namespace srtc::dm {
namespace {

constexpr double kEps = std::numeric_limits<double>::epsilon();
constexpr double kDeg = std::numbers::pi / 180.0;

const M4& default_m4() {
  static const M4 m4{M4Options{}};
  return m4;
}

Eigen::Vector2d rot(const Eigen::Vector2d& p, double deg) {
  const double c = std::cos(deg * kDeg), s = std::sin(deg * kDeg);
  return {c * p.x() - s * p.y(), s * p.x() + c * p.y()};
}

// Distance of an M4-frame point to the nearest petal edge line (through the origin).
double edge_distance(const M4& m4, const Eigen::Vector2d& q) {
  double d = 1e300;
  for (int k = 0; k < m4.n_petals(); ++k) {
    const double a = (m4.options().petal_centre_deg + (k + 0.5) * 360.0 / m4.n_petals()) * kDeg;
    const Eigen::Vector2d u(std::cos(a), std::sin(a));
    if (u.dot(q) > 0) d = std::min(d, std::abs(u.x() * q.y() - u.y() * q.x()));
  }
  return d;
}

TEST(M4, Default5352ActuatorsIn6PetalsOf892) {
  const M4& m4 = default_m4();
  EXPECT_EQ(m4.n_actuators(), 5352);
  EXPECT_EQ(m4.n_petals(), 6);
  for (int k = 0; k < 6; ++k) EXPECT_EQ((m4.petal().array() == k).count(), 892) << k;
  const double r_out = m4.positions_m().rowwise().norm().maxCoeff();
  std::cout << "M4 outer actuator radius " << r_out << " m\n";
  EXPECT_GT(r_out, 19.0);  // the 892 actuators fill the 60-degree sector out to the pupil edge
  EXPECT_LT(r_out, 21.0);
}

TEST(M4, LayoutIsSixFoldSymmetricAndInsideItsSectors) {
  const M4& m4 = default_m4();
  const auto& p = m4.positions_m();
  const auto perm = m4.rotation_permutation(1);
  for (int a = 0; a < m4.n_actuators(); ++a) {
    const Eigen::Vector2d q = p.row(a).transpose();
    ASSERT_LT((rot(q, 60.0) - p.row(perm[a]).transpose()).norm(), 1e3 * kEps * 20) << a;
    ASSERT_GE(q.norm(), m4.options().inner_radius_m - 1e-12);
    ASSERT_GE(edge_distance(m4, q), 0.5 * m4.pitch_m() - 1e-9);
    ASSERT_EQ(m4.petal_of(q), m4.petal()(a));
  }
  // Nearest neighbour distance is one pitch (hexagonal lattice), never less.
  double dmin = 1e300;
  for (int a = 0; a < 892; ++a)
    for (int b = 0; b < m4.n_actuators(); ++b)
      if (a != b) dmin = std::min(dmin, (p.row(a) - p.row(b)).norm());
  EXPECT_NEAR(dmin, m4.pitch_m(), 1e-9);
}

TEST(M4, InfluenceFunctionShape) {
  const M4& m4 = default_m4();
  EXPECT_DOUBLE_EQ(m4.influence_function(0.0), 1.0);
  EXPECT_NEAR(m4.influence_function(m4.pitch_m()), m4.options().coupling, 10 * kEps);
  EXPECT_EQ(m4.influence_function(1.01 * m4.options().support_radius_pitches * m4.pitch_m()), 0.0);
}

// IF centroids and second moments of the columns of c2p.
struct Moments {
  Eigen::Vector2d centroid;
  double sum, r2;
};
Moments moments(const Eigen::SparseMatrix<double>& c2p, const geometry::SquareGrid& g, int col) {
  Moments m{Eigen::Vector2d::Zero(), 0, 0};
  for (Eigen::SparseMatrix<double>::InnerIterator it(c2p, col); it; ++it) {
    const int ix = int(it.row() / g.n), iy = int(it.row() % g.n);
    m.sum += it.value();
    m.centroid += it.value() * Eigen::Vector2d(g.x_m(ix), g.y_m(iy));
  }
  m.centroid /= m.sum;
  for (Eigen::SparseMatrix<double>::InnerIterator it(c2p, col); it; ++it) {
    const int ix = int(it.row() / g.n), iy = int(it.row() % g.n);
    m.r2 += it.value() * (Eigen::Vector2d(g.x_m(ix), g.y_m(iy)) - m.centroid).squaredNorm();
  }
  m.r2 /= m.sum;
  return m;
}

class M4C2p : public ::testing::Test {
 protected:
  const M4& m4 = default_m4();
  const geometry::SquareGrid grid{180, 40.0 / 180};
  // Actuators whose truncated IF lies inside their petal and inside the grid.
  std::vector<int> interior() const {
    std::vector<int> out;
    const double reach = (m4.options().support_radius_pitches + 1.5) * m4.pitch_m();
    for (int a = 0; a < m4.n_actuators(); a += 7) {
      const Eigen::Vector2d q = m4.positions_m().row(a).transpose();
      if (edge_distance(m4, q) > reach && q.norm() < 19.5 - reach && q.norm() > reach) out.push_back(a);
    }
    return out;
  }
};

TEST_F(M4C2p, ColumnIntegralIsTwiceTheGaussianVolume) {
  const auto c2p = m4.c2p(grid, 0.0, {});
  EXPECT_EQ(c2p.rows(), grid.size());
  EXPECT_EQ(c2p.cols(), 5352);
  // Gaussian c^((r/p)^2): integral pi p^2 / (-ln c); truncation at R removes c^((R/p)^2) of it.
  const double lnc = -std::log(m4.options().coupling), rs = m4.options().support_radius_pitches;
  const double volume = std::numbers::pi * m4.pitch_m() * m4.pitch_m() / lnc * (1 - std::exp(-lnc * rs * rs));
  for (int a : interior()) {
    const Moments m = moments(c2p, grid, a);
    ASSERT_NEAR(m.sum * grid.pixel_m * grid.pixel_m, 2 * volume, 1e-3 * volume) << a;
    ASSERT_LT((m.centroid - m4.positions_m().row(a).transpose()).norm(), 1e-3 * m4.pitch_m()) << a;
  }
}

TEST_F(M4C2p, ShiftOfOnePitchMovesCentroidsByOnePitch) {
  const auto ref = m4.c2p(grid, 0.0, {});
  geometry::Misregistration shift;
  shift.shift_x_m = m4.pitch_m();
  const auto moved = m4.c2p(grid, 0.0, shift);
  const auto ints = interior();
  ASSERT_GT(ints.size(), 50u);
  for (int a : ints) {
    const Eigen::Vector2d d = moments(moved, grid, a).centroid - moments(ref, grid, a).centroid;
    ASSERT_NEAR(d.x(), m4.pitch_m(), 1e-3 * m4.pitch_m()) << a;
    ASSERT_NEAR(d.y(), 0.0, 1e-3 * m4.pitch_m()) << a;
  }
}

TEST_F(M4C2p, RotationAndMagnificationActOnPositionsAndShape) {
  const auto ref = m4.c2p(grid, 0.0, {});
  geometry::Misregistration mis;
  mis.rotation_deg = 1.0;
  mis.magnification_x = 1.05;
  mis.magnification_y = 1.05;
  const double theta = 12.0;
  const auto c2p = m4.c2p(grid, theta, mis);
  const Eigen::MatrixX2d wfs = m4.positions_in_wfs_frame(theta, mis);
  for (int a : interior()) {
    const Eigen::Vector2d expect = mis.apply(rot(m4.positions_m().row(a).transpose(), theta));
    ASSERT_LT((wfs.row(a).transpose() - expect).norm(), 1e-12 * 20);
    const Moments m = moments(c2p, grid, a), m0 = moments(ref, grid, a);
    // Only interior actuators: an isotropic magnification scales the second moment by mag^2.
    if (m4.positions_m().row(a).norm() > 17.0) continue;
    ASSERT_LT((m.centroid - expect).norm(), 2e-3 * m4.pitch_m()) << a;
    ASSERT_NEAR(m.r2 / m0.r2, 1.05 * 1.05, 2e-3) << a;
  }
}

TEST(M4Cube, BilinearCubeReproducesTheAnalyticOperator) {
  // Sample the analytic IF (restricted to its petal) on a fine cube, then compare c2p from the
  // cube with the analytic c2p; the bilinear error is bounded by the Gaussian's curvature (below).
  const auto sys = testing::make_sample_system(16);
  const M4& m4 = sys->m4;
  const double sigma = m4.pitch_m() / std::sqrt(2 * -std::log(m4.options().coupling));
  const double h = sigma / 4;
  InfluenceCube cube;
  cube.pixel_m = h;
  const int n = static_cast<int>(std::ceil(44.0 / h));
  cube.origin_m = Eigen::Vector2d::Constant(-0.5 * (n - 1) * h);
  for (int a = 0; a < m4.n_actuators(); ++a) {
    Eigen::ArrayXXd map = Eigen::ArrayXXd::Zero(n, n);
    const Eigen::Vector2d pa = m4.positions_m().row(a).transpose();
    for (int ix = 0; ix < n; ++ix)
      for (int iy = 0; iy < n; ++iy) {
        const Eigen::Vector2d q = cube.origin_m + h * Eigen::Vector2d(ix, iy);
        if (m4.petal_of(q) == m4.petal()(a)) map(iy, ix) = m4.influence_function((q - pa).norm());
      }
    cube.maps.push_back(std::move(map));
  }
  const M4 from_cube(m4.options(), m4.positions_m(), cube, std::nullopt);
  const geometry::SquareGrid g = sys->wfs.pupil_grid();
  geometry::Misregistration mis{0.3, -0.2, 2.0, 1.01, 0.99};
  const Eigen::MatrixXd a = m4.c2p(g, 5.0, mis), b = from_cube.c2p(g, 5.0, mis);
  // 2-D bilinear: |error| <= h^2/8 (|f_xx| + |f_yy|) <= h^2 / (4 sigma^2); OPD = 2 x surface.
  const double bound = 2.0 * h * h / (4 * sigma * sigma);
  for (int ix = 0; ix < g.n; ++ix)
    for (int iy = 0; iy < g.n; ++iy) {
      // Skip pixels whose M4-frame point is within two cube pixels of a petal edge.
      const Eigen::Vector2d q = rot(mis.invert({g.x_m(ix), g.y_m(iy)}), -5.0);
      if (edge_distance(m4, q) < 2 * h) continue;
      ASSERT_LT((a.row(g.index(ix, iy)) - b.row(g.index(ix, iy))).cwiseAbs().maxCoeff(), bound) << ix << " " << iy;
    }
}

class M4StiffnessModels : public ::testing::TestWithParam<std::string> {};

TEST_P(M4StiffnessModels, SymmetricPsdBlockDiagonalWithPetalRigidBodyNullSpace) {
  auto o = testing::sample_options(24).m4;
  o.stiffness_model = GetParam();
  const M4 m4(o);
  const Eigen::MatrixXd k = m4.stiffness_n_per_m();
  const double norm = k.cwiseAbs().maxCoeff();
  EXPECT_LT((k - k.transpose()).cwiseAbs().maxCoeff(), 10 * kEps * norm);
  for (int a = 0; a < m4.n_actuators(); ++a)
    for (int b = 0; b < m4.n_actuators(); ++b)
      if (m4.petal()(a) != m4.petal()(b)) {
        ASSERT_EQ(k(a, b), 0.0);
      }
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(k);
  const double lmax = eig.eigenvalues().maxCoeff();
  EXPECT_GT(eig.eigenvalues().minCoeff(), -double(k.rows()) * 1e2 * kEps * lmax);
  // Null space: piston, tip, tilt of each petal = 3 x 6 eigenvalues ~ 0, the next one is not.
  const int null = 3 * m4.n_petals();
  EXPECT_LT(eig.eigenvalues()(null - 1), double(k.rows()) * 1e3 * kEps * lmax);
  EXPECT_GT(eig.eigenvalues()(null), 1e-8 * lmax);
}

TEST_P(M4StiffnessModels, LongSinusoidNeedsTheThinPlateForce) {
  // Interior of a petal: f = K w ~ D_p A k^4 w for w = a cos(k x_shell) (continuum plate,
  // A = sqrt(3)/2 h^2 the shell area per actuator), to O((k h)^2).
  M4Options o;
  o.stiffness_model = GetParam();
  const M4 m4(o);
  const double scale = o.shell_pitch_m / o.pitch_m;
  const double area = std::sqrt(3.0) / 2 * o.shell_pitch_m * o.shell_pitch_m;
  for (double period_pitches : {20.0, 2.0}) {
    const double kk = 2 * std::numbers::pi / (period_pitches * o.shell_pitch_m), amp = 1e-6;
    Eigen::VectorXd w(m4.n_actuators());
    for (int a = 0; a < m4.n_actuators(); ++a) w(a) = amp * std::cos(kk * scale * m4.positions_m()(a, 0));
    const Eigen::VectorXd f = m4.stiffness_n_per_m() * w;
    const double peak = m4.plate_rigidity_n_m() * area * std::pow(kk, 4) * amp;
    const double kh = kk * o.shell_pitch_m;
    int n = 0;
    double fmax = 0;
    for (int a = 0; a < m4.n_actuators(); ++a) {
      const Eigen::Vector2d q = m4.positions_m().row(a).transpose();
      // Central strip of petal 0 (>= 2.3 m from every petal edge): the thin-plate-spline model
      // treats the petal as part of an unbounded plate, so edges perturb over a wavelength.
      if (m4.petal()(a) != 0 || std::abs(q.y()) > 2.0 || q.x() < 8.0 || q.x() > 14.0) continue;
      if (period_pitches > 4) {
        ASSERT_NEAR(f(a), peak * w(a) / amp, kh * kh * peak) << a;
      }
      fmax = std::max(fmax, std::abs(f(a)));
      ++n;
    }
    EXPECT_GT(n, 50);
    std::cout << GetParam() << ": force for 1 um of surface at period " << period_pitches << " p: " << fmax
              << " N (continuum D_p A k^4 a = " << peak << " N)\n";
    // At Nyquist the point-force plate (thin-plate spline) stays within a factor 2 of the continuum.
    if (period_pitches == 2.0 && GetParam() == "thin_plate_spline") {
      EXPECT_GT(fmax, 0.5 * peak);
      EXPECT_LT(fmax, 1.1 * peak);
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Models, M4StiffnessModels, ::testing::Values("thin_plate_spline", "local"));

TEST(M4Stiffness, PetalPistonTipTiltCostNoForce) {
  const M4& m4 = default_m4();
  const auto& k = m4.stiffness_n_per_m();
  const double knorm = Eigen::MatrixXd(k.topLeftCorner(892, 892)).cwiseAbs().rowwise().sum().maxCoeff();  // inf-norm
  for (int q = 0; q < 6; ++q)
    for (int mode = 0; mode < 3; ++mode) {
      Eigen::VectorXd x = Eigen::VectorXd::Zero(m4.n_actuators());
      for (int a = 0; a < m4.n_actuators(); ++a)
        if (m4.petal()(a) == q) x(a) = mode == 0 ? 1e-6 : 1e-6 * m4.positions_m()(a, mode - 1) / 20.0;
      const double f = (k * x).cwiseAbs().maxCoeff();
      EXPECT_LT(f, 1e4 * kEps * knorm * x.cwiseAbs().maxCoeff()) << "petal " << q << " mode " << mode;
      // A focus-like shape on the same petal does cost force.
      Eigen::VectorXd y = Eigen::VectorXd::Zero(m4.n_actuators());
      for (int a = 0; a < m4.n_actuators(); ++a)
        if (m4.petal()(a) == q) y(a) = 1e-6 * m4.positions_m().row(a).squaredNorm() / 400.0;
      EXPECT_GT((k * y).cwiseAbs().maxCoeff(), 1e6 * f);
    }
}

TEST(M4Stiffness, LocalModelQuadraticEnergyIsTheKirchhoffValue) {
  // The local fits are exact for quadratics: for w = s (x^2 + y^2) in shell coordinates,
  // w_xx = w_yy = 2 s, w_xy = 0, so w^T K w = D_p A N (8 + 8 nu) s^2, A = sqrt(3)/2 h^2.
  M4Options o;
  o.stiffness_model = "local";
  const M4 m4(o);
  const double scale = o.shell_pitch_m / o.pitch_m, s = 1e-3;
  Eigen::VectorXd w(m4.n_actuators());
  for (int a = 0; a < m4.n_actuators(); ++a) w(a) = s * (scale * scale) * m4.positions_m().row(a).squaredNorm();
  const double area = std::sqrt(3.0) / 2 * o.shell_pitch_m * o.shell_pitch_m;
  const double expect = m4.plate_rigidity_n_m() * area * m4.n_actuators() * (8 + 8 * o.poisson_ratio) * s * s;
  EXPECT_NEAR(w.dot(m4.stiffness_n_per_m() * w), expect, 1e-8 * expect);
  // D_p = E t^3 / (12 (1 - nu^2)) = 59.3 N m for the 1.95 mm Zerodur shell (physics.md section 2).
  EXPECT_NEAR(m4.plate_rigidity_n_m(), 59.3, 0.1);
}

TEST(M4, DataConstructorChecksSizes) {
  const M4Options o;
  Eigen::MatrixX2d pos = M4::generate_layout(o);
  EXPECT_THROW(M4(o, pos, std::nullopt, Eigen::SparseMatrix<double>(3, 3)), DimensionMismatch);
  InfluenceCube cube;
  cube.pixel_m = 0.1;
  EXPECT_THROW(M4(o, pos, cube, std::nullopt), DimensionMismatch);
  Eigen::SparseMatrix<double> k(pos.rows(), pos.rows());
  k.setIdentity();
  const M4 m(o, pos, std::nullopt, k);
  EXPECT_EQ(m.n_actuators(), 5352);
  EXPECT_EQ(m.stiffness_n_per_m().nonZeros(), 5352);
  EXPECT_THROW(m.rotation_permutation(1), InvalidArgument);
}

TEST(M4, ValidateNamesEveryProblem) {
  M4Options o;
  o.coupling = 1.5;
  o.pitch_m = 0;
  o.poisson_ratio = 0.7;
  o.stiffness_model = "fem";
  Problems p;
  o.validate(p, "m4");
  EXPECT_EQ(p.size(), 4u);
  EXPECT_THROW(parse_stiffness_model("fem"), InvalidArgument);
  EXPECT_EQ(parse_stiffness_model(to_string(StiffnessModel::kLocal)), StiffnessModel::kLocal);
}

}  // namespace
}  // namespace srtc::dm

namespace srtc::dm {
namespace {

TEST(M4ActuatorMap, EachActuatorIsADiscOfItsPetalOnAGridHoldingTheLayout) {
  const M4& m4 = default_m4();
  for (int ppp : {2, 4}) {
    const ActuatorMap am = actuator_disc_map(m4, ppp);
    const double pix = m4.pitch_m() / ppp;
    EXPECT_DOUBLE_EQ(am.grid.pixel_m, pix);
    EXPECT_EQ(am.grid.n, static_cast<int>(std::ceil((2.0 * m4.positions_m().rowwise().norm().maxCoeff() + 2 * m4.pitch_m()) / pix)));
    // Brute force: every grid pixel within pitch / 4 of an actuator carries 1 + that actuator's
    // petal (the discs do not overlap: actuators are >= one pitch apart), every other pixel 0.
    long lit = 0, wrong = 0;
    for (int ix = 0; ix < am.grid.n; ++ix)
      for (int iy = 0; iy < am.grid.n; ++iy) {
        const Eigen::RowVector2d q(am.grid.x_m(ix), am.grid.y_m(iy));
        Eigen::Index a = 0;
        const double d = (m4.positions_m().rowwise() - q).rowwise().norm().minCoeff(&a);
        const double expected = d <= 0.25 * m4.pitch_m() ? 1.0 + m4.petal()(a) : 0.0;
        wrong += am.map(iy, ix) != expected;
        lit += expected > 0;
      }
    EXPECT_EQ(wrong, 0) << ppp << " pixels per pitch";
    // About pi (pitch / 4)^2 per actuator.
    const double disc_px = std::numbers::pi * std::pow(0.25 * ppp, 2);
    EXPECT_NEAR(static_cast<double>(lit) / m4.n_actuators(), disc_px, 0.5 * disc_px + 1.0);
    EXPECT_EQ(am.map.maxCoeff(), m4.n_petals());
  }
  EXPECT_THROW(actuator_disc_map(m4, 0), InvalidArgument);
  EXPECT_THROW(actuator_disc_map(m4, 65), InvalidArgument);
}

}  // namespace
}  // namespace srtc::dm
