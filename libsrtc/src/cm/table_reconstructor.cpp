// Reconstructors from an angle table (srtc/cm/table_reconstructor.hpp).
#include "srtc/cm/table_reconstructor.hpp"

#include <algorithm>
#include <cmath>
#include <utility>

#include "srtc/core/error.hpp"
#include "srtc/core/timer.hpp"

namespace srtc::cm {
namespace {
constexpr std::size_t kCachedEntries = 2;
}

TableReconstructor::TableReconstructor(std::shared_ptr<const AngleTable> table, EntryLoader loader)
    : table_(std::move(table)), loader_(std::move(loader)) {
  if (!table_ || table_->angles_deg.empty()) throw InvalidArgument("angle table: no entries");
  if (!loader_) throw InvalidArgument("angle table: no entry loader");
  if (!std::is_sorted(table_->angles_deg.begin(), table_->angles_deg.end()))
    throw InvalidArgument("angle table: the entry angles must increase");
  if (table_->prior_inverse.rows() != table_->prior_inverse.cols())
    throw InvalidArgument("angle table: the prior inverse must be square");
}

const calibration::TableEntry& TableReconstructor::load(int index) {
  auto it = cache_.find(index);
  if (it != cache_.end()) return it->second;
  Timer t;
  calibration::TableEntry e = loader_(index);
  if (e.v2s.cols() != table_->prior_inverse.rows())
    throw DimensionMismatch(expected_got("angle table entry " + std::to_string(index) + " v2s columns",
                                         std::to_string(table_->prior_inverse.rows()) + " (the prior's VDM set)",
                                         std::to_string(e.v2s.cols())));
  if (e.noise_variance.size() != e.v2s.rows() || e.reference.size() != e.v2s.rows())
    throw DimensionMismatch(expected_got("angle table entry " + std::to_string(index) + " noise/reference",
                                         std::to_string(e.v2s.rows()) + " signals",
                                         std::to_string(e.noise_variance.size()) + " / " + std::to_string(e.reference.size())));
  load_time_s_ += t.elapsed_s();
  while (cache_.size() >= kCachedEntries) {
    cache_.erase(order_.front());
    order_.erase(order_.begin());
  }
  order_.push_back(index);
  return cache_.emplace(index, std::move(e)).first->second;
}

TableEntryAt TableReconstructor::entry_at(double theta_deg, bool nearest_only) {
  const AngleTable& tb = *table_;
  const calibration::DomainAngle d = calibration::to_domain(theta_deg, tb.symmetry);
  calibration::Bracket b = calibration::bracket(tb.angles_deg, d.angle_deg);
  if (nearest_only) {
    const int k = calibration::nearest(tb.angles_deg, d.angle_deg);
    b = {k, k, 0.0};
  }
  TableEntryAt out;
  out.use = {theta_deg, d.angle_deg, d.mirrored, b.lo, b.hi, tb.angles_deg[b.lo], tb.angles_deg[b.hi], b.weight,
             nearest_only};
  calibration::TableEntry& e = out.entry;
  if (b.lo == b.hi || b.weight == 0.0) {
    e = load(b.lo);
  } else if (b.weight == 1.0) {
    e = load(b.hi);
  } else {
    const calibration::TableEntry& a = load(b.lo);
    const calibration::TableEntry& c = load(b.hi);
    e = calibration::interpolate(a, c, b.weight);
  }
  if (d.mirrored) e = calibration::mirrored(e, tb.mirror);
  e.angle_deg = theta_deg;
  return out;
}

TableSolve TableReconstructor::solve(const calibration::TableEntry& e) const {
  const AngleTable& tb = *table_;
  reconstruction::Reconstructor rec =
      tb.single_precision_solve
          ? reconstruction::compute_mmse_with_prior(e.v2s, e.noise_variance, tb.prior_inverse, tb.alpha, tb.min_rcond)
          : reconstruction::compute_mmse_with_prior(Eigen::MatrixXd(e.v2s.cast<double>()), e.noise_variance,
                                                    tb.prior_inverse, tb.alpha, tb.min_rcond);
  TableSolve out;
  out.s2v = tb.single_precision_solve ? std::move(rec.s2v_f) : Eigen::MatrixXf(rec.s2v.cast<float>());
  out.report = std::move(rec.report);
  return out;
}

calibration::TableEntry TableReconstructor::timed_entry(double theta_deg, bool nearest_only, TableUse& use,
                                                       double& time_load_s, double& time_interpolation_s) {
  Timer t;
  const double load0 = load_time_s_;
  TableEntryAt at = entry_at(theta_deg, nearest_only);
  use = at.use;
  time_load_s = load_time_s_ - load0;
  time_interpolation_s = t.elapsed_s() - time_load_s;
  return std::move(at.entry);
}

TableFactorization TableReconstructor::factor_at(double theta_deg, bool nearest_only) {
  TableFactorization out;
  calibration::TableEntry e = timed_entry(theta_deg, nearest_only, out.use, out.time_load_s, out.time_interpolation_s);
  const AngleTable& tb = *table_;
  auto f = std::make_shared<reconstruction::FactoredMmse>(
      reconstruction::factor_mmse_with_prior(e.v2s, e.noise_variance, tb.prior_inverse, tb.alpha, tb.min_rcond));
  f->min_rcond_single = tb.single_precision_solve ? reconstruction::kMinRcondSingleSolve : INFINITY;
  out.mmse = std::move(f);
  out.reference = std::move(e.reference);
  out.noise_variance = std::move(e.noise_variance);
  return out;
}

TableReconstruction TableReconstructor::at(double theta_deg, bool nearest_only) {
  TableReconstruction out;
  calibration::TableEntry e = timed_entry(theta_deg, nearest_only, out.use, out.time_load_s, out.time_interpolation_s);
  TableSolve solved = solve(e);
  out.s2v = std::move(solved.s2v);
  out.report = std::move(solved.report);
  out.reference = std::move(e.reference);
  out.noise_variance = std::move(e.noise_variance);
  return out;
}

}  // namespace srtc::cm
