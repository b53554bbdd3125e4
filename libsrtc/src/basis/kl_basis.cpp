#include "srtc/basis/kl_basis.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <vector>

#include "srtc/core/error.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/linalg/blas.hpp"
#include "srtc/linalg/dense_solvers.hpp"

namespace srtc::basis {
namespace {

using linalg::multiply;

// Seed modes whose singular value is below this fraction of the largest are treated as unseen
// (rounding level of double precision times a safety margin).
constexpr double kSeedRankTolerance = 1e-12;
// Above this fill fraction a sparse-dense product (one thread) is slower than a dense BLAS GEMM.
constexpr double kDenseStiffnessFraction = 0.01;

/// full(rows, cols) as a dense block (index lists into full).
Eigen::MatrixXd dense_block(const Eigen::MatrixXd& full, const std::vector<int>& rows, const std::vector<int>& cols) {
  Eigen::MatrixXd out(Eigen::Index(rows.size()), Eigen::Index(cols.size()));
  for (std::size_t j = 0; j < cols.size(); ++j)
    for (std::size_t i = 0; i < rows.size(); ++i) out(Eigen::Index(i), Eigen::Index(j)) = full(rows[i], cols[j]);
  return out;
}

Eigen::SparseMatrix<double> sparse_columns(const Eigen::SparseMatrix<double>& s, const std::vector<int>& cols) {
  Eigen::SparseMatrix<double> out(s.rows(), Eigen::Index(cols.size()));
  std::vector<Eigen::Triplet<double>> t;
  for (std::size_t j = 0; j < cols.size(); ++j)
    for (Eigen::SparseMatrix<double>::InnerIterator it(s, cols[j]); it; ++it)
      t.emplace_back(it.row(), Eigen::Index(j), it.value());
  out.setFromTriplets(t.begin(), t.end());
  return out;
}

void check_inputs(const KlInputs& in, const InfluenceCovariance& cov) {
  const Eigen::Index n_act = in.c2p.cols();
  if (in.c2p.rows() != in.grid.size())
    throw DimensionMismatch(expected_got("c2p rows", std::to_string(in.grid.size()), std::to_string(in.c2p.rows())));
  if (in.pupil.rows() != in.grid.n || in.pupil.cols() != in.grid.n || in.petal_labels.rows() != in.grid.n ||
      in.petal_labels.cols() != in.grid.n)
    throw DimensionMismatch(expected_got("pupil and petal_labels", "n x n maps on the grid (n = " +
                                         std::to_string(in.grid.n) + ")", "another size"));
  if (in.stiffness_n_per_m.rows() != n_act || in.stiffness_n_per_m.cols() != n_act)
    throw DimensionMismatch(expected_got("stiffness", std::to_string(n_act) + " x " + std::to_string(n_act),
                                         std::to_string(in.stiffness_n_per_m.rows()) + " x " +
                                             std::to_string(in.stiffness_n_per_m.cols())));
  if (cov.hht_m2.rows() != n_act || cov.hht_m2.cols() != n_act)
    throw DimensionMismatch(expected_got("HHt", std::to_string(n_act) + " x " + std::to_string(n_act),
                                         std::to_string(cov.hht_m2.rows()) + " x " + std::to_string(cov.hht_m2.cols())));
}

}  // namespace

constexpr EnumName<Slaving> kSlavingNames[] = {{Slaving::kMinForce, "min_force"}, {Slaving::kZero, "zero"}};
std::string_view to_string(Slaving s) { return enum_to_string(s, kSlavingNames); }
bool parse(std::string_view text, Slaving& out) { return enum_parse(text, out, kSlavingNames); }
std::vector<std::string_view> enum_names(Slaving) { return enum_names_of(kSlavingNames); }

std::string_view to_string(ModeKind k) {
  switch (k) {
    case ModeKind::kPetal: return "petal";
    case ModeKind::kTip: return "tip";
    case ModeKind::kTilt: return "tilt";
    case ModeKind::kKl: return "kl";
  }
  return "?";
}

void KlOptions::validate(Problems& problems, const std::string& path) const {
  check_min(problems, join_path(path, "n_modes"), n_modes, 0);
  check_min(problems, join_path(path, "force_penalty"), force_penalty, 0.0);
  check_greater(problems, join_path(path, "position_damping_m_per_n"), position_damping_m_per_n, 0.0);
  check_range(problems, join_path(path, "min_actuator_overlap"), min_actuator_overlap, 0.0, 1.0);
}

ModalBasis compute_kl_basis(const KlInputs& inputs, double r0_m, double L0_m, const KlOptions& options) {
  const InfluenceCovariance cov = influence_covariance(inputs.c2p, inputs.grid, inputs.pupil, r0_m, L0_m);
  ModalBasis b = compute_kl_basis(inputs, cov, options);
  b.report.time_covariance_s = cov.time_s;
  b.report.wall_time_s += cov.time_s;
  return b;
}

ModalBasis compute_kl_basis(const KlInputs& in, const InfluenceCovariance& cov, const KlOptions& options) {
  Problems problems;
  options.validate(problems, "basis");
  problems.throw_if_any("KL basis options");
  check_inputs(in, cov);
  Timer total, timer;
  ModalBasis out;
  KlReport& rep = out.report;
  rep.status = Status::kSuccess;  // the failures below say otherwise
  const Eigen::Index n_act = in.c2p.cols();
  rep.n_actuators = int(n_act);
  rep.pupil_variance_m2 = cov.pupil_variance_m2;
  const Eigen::Map<const Eigen::VectorXd> w(in.pupil.data(), in.pupil.size());
  const double n_pup = w.sum();  // N = sum(w)

  // Visible actuators: overlap sum(h w) / sum(h) >= min_actuator_overlap.
  const Eigen::VectorXd hw = in.c2p.transpose() * w;
  const Eigen::VectorXd hs = in.c2p.transpose() * Eigen::VectorXd::Ones(in.c2p.rows());
  std::vector<int> vis;
  for (Eigen::Index j = 0; j < n_act; ++j)
    if (hs(j) != 0.0 && hw(j) / hs(j) >= options.min_actuator_overlap) vis.push_back(int(j));
  const Eigen::Index nv = Eigen::Index(vis.size());
  rep.n_visible_actuators = int(nv);

  // Targets: petal indicators, then x (tip) and y (tilt) [m].
  int n_petals = in.petal_labels.maxCoeff();
  const Eigen::Index n_spm = n_petals + 2;
  if (nv <= n_spm) {
    rep.status = Status::kInvalidInput;
    rep.message = "only " + std::to_string(nv) + " actuators see the pupil";
    return out;
  }
  Eigen::MatrixXd targets = Eigen::MatrixXd::Zero(in.grid.size(), n_spm);
  for (int ix = 0; ix < in.grid.n; ++ix)
    for (int iy = 0; iy < in.grid.n; ++iy) {
      const Eigen::Index p = in.grid.index(ix, iy);
      const int lab = in.petal_labels(iy, ix);
      if (lab >= 1) targets(p, lab - 1) = 1.0;
      targets(p, n_petals) = in.grid.x_m(ix);
      targets(p, n_petals + 1) = in.grid.y_m(iy);
    }

  // Slaved actuators (not visible): zero commands, or the minimum-force extension of the visible
  // ones, x_u = E x_v with E = -K_uu^-1 K_uv, which leaves them force-free (f_u = K_uv x_v +
  // K_uu x_u = 0) and makes the forces of the visible ones f_v = S x_v with S = K_vv + K_vu E
  // the Schur complement (kl_basis.md). Every operator below is then the effective one on the
  // visible actuators: H_eff = H_v + H_u E, Delta = H_eff^T W H_eff, HHt_eff, K_eff.
  std::vector<int> slv;
  {
    std::vector<char> is_vis(std::size_t(n_act), 0);
    for (int j : vis) is_vis[std::size_t(j)] = 1;
    for (Eigen::Index j = 0; j < n_act; ++j)
      if (!is_vis[std::size_t(j)]) slv.push_back(int(j));
  }
  const bool min_force = options.slaving == Slaving::kMinForce && !slv.empty();
  const Eigen::Index ns = Eigen::Index(slv.size());
  rep.n_slaved_actuators = min_force ? int(ns) : 0;
  const Eigen::SparseMatrix<double> h = sparse_columns(in.c2p, vis);  // H_v (visible columns)
  const Eigen::SparseMatrix<double> u = w.asDiagonal() * h;           // W H_v
  Eigen::MatrixXd slave;                                              // E (ns x nv), min_force only
  Eigen::SparseMatrix<double> h_u;                                    // H_u (slaved columns)
  Eigen::MatrixXd delta, k_eff, hht = dense_block(cov.hht_m2, vis, vis);
  if (min_force) {
    const Eigen::MatrixXd k_full = Eigen::MatrixXd(in.stiffness_n_per_m);
    const Eigen::MatrixXd k_uu = dense_block(k_full, slv, slv), k_uv = dense_block(k_full, slv, vis);
    const Eigen::MatrixXd k_vv = dense_block(k_full, vis, vis);
    // K_uu is positive definite unless the slaved set holds a whole petal's rigid motion; a
    // relative ridge of 1e-12 keeps that case finite (such actuators then stay near zero).
    Eigen::MatrixXd kr = k_uu;
    kr.diagonal().array() += 1e-12 * std::max(1.0, k_uu.diagonal().mean());
    linalg::DenseCholesky chol_u;
    const Status su = chol_u.compute(kr);
    if (su != Status::kSuccess && su != Status::kIllConditioned) {
      rep.status = Status::kNumericalIssue;
      rep.message = "K_uu of the slaved actuators is not positive definite (stiffness not symmetric positive semi-definite?)";
      return out;
    }
    slave = -chol_u.solve(k_uv);
    k_eff = k_vv + multiply(k_uv, slave, true, false);
    k_eff = 0.5 * (k_eff + k_eff.transpose()).eval();
    h_u = sparse_columns(in.c2p, slv);
    const Eigen::SparseMatrix<double> wh_u = w.asDiagonal() * h_u;
    const Eigen::MatrixXd d_vu = Eigen::MatrixXd(Eigen::SparseMatrix<double>(h.transpose() * wh_u));  // nv x ns
    const Eigen::MatrixXd d_uu = Eigen::MatrixXd(Eigen::SparseMatrix<double>(h_u.transpose() * wh_u));
    const Eigen::MatrixXd d_vu_e = multiply(d_vu, slave);
    delta = Eigen::MatrixXd(Eigen::SparseMatrix<double>(h.transpose() * u)) + d_vu_e + d_vu_e.transpose() +
            multiply(slave, multiply(d_uu, slave), true, false);
    const Eigen::MatrixXd c_vu = dense_block(cov.hht_m2, vis, slv), c_uu = dense_block(cov.hht_m2, slv, slv);
    const Eigen::MatrixXd c_vu_e = multiply(c_vu, slave);
    hht += c_vu_e + c_vu_e.transpose() + multiply(slave, multiply(c_uu, slave), true, false);
  } else {
    delta = Eigen::MatrixXd(Eigen::SparseMatrix<double>(h.transpose() * u));
    k_eff = dense_block(Eigen::MatrixXd(in.stiffness_n_per_m), vis, vis);
  }
  delta = 0.5 * (delta + delta.transpose()).eval();
  hht = 0.5 * (hht + hht.transpose()).eval();
  // Squared force norm of a visible command: ||K [x_v; E x_v]||^2 = ||S x_v||^2 (min_force),
  // ||K(:, V) x_v||^2 (zero slaving).
  Eigen::MatrixXd ktk;
  if (min_force) {
    ktk = multiply(k_eff, k_eff, true, false);
  } else {
    const Eigen::SparseMatrix<double> k_cols = sparse_columns(in.stiffness_n_per_m, vis);
    ktk = Eigen::MatrixXd(Eigen::SparseMatrix<double>(k_cols.transpose() * k_cols));
  }

  // 1. Specific modes: C = (Delta / N + alpha K^T K)^-1 H^T W T / N, then orthonormalised.
  const double alpha = options.force_aware ? options.force_penalty : 0.0;
  Eigen::MatrixXd a = delta / n_pup;
  if (alpha > 0.0) a.noalias() += alpha * ktk;
  ktk.resize(0, 0);
  Eigen::MatrixXd rhs = (u.transpose() * targets) / n_pup;  // H_eff^T W T / N
  if (min_force) rhs.noalias() += slave.transpose() * (Eigen::MatrixXd(h_u.transpose() * (w.asDiagonal() * targets)) / n_pup);
  linalg::DenseCholesky chol_a;
  Status st = chol_a.compute(a);
  if (st != Status::kSuccess && st != Status::kIllConditioned) {
    rep.status = Status::kNumericalIssue;
    rep.message = "Delta / N + alpha K^T K is not positive definite: raise min_actuator_overlap";
    return out;
  }
  Eigen::MatrixXd c = chol_a.solve(rhs);
  {
    // Misfit of each target: ||H c - t||_W^2 / ||t||_W^2.
    Eigen::MatrixXd hc = h * c;
    if (min_force) hc += h_u * (slave * c);
    for (Eigen::Index k = 0; k < n_spm; ++k) {
      const Eigen::VectorXd r = hc.col(k) - targets.col(k);
      const double tt = targets.col(k).dot(w.asDiagonal() * targets.col(k));
      rep.specific_rms_residual = std::max(rep.specific_rms_residual, std::sqrt(r.dot(w.asDiagonal() * r) / tt));
    }
  }
  const Eigen::MatrixXd gs = c.transpose() * (delta * c) / n_pup;  // small Gram matrix
  Eigen::LLT<Eigen::MatrixXd> llt(gs);
  if (llt.info() != Eigen::Success) {
    rep.status = Status::kNumericalIssue;
    rep.message = "specific modes are linearly dependent on this pupil";
    return out;
  }
  // C_spm = C L^-T: C_spm^T Delta C_spm / N = I (Gram-Schmidt in the order petals, tip, tilt).
  const Eigen::MatrixXd c_spm = llt.matrixU().solve<Eigen::OnTheRight>(c);

  // 2. Seed basis. P = I - C_spm C_spm^T Delta / N; F_B = (K + I/beta)^-1 (or I); SVD of H P F_B
  // through the Gram matrix M = (P F_B)^T Delta (P F_B) = V S^2 V^T; SB = P F_B V S^-1 sqrt(N).
  timer.reset();
  Eigen::MatrixXd pf;
  if (options.force_aware) {
    Eigen::MatrixXd kb = k_eff;
    kb.diagonal().array() += 1.0 / options.position_damping_m_per_n;
    linalg::DenseCholesky chol_k;
    st = chol_k.compute(kb);
    if (st != Status::kSuccess && st != Status::kIllConditioned) {
      rep.status = Status::kNumericalIssue;
      rep.message = "K + I/beta is not positive definite (stiffness not symmetric positive semi-definite?)";
      return out;
    }
    const Eigen::MatrixXd fb = chol_k.inverse();
    // c_spm^T Delta F_B = (Delta c_spm)^T F_B (Delta symmetric).
    const Eigen::MatrixXd dc = multiply(delta, c_spm);
    pf = fb - c_spm * (multiply(dc, fb, true, false) / n_pup);
  } else {
    const Eigen::MatrixXd dc = multiply(delta, c_spm);
    pf = Eigen::MatrixXd::Identity(nv, nv) - c_spm * (dc.transpose() / n_pup);
  }
  const Eigen::MatrixXd dpf = multiply(delta, pf);
  Eigen::MatrixXd m = multiply(pf, dpf, true, false);
  m = 0.5 * (m + m.transpose()).eval();
  const linalg::SymmetricEigen seed = linalg::symmetric_eigen(m);
  m.resize(0, 0);
  const Eigen::Index n_seed_all = nv - n_spm;
  Eigen::Index n_kl = n_seed_all;
  if (options.n_modes > 0) n_kl = std::min<Eigen::Index>(n_kl, std::max<Eigen::Index>(0, options.n_modes - n_spm));
  // Force-aware: the KL modes live in the span of the n_kl seed modes of most OPD per unit force.
  Eigen::Index n_seed = options.force_aware ? n_kl : n_seed_all;
  while (n_seed > 0 && !(seed.values(n_seed - 1) > kSeedRankTolerance * seed.values(0))) --n_seed;
  if (n_seed < (options.force_aware ? n_kl : n_seed_all)) {
    rep.status = Status::kIllConditioned;
    rep.message = "seed basis rank " + std::to_string(n_seed) + " below the requested number of modes";
    n_kl = std::min(n_kl, n_seed);
  }
  const Eigen::VectorXd inv_s = seed.values.head(n_seed).cwiseSqrt().cwiseInverse() * std::sqrt(n_pup);
  const Eigen::MatrixXd sb = multiply(pf, seed.vectors.leftCols(n_seed)) * inv_s.asDiagonal();
  pf.resize(0, 0);
  rep.time_seed_s = timer.elapsed_s();

  // 3. Double diagonalisation: C_p = SB^T HHt SB / N^2 = V_c Lambda V_c^T; KL = SB V_c.
  timer.reset();
  Eigen::MatrixXd cp = multiply(sb, multiply(hht, sb), true, false) / (n_pup * n_pup);
  cp = 0.5 * (cp + cp.transpose()).eval();
  const linalg::SymmetricEigen kl = linalg::symmetric_eigen(cp);
  const Eigen::MatrixXd kl_modes = multiply(sb, kl.vectors.leftCols(n_kl));
  rep.time_kl_s = timer.elapsed_s();

  // Assemble m2c = [C_spm | KL] on all actuators.
  timer.reset();
  const Eigen::Index n_modes = n_spm + n_kl;
  Eigen::MatrixXd m2c_v(nv, n_modes);
  m2c_v.leftCols(n_spm) = c_spm;
  m2c_v.rightCols(n_kl) = kl_modes;
  out.m2c = Eigen::MatrixXd::Zero(n_act, n_modes);
  for (Eigen::Index i = 0; i < nv; ++i) out.m2c.row(vis[i]) = m2c_v.row(i);
  if (min_force) {
    const Eigen::MatrixXd m2c_u = multiply(slave, m2c_v);
    for (Eigen::Index i = 0; i < ns; ++i) out.m2c.row(slv[i]) = m2c_u.row(i);
  }
  out.kind.assign(std::size_t(n_modes), ModeKind::kKl);
  for (int k = 0; k < n_petals; ++k) out.kind[std::size_t(k)] = ModeKind::kPetal;
  out.kind[std::size_t(n_petals)] = ModeKind::kTip;
  out.kind[std::size_t(n_petals + 1)] = ModeKind::kTilt;

  // 4. Diagnostics: C_mo = m2c^T HHt m2c / N^2 (the basis is orthonormal: Delta_B = N I). Its KL
  // block is diag(Lambda) by construction, so only the n_spm rows of the specific modes are formed:
  //   C_mo = [C_ss C_sk; C_sk^T diag(Lambda)],  C_s. = C_spm^T HHt [C_spm | KL] / N^2.
  const Eigen::MatrixXd hc = multiply(hht, c_spm);
  const Eigen::MatrixXd c_s = multiply(hc, m2c_v, true, false) / (n_pup * n_pup);  // n_spm x n_modes
  out.variance_m2.resize(n_modes);
  out.variance_m2.head(n_spm) = c_s.leftCols(n_spm).diagonal();
  out.variance_m2.tail(n_kl) = kl.values.head(n_kl);
  // Forces per unit mode [N per m rms], n_act x n_modes. A stiffness with more than
  // kDenseStiffnessFraction non-zeros (FEM-like blocks) goes through the threaded dense GEMM.
  Eigen::MatrixXd f;
  const Eigen::SparseMatrix<double>& k_all = in.stiffness_n_per_m;
  if (double(k_all.nonZeros()) > kDenseStiffnessFraction * double(k_all.rows()) * double(k_all.cols()))
    f = multiply(Eigen::MatrixXd(k_all), out.m2c);
  else
    f = k_all * out.m2c;
  // diag(F C_mo F^T) = sum_k Lambda_k F_k^2 (KL) + F_s C_ss F_s^T + 2 F_s C_sk F_k^T (diagonals).
  Eigen::ArrayXd force2 = (f.rightCols(n_kl).array().square().rowwise() * kl.values.head(n_kl).transpose().array())
                              .rowwise().sum();
  const Eigen::MatrixXd fs_c = f.leftCols(n_spm) * c_s;  // n_act x n_modes
  force2 += (fs_c.leftCols(n_spm).array() * f.leftCols(n_spm).array()).rowwise().sum();
  force2 += 2.0 * (fs_c.rightCols(n_kl).array() * f.rightCols(n_kl).array()).rowwise().sum();
  out.rms_force_n = force2.max(0.0).sqrt().matrix();
  out.mode_rms_force_n = (out.variance_m2.array().max(0.0).sqrt() *
                          (f.colwise().norm().transpose().array() / std::sqrt(double(n_act))))
                             .matrix();
  out.fitting_error_m2.resize(n_modes);
  double captured = 0.0;
  for (Eigen::Index k = 0; k < n_modes; ++k) {
    captured += out.variance_m2(k);
    out.fitting_error_m2(k) = cov.pupil_variance_m2 - captured;
  }
  rep.n_specific = int(n_spm);
  rep.n_modes = int(n_modes);
  rep.rms_force_n = std::sqrt(out.rms_force_n.squaredNorm() / double(n_act));
  rep.fitting_error_m = std::sqrt(std::max(0.0, out.fitting_error_m2(n_modes - 1)));
  rep.time_diagnostics_s = timer.elapsed_s();
  rep.wall_time_s = total.elapsed_s();
  return out;
}

}  // namespace srtc::basis
