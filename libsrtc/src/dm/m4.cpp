// ELT M4 model: generated 6-fold symmetric layout, Gaussian thin-shell influence functions
// restricted to their own petal, c2p for any rotation / mis-registration, and a Kirchhoff
// free-plate stiffness matrix. Derivations: libsrtc/doc/m4_model.md.
#include "srtc/dm/m4.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <numbers>

#include "srtc/core/error.hpp"

namespace srtc::dm {
namespace {

constexpr double kDegToRad = std::numbers::pi / 180.0;
/// Actuators keep at least this many pitches (perpendicular distance) from the petal edges, so
/// actuators of neighbouring petals are at least one pitch apart across the (spider) gap.
constexpr double kEdgeMarginPitches = 0.5;
/// Neighbourhood radii [pitches] tried in turn for the local quadratic fit of the stiffness
/// model: the 1-ring first (interior nodes), larger rings at the edges of a petal.
constexpr double kFitRadiiPitches[] = {1.05, 1.8, 2.05, 2.7, 3.1, 4.1};
/// Minimum neighbours for the 5-parameter quadratic fit (one more than unknowns).
constexpr int kMinFitNeighbours = 6;
/// Smallest accepted reciprocal condition number of the fit's design matrix (pitch units).
constexpr double kFitMinRcond = 1e-6;

Eigen::Vector2d rotate(const Eigen::Vector2d& p, double angle_rad) {
  const double c = std::cos(angle_rad), s = std::sin(angle_rad);
  return {c * p.x() - s * p.y(), s * p.x() + c * p.y()};
}

double wrap_deg(double a) {
  a = std::fmod(a, 360.0);
  return a < 0 ? a + 360.0 : a;
}

}  // namespace

std::string to_string(StiffnessModel m) { return m == StiffnessModel::kLocal ? "local" : "thin_plate_spline"; }

StiffnessModel parse_stiffness_model(std::string_view text) {
  if (text == "thin_plate_spline") return StiffnessModel::kThinPlateSpline;
  if (text == "local") return StiffnessModel::kLocal;
  throw InvalidArgument(expected_got("m4.stiffness_model", "thin_plate_spline or local", "'" + std::string(text) + "'"));
}

void M4Options::validate(Problems& problems, const std::string& path) const {
  // Ranges that keep generate_layout bounded: its lattice spans (inner_radius_m / pitch_m + a few)^2
  // sites per try and grows by 1.25 until actuators_per_petal sites are found.
  check_range(problems, join_path(path, "n_petals"), n_petals, 1, kMaxPetals);
  check_range(problems, join_path(path, "actuators_per_petal"), actuators_per_petal, 1, kMaxActuatorsPerPetal);
  if (!(pitch_m >= kMinPitchM && pitch_m <= kMaxPitchM))
    problems.add(join_path(path, "pitch_m"), value_text(pitch_m),
                 "must be in [" + value_text(kMinPitchM) + ", " + value_text(kMaxPitchM) + "] m");
  check_min(problems, join_path(path, "inner_radius_m"), inner_radius_m, 0.0);
  if (pitch_m >= kMinPitchM && pitch_m <= kMaxPitchM && inner_radius_m > kMaxInnerRadiusPitches * pitch_m)
    problems.add(join_path(path, "inner_radius_m"), value_text(inner_radius_m),
                 "must be <= " + value_text(kMaxInnerRadiusPitches) + " x pitch_m = " +
                     value_text(kMaxInnerRadiusPitches * pitch_m) + " m");
  if (!(support_radius_pitches <= kMaxSupportRadiusPitches))
    problems.add(join_path(path, "support_radius_pitches"), value_text(support_radius_pitches),
                 "must be <= " + value_text(kMaxSupportRadiusPitches));
  if (!(coupling > 0.0 && coupling < 1.0)) problems.add(join_path(path, "coupling"), value_text(coupling), "must be in (0, 1)");
  check_greater(problems, join_path(path, "support_radius_pitches"), support_radius_pitches, 0.0);
  check_greater(problems, join_path(path, "shell_thickness_m"), shell_thickness_m, 0.0);
  check_greater(problems, join_path(path, "youngs_modulus_pa"), youngs_modulus_pa, 0.0);
  if (!(poisson_ratio >= 0.0 && poisson_ratio < 0.5))
    problems.add(join_path(path, "poisson_ratio"), value_text(poisson_ratio), "must be in [0, 0.5)");
  check_greater(problems, join_path(path, "shell_pitch_m"), shell_pitch_m, 0.0);
  if (stiffness_model != "thin_plate_spline" && stiffness_model != "local")
    problems.add(join_path(path, "stiffness_model"), stiffness_model, "must be thin_plate_spline or local");
}

int M4::petal_of(const Eigen::Vector2d& p_m) const {
  const double width = 360.0 / options_.n_petals;
  const double a = std::atan2(p_m.y(), p_m.x()) / kDegToRad;
  const int k = static_cast<int>(std::floor(wrap_deg(a - options_.petal_centre_deg + 0.5 * width) / width));
  return std::min(k, options_.n_petals - 1);
}

Eigen::MatrixX2d M4::generate_layout(const M4Options& o) {
  // Petal 0: hexagonal lattice of pitch p, rows along the petal centre direction u, kept inside
  // the sector |angle - centre| < 180/n_petals with a margin to both edges and outside
  // inner_radius_m; the actuators_per_petal points of smallest radius are taken (this sets the
  // outer radius). Petal k = petal 0 rotated by k * 360 / n_petals.
  const double p = o.pitch_m;
  const double half = 0.5 * 360.0 / o.n_petals * kDegToRad;
  const double centre = o.petal_centre_deg * kDegToRad;
  const Eigen::Vector2d u(std::cos(centre), std::sin(centre)), v(-u.y(), u.x());
  // Edge lines through the origin at centre +- half; inward normals.
  const Eigen::Vector2d e1 = rotate(u, half), e2 = rotate(u, -half);
  const Eigen::Vector2d n1(e1.y(), -e1.x()), n2(-e2.y(), e2.x());  // both point into the sector
  const double margin = kEdgeMarginPitches * p;
  const int n = o.actuators_per_petal;
  double reach = o.inner_radius_m + 4 * p;
  std::vector<std::pair<double, Eigen::Vector2d>> pts;
  const double sqrt3 = std::sqrt(3.0);
  for (;;) {
    pts.clear();
    const int jmax = static_cast<int>(std::ceil(reach / (p * sqrt3 / 2))) + 1;
    const int imax = static_cast<int>(std::ceil(reach / p)) + jmax + 1;
    for (int j = -jmax; j <= jmax; ++j)
      for (int i = -imax; i <= imax; ++i) {
        const double a = p * (i + 0.5 * j), b = p * j * sqrt3 / 2;  // along u, along v
        const Eigen::Vector2d q = a * u + b * v;
        const double r = q.norm();
        if (a <= 0 || r < o.inner_radius_m || r > reach) continue;
        if (n1.dot(q) < margin || n2.dot(q) < margin) continue;
        pts.push_back({r, q});
      }
    if (static_cast<int>(pts.size()) >= n) break;
    // Validated options need ~log(n)/log(1.25) tries; anything else is a bug, not a wait.
    if (reach > 1e6 * (o.inner_radius_m + n * p))
      throw NumericalError("m4 layout: " + std::to_string(pts.size()) + " of " + std::to_string(n) +
                           " actuators per petal fit (pitch_m " + value_text(p) + ", n_petals " +
                           std::to_string(o.n_petals) + ")");
    reach *= 1.25;
  }
  std::sort(pts.begin(), pts.end(), [&](const auto& x, const auto& y) {
    if (x.first != y.first) return x.first < y.first;
    return v.dot(x.second) < v.dot(y.second);
  });
  Eigen::MatrixX2d out(Eigen::Index(n) * o.n_petals, 2);
  for (int k = 0; k < o.n_petals; ++k)
    for (int i = 0; i < n; ++i) out.row(Eigen::Index(k) * n + i) = rotate(pts[i].second, k * 2 * half).transpose();
  return out;
}

M4::M4(const M4Options& options) : M4(options, std::nullopt, std::nullopt, std::nullopt) {}

M4::M4(const M4Options& options, std::optional<Eigen::MatrixX2d> positions_m, std::optional<InfluenceCube> influence,
       std::optional<Eigen::SparseMatrix<double>> stiffness_n_per_m)
    : options_(options) {
  Problems problems;
  options_.validate(problems, "m4");
  problems.throw_if_any("m4 options");
  generated_ = !positions_m.has_value();
  positions_ = generated_ ? generate_layout(options_) : std::move(*positions_m);
  if (positions_.rows() == 0) throw InvalidArgument("M4: the actuator position list is empty");
  petal_.resize(positions_.rows());
  for (Eigen::Index a = 0; a < positions_.rows(); ++a) petal_(a) = petal_of(positions_.row(a).transpose());
  if (influence) {
    if (static_cast<Eigen::Index>(influence->maps.size()) != positions_.rows())
      throw DimensionMismatch(expected_got("M4 influence cube", std::to_string(positions_.rows()) + " maps (one per actuator)",
                                           std::to_string(influence->maps.size()) + " maps"));
    if (!(influence->pixel_m > 0)) throw InvalidArgument(expected_got("M4 influence cube pixel_m", "> 0", std::to_string(influence->pixel_m)));
    cube_ = std::move(influence);
    // Bounding box of the non-zero samples of each map, for c2p.
    cube_boxes_.resize(cube_->maps.size());
    for (std::size_t a = 0; a < cube_->maps.size(); ++a) {
      const auto& m = cube_->maps[a];
      Eigen::Vector4i box(m.cols(), -1, m.rows(), -1);  // ix0, ix1, iy0, iy1
      for (Eigen::Index ix = 0; ix < m.cols(); ++ix)
        for (Eigen::Index iy = 0; iy < m.rows(); ++iy)
          if (m(iy, ix) != 0.0) {
            box(0) = std::min<int>(box(0), int(ix));
            box(1) = std::max<int>(box(1), int(ix));
            box(2) = std::min<int>(box(2), int(iy));
            box(3) = std::max<int>(box(3), int(iy));
          }
      cube_boxes_[a] = box;
    }
  }
  if (stiffness_n_per_m) {
    if (stiffness_n_per_m->rows() != positions_.rows() || stiffness_n_per_m->cols() != positions_.rows())
      throw DimensionMismatch(expected_got("M4 stiffness matrix", std::to_string(positions_.rows()) + " x " + std::to_string(positions_.rows()),
                                           std::to_string(stiffness_n_per_m->rows()) + " x " + std::to_string(stiffness_n_per_m->cols()),
                                           "K is n_act x n_act in N/m, actuators in the order of the positions"));
    stiffness_ = std::move(*stiffness_n_per_m);
  } else {
    stiffness_ = parse_stiffness_model(options_.stiffness_model) == StiffnessModel::kLocal ? thin_plate_stiffness()
                                                                                          : thin_plate_spline_stiffness();
  }
}

double M4::plate_rigidity_n_m() const {
  const auto& o = options_;
  return o.youngs_modulus_pa * std::pow(o.shell_thickness_m, 3) / (12.0 * (1.0 - o.poisson_ratio * o.poisson_ratio));
}

double M4::influence_function(double r_m) const {
  // Gaussian f(r) = c^((r/p)^2): unit peak, f(p) = coupling c; zero beyond the support radius.
  const double rho = r_m / options_.pitch_m;
  if (rho > options_.support_radius_pitches) return 0.0;
  return std::exp(std::log(options_.coupling) * rho * rho);
}

Eigen::MatrixX2d M4::positions_in_wfs_frame(double rotation_deg, const geometry::Misregistration& misreg) const {
  Eigen::MatrixX2d out(positions_.rows(), 2);
  for (Eigen::Index a = 0; a < positions_.rows(); ++a)
    out.row(a) = misreg.apply(rotate(positions_.row(a).transpose(), rotation_deg * kDegToRad)).transpose();
  return out;
}

Eigen::SparseMatrix<double> M4::c2p(const geometry::SquareGrid& grid, double rotation_deg,
                                    const geometry::Misregistration& misreg) const {
  return c2p(grid, rotation_deg, misreg, Eigen::VectorXd());
}

Eigen::SparseMatrix<double> M4::c2p(const geometry::SquareGrid& grid, double rotation_deg,
                                    const geometry::Misregistration& misreg, const Eigen::VectorXd& width_factors) const {
  if (width_factors.size() > 0) {
    if (width_factors.size() != positions_.rows())
      throw InvalidArgument(expected_got("M4 influence-function width factors", std::to_string(positions_.rows()) + " values",
                                         std::to_string(width_factors.size())));
    if (!(width_factors.array() > 0.0).all() || !width_factors.allFinite())
      throw InvalidArgument("M4 influence-function width factors: every factor must be finite and > 0");
    if (cube_)
      throw InvalidArgument("M4 influence-function width factors: only for the analytic influence functions (m4.influence_fits is set)");
  }
  // Pixel centre q (PWFS frame) -> M4 frame m = R(-theta) misreg^-1(q); IF evaluated there.
  constexpr double kReflection = 2.0;  // OPD = 2 x surface
  const double theta = rotation_deg * kDegToRad;
  const double mag = std::max(misreg.magnification_x, misreg.magnification_y);
  const auto to_m4 = [&](const Eigen::Vector2d& q) { return rotate(misreg.invert(q), -theta); };
  const auto index_range = [&grid](double lo_m, double hi_m, int& i0, int& i1) {
    i0 = std::max(0, static_cast<int>(std::floor(lo_m / grid.pixel_m + 0.5 * (grid.n - 1))));
    i1 = std::min(grid.n - 1, static_cast<int>(std::ceil(hi_m / grid.pixel_m + 0.5 * (grid.n - 1))));
  };
  const Eigen::MatrixX2d wfs = positions_in_wfs_frame(rotation_deg, misreg);
  std::vector<Eigen::Triplet<double>> triplets;
  for (Eigen::Index a = 0; a < positions_.rows(); ++a) {
    double x_lo, x_hi, y_lo, y_hi;
    if (cube_) {
      // Transform the corners of the map's non-zero box to the PWFS frame.
      const Eigen::Vector4i& b = cube_boxes_[std::size_t(a)];
      if (b(1) < b(0)) continue;
      x_lo = y_lo = 1e300;
      x_hi = y_hi = -1e300;
      for (int cx : {b(0) - 1, b(1) + 1})
        for (int cy : {b(2) - 1, b(3) + 1}) {
          const Eigen::Vector2d m = cube_->origin_m + cube_->pixel_m * Eigen::Vector2d(cx, cy);
          const Eigen::Vector2d q = misreg.apply(rotate(m, theta));
          x_lo = std::min(x_lo, q.x()), x_hi = std::max(x_hi, q.x());
          y_lo = std::min(y_lo, q.y()), y_hi = std::max(y_hi, q.y());
        }
    } else {
      const double r = options_.support_radius_pitches * options_.pitch_m * mag * (width_factors.size() > 0 ? width_factors[a] : 1.0);
      x_lo = wfs(a, 0) - r, x_hi = wfs(a, 0) + r, y_lo = wfs(a, 1) - r, y_hi = wfs(a, 1) + r;
    }
    int ix0, ix1, iy0, iy1;
    index_range(x_lo, x_hi, ix0, ix1);
    index_range(y_lo, y_hi, iy0, iy1);
    const Eigen::Vector2d pa = positions_.row(a).transpose();
    for (int ix = ix0; ix <= ix1; ++ix)
      for (int iy = iy0; iy <= iy1; ++iy) {
        const Eigen::Vector2d m = to_m4({grid.x_m(ix), grid.y_m(iy)});
        double s = 0.0;
        if (cube_) {
          s = cube_value(std::size_t(a), m);
        } else if (petal_of(m) == petal_(a)) {
          s = influence_function(width_factors.size() > 0 ? (m - pa).norm() / width_factors[a] : (m - pa).norm());
        }
        if (s != 0.0) triplets.emplace_back(grid.index(ix, iy), int(a), kReflection * s);
      }
  }
  Eigen::SparseMatrix<double> out(grid.size(), positions_.rows());
  out.setFromTriplets(triplets.begin(), triplets.end());
  return out;
}

double M4::cube_value(std::size_t a, const Eigen::Vector2d& m) const {
  // Bilinear interpolation of map a at M4-frame point m; zero outside the map.
  const auto& map = cube_->maps[a];
  const Eigen::Vector2d f = (m - cube_->origin_m) / cube_->pixel_m;
  const double fx = std::floor(f.x()), fy = std::floor(f.y());
  const int ix = static_cast<int>(fx), iy = static_cast<int>(fy);
  if (ix < -1 || iy < -1 || ix >= map.cols() || iy >= map.rows()) return 0.0;
  const double tx = f.x() - fx, ty = f.y() - fy;
  const auto at = [&map](int x, int y) { return (x < 0 || y < 0 || x >= map.cols() || y >= map.rows()) ? 0.0 : map(y, x); };
  return (1 - tx) * (1 - ty) * at(ix, iy) + tx * (1 - ty) * at(ix + 1, iy) + (1 - tx) * ty * at(ix, iy + 1) +
         tx * ty * at(ix + 1, iy + 1);
}

Eigen::SparseMatrix<double> M4::thin_plate_stiffness() const {
  // Kirchhoff free plate, discretised on the actuator graph (m4_model.md section 3):
  //   U = (D_p / 2) sum_i A [ nu (w_xx + w_yy)^2 + (1 - nu)(w_xx^2 + w_yy^2 + 2 w_xy^2) ]_i,
  // with the Hessian at node i from a least-squares quadratic fit to its neighbours (same petal),
  // w_j - w_i = g . d + d^T H d / 2; exact for polynomials of degree <= 2, so piston, tip and
  // tilt cost no energy. K = d^2 U / dw^2 = D_p A sum_i [nu l l^T + (1-nu)(a a^T + b b^T + 2 c c^T)]
  // (a, b, c the rows giving w_xx, w_yy, w_xy; l = a + b), A = sqrt(3)/2 h^2 the area per actuator
  // on the shell (h = shell_pitch_m); positions are scaled to the shell by h / pitch_m.
  const auto& o = options_;
  const double scale = o.shell_pitch_m / o.pitch_m;
  const double area = std::sqrt(3.0) / 2.0 * o.shell_pitch_m * o.shell_pitch_m;
  const double dp = plate_rigidity_n_m();
  const double nu = o.poisson_ratio;
  const Eigen::Index n = positions_.rows();
  std::vector<Eigen::Triplet<double>> triplets;
  std::vector<int> nb;
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector2d pi = positions_.row(i).transpose();
    Eigen::MatrixXd coef;  // 3 x n_nb: rows w_xx, w_xy, w_yy per unit neighbour value
    bool ok = false;
    for (double radius : kFitRadiiPitches) {
      nb.clear();
      const double r2 = radius * radius * o.pitch_m * o.pitch_m;
      for (Eigen::Index j = 0; j < n; ++j)
        if (j != i && petal_(j) == petal_(i) && (positions_.row(j).transpose() - pi).squaredNorm() <= r2) nb.push_back(int(j));
      if (static_cast<int>(nb.size()) < kMinFitNeighbours) continue;
      Eigen::MatrixXd design(nb.size(), 5);  // in pitch units for conditioning
      for (std::size_t k = 0; k < nb.size(); ++k) {
        const Eigen::Vector2d d = (positions_.row(nb[k]).transpose() - pi) / o.pitch_m;
        design.row(Eigen::Index(k)) << d.x(), d.y(), 0.5 * d.x() * d.x(), d.x() * d.y(), 0.5 * d.y() * d.y();
      }
      Eigen::JacobiSVD<Eigen::MatrixXd> svd(design, Eigen::ComputeThinU | Eigen::ComputeThinV);
      const auto& sv = svd.singularValues();
      if (sv(4) < kFitMinRcond * sv(0)) continue;
      const Eigen::MatrixXd pinv = svd.matrixV() * sv.cwiseInverse().asDiagonal() * svd.matrixU().transpose();
      const double h2 = std::pow(o.pitch_m * scale, 2);  // pitch units -> shell metres
      coef = pinv.bottomRows(3) / h2;
      ok = true;
      break;
    }
    if (!ok)
      throw NumericalError("M4 stiffness: actuator " + std::to_string(i) +
                           " has too few well-placed neighbours in its petal for the plate model; provide a stiffness matrix");
    // Operators over the support {i} U nb: value at i = -(sum of neighbour coefficients).
    const int m = static_cast<int>(nb.size()) + 1;
    Eigen::MatrixXd ops(3, m);
    ops.rightCols(m - 1) = coef;
    ops.col(0) = -coef.rowwise().sum();
    const Eigen::RowVectorXd a = ops.row(0), c = ops.row(1), b = ops.row(2), l = a + b;  // xx, xy, yy
    const Eigen::MatrixXd local =
        dp * area * (nu * l.transpose() * l + (1 - nu) * (a.transpose() * a + b.transpose() * b + 2 * c.transpose() * c));
    const auto node = [&](int k) { return k == 0 ? int(i) : nb[std::size_t(k - 1)]; };
    for (int r = 0; r < m; ++r)
      for (int s = 0; s < m; ++s) triplets.emplace_back(node(r), node(s), local(r, s));
  }
  Eigen::SparseMatrix<double> k(n, n);
  k.setFromTriplets(triplets.begin(), triplets.end());
  // Symmetrise the round-off of the triplet sums: K = (K + K^T) / 2.
  Eigen::SparseMatrix<double> kt = k.transpose();
  return 0.5 * (k + kt);
}

Eigen::SparseMatrix<double> M4::thin_plate_spline_stiffness() const {
  // Free thin plate loaded by point forces F_i at the actuators (m4_model.md section 3):
  //   D_p lap^2 w = sum_i F_i delta(x - x_i)  =>  w(x) = sum_i c_i phi(|x - x_i|) + a0 + a1 x + a2 y,
  // phi(r) = r^2 log r (lap^2 phi = 8 pi delta), F_i = 8 pi D_p c_i, with the equilibrium
  // conditions sum F_i = sum F_i x_i = sum F_i y_i = 0. Given w at the actuators,
  //   [Phi P; P^T 0] [c; a] = [w; 0],  so  K = 8 pi D_p B,  B = top-left n x n block of the inverse.
  // B is symmetric PSD with null space {1, x, y}. Solved per petal (shells are separate), in shell
  // pitch units rho = r / h (phi scales by h^2 up to terms the constraints remove): K = 8 pi D_p B_rho / h^2.
  const auto& o = options_;
  const double h = o.shell_pitch_m;
  const double scale = 1.0 / o.pitch_m;  // M1 metres -> shell pitch units
  const double factor = 8.0 * std::numbers::pi * plate_rigidity_n_m() / (h * h);
  std::vector<Eigen::Triplet<double>> triplets;
  for (int q = 0; q < o.n_petals; ++q) {
    std::vector<int> idx;
    for (Eigen::Index a = 0; a < positions_.rows(); ++a)
      if (petal_(a) == q) idx.push_back(int(a));
    const int n = static_cast<int>(idx.size());
    if (n == 0) continue;
    if (n < 3) throw NumericalError("M4 stiffness: petal " + std::to_string(q) + " has fewer than 3 actuators");
    Eigen::MatrixXd m = Eigen::MatrixXd::Zero(n + 3, n + 3);
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector2d pi = positions_.row(idx[i]).transpose() * scale;
      for (int j = 0; j < i; ++j) {
        const double r2 = (positions_.row(idx[j]).transpose() * scale - pi).squaredNorm();
        const double phi = r2 > 0 ? 0.5 * r2 * std::log(r2) : 0.0;  // r^2 log r
        m(i, j) = m(j, i) = phi;
      }
      m(i, n) = m(n, i) = 1.0;
      m(i, n + 1) = m(n + 1, i) = pi.x();
      m(i, n + 2) = m(n + 2, i) = pi.y();
    }
    const Eigen::PartialPivLU<Eigen::MatrixXd> lu(m);
    Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(n + 3, n);
    rhs.topRows(n).setIdentity();
    const Eigen::MatrixXd sol = lu.solve(rhs);
    if (!sol.allFinite()) throw NumericalError("M4 stiffness: thin-plate spline system is singular for petal " + std::to_string(q));
    // Theory: B P = 0 and B = B^T. Enforce both against round-off (the saddle-point system has a
    // condition number ~ 1e8 in pitch units): B <- Q (B + B^T)/2 Q, Q = I - P (P^T P)^-1 P^T.
    Eigen::MatrixXd pm(n, 3);
    for (int i = 0; i < n; ++i) pm.row(i) << 1.0, m(i, n + 1), m(i, n + 2);
    const Eigen::MatrixXd pq = pm.householderQr().householderQ() * Eigen::MatrixXd::Identity(n, 3);  // orthonormal basis of span(P)
    Eigen::MatrixXd b = 0.5 * (sol.topRows(n) + sol.topRows(n).transpose());
    b -= pq * (pq.transpose() * b);
    b -= (b * pq) * pq.transpose();
    b = 0.5 * (b + b.transpose()).eval();
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) triplets.emplace_back(idx[i], idx[j], factor * b(i, j));
  }
  Eigen::SparseMatrix<double> k(positions_.rows(), positions_.rows());
  k.setFromTriplets(triplets.begin(), triplets.end());
  return k;
}

std::vector<int> M4::rotation_permutation(int k) const {
  if (!generated_)
    throw InvalidArgument("M4::rotation_permutation: defined for the generated layout only (positions came from data)");
  const int np = options_.n_petals, per = options_.actuators_per_petal;
  std::vector<int> perm(std::size_t(np) * per);
  const int kk = ((k % np) + np) % np;
  for (int q = 0; q < np; ++q)
    for (int i = 0; i < per; ++i) perm[std::size_t(q) * per + i] = ((q + kk) % np) * per + i;
  return perm;
}

ActuatorMap actuator_disc_map(const M4& m4, int pixels_per_pitch) {
  constexpr int kMaxPixelsPerPitch = 64;
  if (pixels_per_pitch < 1 || pixels_per_pitch > kMaxPixelsPerPitch)
    throw InvalidArgument(expected_got("actuator map pixels_per_pitch", "1 to " + std::to_string(kMaxPixelsPerPitch),
                                       std::to_string(pixels_per_pitch)));
  const double extent = 2.0 * m4.positions_m().rowwise().norm().maxCoeff() + 2 * m4.pitch_m();
  const double pix = m4.pitch_m() / pixels_per_pitch;
  ActuatorMap out{{}, geometry::SquareGrid{static_cast<int>(std::ceil(extent / pix)), pix}};
  const geometry::SquareGrid& g = out.grid;
  out.map = Eigen::MatrixXd::Zero(g.n, g.n);
  const double r = 0.25 * m4.pitch_m(), c = 0.5 * (g.n - 1);
  for (int a = 0; a < m4.n_actuators(); ++a) {
    const double x = m4.positions_m()(a, 0), y = m4.positions_m()(a, 1);
    const int ix0 = std::max(0, static_cast<int>(std::floor((x - r) / pix + c)));
    const int ix1 = std::min(g.n - 1, static_cast<int>(std::ceil((x + r) / pix + c)));
    const int iy0 = std::max(0, static_cast<int>(std::floor((y - r) / pix + c)));
    const int iy1 = std::min(g.n - 1, static_cast<int>(std::ceil((y + r) / pix + c)));
    for (int ix = ix0; ix <= ix1; ++ix)
      for (int iy = iy0; iy <= iy1; ++iy)
        if (std::hypot(g.x_m(ix) - x, g.y_m(iy) - y) <= r) out.map(iy, ix) = 1 + m4.petal()(a);
  }
  return out;
}

}  // namespace srtc::dm
