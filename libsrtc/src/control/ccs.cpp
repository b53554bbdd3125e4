// CCS saturation management of M4 (see control/ccs.hpp and doc/control.md).
#include "srtc/control/ccs.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "srtc/core/error.hpp"
#include "srtc/linalg/blas.hpp"

namespace srtc::control {
namespace {

/// Step 1 aims this fraction below the limits, so that float rounding of s * x never puts a
/// scaled shape above a limit (which step 3 would then drop): 8 float epsilons.
constexpr float kScaleMargin = 8 * std::numeric_limits<float>::epsilon();

float max_abs(const Eigen::VectorXf& v) noexcept { return v.size() ? v.cwiseAbs().maxCoeff() : 0.0f; }
float max_abs_diff(const Eigen::VectorXf& a, const Eigen::VectorXf& b) noexcept {
  return a.size() ? (a - b).cwiseAbs().maxCoeff() : 0.0f;
}

/// Largest s in [0, 1] with |s a_i| <= g and |s a_i - b_i| <= v for every i; when no s meets
/// every speed bound, the largest s meeting the gap bound alone (step 3 then decides).
float feasible_scale(const Eigen::VectorXf& a, const Eigen::VectorXf& b, float g, float v) noexcept {
  float hi = 1.0f, lo = 0.0f;
  float gap_hi = 1.0f;
  bool feasible = true;
  for (Eigen::Index i = 0; i < a.size(); ++i) {
    const float ai = a(i), bi = b(i);
    if (ai == 0.0f) {
      if (std::abs(bi) > v) feasible = false;
      continue;
    }
    const float aa = std::abs(ai);
    gap_hi = std::min(gap_hi, g / aa);
    // b - v <= s a <= b + v
    const float s1 = (bi - v) / ai, s2 = (bi + v) / ai;
    lo = std::max(lo, std::min(s1, s2));
    hi = std::min(hi, std::max(s1, s2));
  }
  hi = std::min(hi, gap_hi);
  if (!feasible || lo > hi) return std::max(0.0f, gap_hi);
  return std::max(0.0f, hi);
}

}  // namespace

void CcsOptions::validate(Problems& p, const std::string& path) const {
  check_greater(p, join_path(path, "max_gap_m"), max_gap_m, 0.0);
  check_greater(p, join_path(path, "max_speed_m_per_s"), max_speed_m_per_s, 0.0);
  check_greater(p, join_path(path, "max_force_n"), max_force_n, 0.0);
  check_min(p, join_path(path, "modes_cut_per_iteration"), modes_cut_per_iteration, 1);
  check_min(p, join_path(path, "modes_in_gap_analysis"), modes_in_gap_analysis, 1);
  check_range(p, join_path(path, "min_modes_kept_fraction"), min_modes_kept_fraction, 0.0, 1.0);
}

Ccs::Ccs(CcsOptions options) : options_(options) {
  Problems problems;
  options_.validate(problems, "ccs");
  problems.throw_if_any("ccs options");
}

void Ccs::prepare(const Eigen::Ref<const Eigen::MatrixXf>& m2c, const Eigen::SparseMatrix<double>& stiffness,
                  double frame_period_s) {
  const Eigen::Index n_act = m2c.rows(), n_modes = m2c.cols();
  if (n_act < 1 || n_modes < 1)
    throw DimensionMismatch(expected_got("Ccs::prepare m2c", "n_act x n_modes with both >= 1",
                                         std::to_string(n_act) + "x" + std::to_string(n_modes)));
  if (stiffness.rows() != n_act || stiffness.cols() != n_act)
    throw DimensionMismatch(expected_got("Ccs::prepare stiffness K",
                                         std::to_string(n_act) + "x" + std::to_string(n_act) + " (n_act of m2c)",
                                         std::to_string(stiffness.rows()) + "x" + std::to_string(stiffness.cols())));
  if (!(frame_period_s > 0))
    throw InvalidArgument(expected_got("Ccs::prepare frame_period_s", "> 0", std::to_string(frame_period_s)));
  period_s_ = frame_period_s;
  m2c_ = m2c;
  // Connected blocks of K (union-find over its non-zeros): the petals for M4.
  std::vector<int> parent(static_cast<std::size_t>(n_act));
  for (Eigen::Index i = 0; i < n_act; ++i) parent[std::size_t(i)] = int(i);
  auto find = [&](int i) {
    while (parent[std::size_t(i)] != i) i = parent[std::size_t(i)] = parent[std::size_t(parent[std::size_t(i)])];
    return i;
  };
  for (Eigen::Index j = 0; j < stiffness.outerSize(); ++j)
    for (Eigen::SparseMatrix<double>::InnerIterator it(stiffness, j); it; ++it)
      if (it.value() != 0.0) {
        const int a = find(int(it.row())), b = find(int(j));
        if (a != b) parent[std::size_t(std::max(a, b))] = std::min(a, b);
      }
  std::vector<int> block_of(static_cast<std::size_t>(n_act), -1);
  blocks_.clear();
  for (Eigen::Index i = 0; i < n_act; ++i) {
    const int r = find(int(i));
    if (block_of[std::size_t(r)] < 0) {
      block_of[std::size_t(r)] = int(blocks_.size());
      blocks_.emplace_back();
    }
    blocks_[std::size_t(block_of[std::size_t(r)])].index.push_back(int(i));
  }
  std::vector<int> local(static_cast<std::size_t>(n_act), 0);
  for (auto& b : blocks_)
    for (std::size_t i = 0; i < b.index.size(); ++i) local[std::size_t(b.index[i])] = int(i);
  for (auto& b : blocks_) {
    const Eigen::Index n = Eigen::Index(b.index.size());
    b.k = Eigen::MatrixXf::Zero(n, n);
    b.x.resize(n);
    b.f.resize(n);
  }
  for (Eigen::Index j = 0; j < stiffness.outerSize(); ++j)
    for (Eigen::SparseMatrix<double>::InnerIterator it(stiffness, j); it; ++it) {
      Block& b = blocks_[std::size_t(block_of[std::size_t(find(int(j)))])];
      b.k(local[std::size_t(it.row())], local[std::size_t(j)]) = static_cast<float>(it.value());
    }
  // K m2c per block (BLAS), stored in float: forces per unit modal coefficient (mode cutting).
  km_.resize(n_act, n_modes);
  for (const auto& b : blocks_) {
    const Eigen::Index n = Eigen::Index(b.index.size());
    Eigen::MatrixXf rows(n, n_modes);
    for (Eigen::Index i = 0; i < n; ++i) rows.row(i) = m2c.row(b.index[std::size_t(i)]);
    const Eigen::MatrixXf kr = linalg::multiply(b.k, rows);
    for (Eigen::Index i = 0; i < n; ++i) km_.row(b.index[std::size_t(i)]) = kr.row(i);
  }
  n50_ = static_cast<int>(std::min<Eigen::Index>(options_.modes_in_gap_analysis, n_modes));
  c_.resize(n_modes);
  a_prev_.resize(n_modes);
  x50_.resize(n_act);
  x50_prev_.resize(n_act);
  x_.resize(n_act);
  f_.resize(n_act);
  x_prev_.resize(n_act);
  f_prev_.resize(n_act);
  c_save_.resize(n_modes);
  x_save_.resize(n_act);
  f_save_.resize(n_act);
  reset();
}

void Ccs::reset() noexcept {
  a_prev_.setZero();
  x50_prev_.setZero();
  x_prev_.setZero();
  f_prev_.setZero();
  counters_ = {};
}

CcsFrame Ccs::apply(const Eigen::Ref<const Eigen::VectorXf>& request, Eigen::Ref<Eigen::VectorXf> applied) noexcept {
  CcsFrame frame;
  const float gap = static_cast<float>(options_.max_gap_m);
  const float step = static_cast<float>(options_.max_speed_m_per_s * period_s_);  // max |dx| per frame
  const float force = static_cast<float>(options_.max_force_n);
  const Eigen::Index n_modes = c_.size();
  c_ = request;
  ++counters_.frames;

  if (options_.enabled) {
    // (1) Gap and speed of the shape of the first N50 modes; scale the whole request if needed.
    linalg::gemv(m2c_.leftCols(n50_), c_.head(n50_), x50_);
    if (max_abs(x50_) > gap || max_abs_diff(x50_, x50_prev_) > step) {
      frame.scale = feasible_scale(x50_, x50_prev_, gap * (1 - kScaleMargin), step * (1 - kScaleMargin));
      c_ *= frame.scale;
      ++counters_.scaled_frames;
    }
  }
  // (2) Shape x = m2c c and forces f = K x; cut the highest modes still in the command until
  // max |f| <= limit (x and f updated incrementally).
  linalg::gemv(m2c_, c_, x_);
  stiffness_times(x_, f_);
  frame.requested_force_n = max_abs(f_);
  if (options_.enabled && options_.cut_modes) {
    Eigen::Index n_active = n_modes;
    const Eigen::Index n_min = std::min<Eigen::Index>(
        static_cast<Eigen::Index>(std::ceil(options_.min_modes_kept_fraction * static_cast<double>(n_modes))), n_modes);
    if (n_min > 0 && max_abs(f_) > force) {  // kept to fall back on scaling the whole request
      c_save_ = c_;
      x_save_ = x_;
      f_save_ = f_;
    }
    while (n_active > n_min && max_abs(f_) > force) {
      const Eigen::Index cut = std::min<Eigen::Index>(options_.modes_cut_per_iteration, n_active - n_min);
      const Eigen::Index first = n_active - cut;
      f_.noalias() -= km_.middleCols(first, cut) * c_.segment(first, cut);
      x_.noalias() -= m2c_.middleCols(first, cut) * c_.segment(first, cut);
      c_.segment(first, cut).setZero();
      n_active = first;
    }
    if (n_min > 0 && max_abs(f_) > force) {
      // Cutting down to the kept modes does not meet the limit: the force comes from the lowest
      // modes. Instead of removing the correction, apply the WHOLE request scaled to the limit
      // (forces are linear in the command).
      const float fmax = max_abs(f_save_);
      frame.force_scale = force * (1 - kScaleMargin) / fmax;
      c_ = frame.force_scale * c_save_;
      x_ = frame.force_scale * x_save_;
      f_ = frame.force_scale * f_save_;
      n_active = n_modes;
      ++counters_.force_scaled_frames;
    }
    frame.modes_cut = static_cast<int>(n_modes - n_active);
    if (n_active == 0) {  // nothing left: exactly no shape and no force (no rounding residue)
      f_.setZero();
      x_.setZero();
    }
  }
  // (3) Gap and speed of the full requested shape; drop the frame when either is violated.
  if (options_.enabled && (max_abs(x_) > gap || max_abs_diff(x_, x_prev_) > step)) {
    frame.dropped = true;
    ++counters_.dropped_frames;
  } else {
    const float speed = max_abs_diff(x_, x_prev_);
    counters_.max_speed_m_per_s = std::max<double>(counters_.max_speed_m_per_s, speed / period_s_);
    a_prev_ = c_;
    x_prev_ = x_;
    f_prev_ = f_;
    linalg::gemv(m2c_.leftCols(n50_), a_prev_.head(n50_), x50_prev_);
  }
  // (4) Echo.
  applied = a_prev_;
  frame.applied_force_n = max_abs(f_prev_);
  if (frame.modes_cut > 0) ++counters_.cut_frames;
  counters_.max_modes_cut = std::max(counters_.max_modes_cut, frame.modes_cut);
  counters_.max_force_n = std::max<double>(counters_.max_force_n, frame.applied_force_n);
  counters_.max_requested_force_n = std::max<double>(counters_.max_requested_force_n, frame.requested_force_n);
  counters_.max_gap_m = std::max<double>(counters_.max_gap_m, max_abs(x_prev_));
  return frame;
}

void Ccs::stiffness_times(const Eigen::VectorXf& x, Eigen::VectorXf& f) noexcept {
  for (auto& b : blocks_) {
    const Eigen::Index n = b.x.size();
    for (Eigen::Index i = 0; i < n; ++i) b.x[i] = x[b.index[std::size_t(i)]];
    linalg::gemv(b.k, b.x, b.f);
    for (Eigen::Index i = 0; i < n; ++i) f[b.index[std::size_t(i)]] = b.f[i];
  }
}

}  // namespace srtc::control
