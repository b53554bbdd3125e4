#pragma once
// The reconstructor of an angle-table calibration at any pupil angle (libsrtc/doc/angle_table.md):
//
//   theta -> (psi, mirrored) in the fundamental domain   (calibration::to_domain)
//   G, C_n, s_ref = (1 - w) E[lo] + w E[hi]              (the two entries bracketing psi)
//   mirrored: G, C_n, s_ref = M[G, C_n, s_ref]           (calibration::mirrored)
//   s2v = (G^T C_n^-1 G + alpha C_v^-1)^-1 G^T C_n^-1    (C_v^-1 cached in the table)
//
// Then CmUpdater::set_reconstructor(s2v) and CmUpdater::update(theta, misreg) give the CM; or,
// cheaper, factor_at(theta) and CmUpdater::set_reconstructor(factored), which never forms s2v.
// Entries are loaded through a caller-supplied loader (the io module reads them from files), and
// the last two are kept, so a batch of nearby angles reads each entry once.
#include <Eigen/Core>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "srtc/calibration/angle_table.hpp"
#include "srtc/core/status.hpp"
#include "srtc/reconstruction/mmse_reconstructor.hpp"

namespace srtc::cm {

/// The angle-independent part of a table calibration.
struct AngleTable {
  std::vector<double> angles_deg;        ///< Domain angles of the entries, increasing.
  calibration::AngleSymmetry symmetry;   ///< Period, mirror.
  calibration::MirrorMap mirror;         ///< Index maps of the mirror (when symmetry.mirror).
  Eigen::MatrixXd prior_inverse;         ///< C_v^-1 on the table's VDM set (n_vdm x n_vdm).
  double alpha = 0.1;                    ///< Reconstructor regularisation factor.
  double min_rcond = 1e-12;
  std::string hash;                      ///< Identifies the table (configuration + sets).
  /// Solve the MMSE's triangular systems in float (the CM is float32; tested against the double
  /// solve): about half the cost of a new angle at full scale.
  bool single_precision_solve = true;
};

/// Which entries made a reconstructor.
struct TableUse {
  double theta_deg = 0.0;         ///< Requested pupil angle.
  double domain_angle_deg = 0.0;  ///< psi.
  bool mirrored = false;
  int lo = 0, hi = 0;             ///< Entry indices.
  double lo_deg = 0.0, hi_deg = 0.0, weight = 0.0;
  bool nearest_only = false;      ///< The nearest entry alone (weight 0 or 1), no interpolation.
};

struct TableReconstruction {
  Eigen::MatrixXf s2v;             ///< n_vdm x n_signals (float: what the CM update uses).
  Eigen::VectorXd reference;       ///< Reference signals at theta.
  Eigen::VectorXd noise_variance;  ///< C_n diagonal at theta.
  TableUse use;
  reconstruction::ReconstructorReport report;  ///< The MMSE solve (status, rcond, times).
  double time_load_s = 0.0;        ///< Reading entries.
  double time_interpolation_s = 0.0;
};

/// The MMSE of the table at an angle in factored form (reconstruction::FactoredMmse): what
/// CmUpdater::set_reconstructor takes to make the CM without forming s2v.
struct TableFactorization {
  std::shared_ptr<const reconstruction::FactoredMmse> mmse;
  Eigen::VectorXd reference;       ///< Reference signals at theta.
  Eigen::VectorXd noise_variance;  ///< C_n diagonal at theta.
  TableUse use;
  double time_load_s = 0.0;        ///< Reading entries.
  double time_interpolation_s = 0.0;
};

/// The MMSE reconstructor of one entry (TableReconstructor::solve).
struct TableSolve {
  Eigen::MatrixXf s2v;                          ///< n_vdm x n_signals (empty when the solve failed).
  reconstruction::ReconstructorReport report;  ///< Status, rcond, times of the MMSE solve.
};

/// The interpolated (and mirrored) entry at an angle and how the table gave it.
struct TableEntryAt {
  calibration::TableEntry entry;
  TableUse use;
};

/// Loads entry `index` of the table (v2s, noise variance, reference at angles_deg[index]).
using EntryLoader = std::function<calibration::TableEntry(int index)>;

class TableReconstructor {
 public:
  /// Throws InvalidArgument for an empty table, a missing loader or a prior of the wrong size
  /// (checked against the first entry on first use).
  TableReconstructor(std::shared_ptr<const AngleTable> table, EntryLoader loader);
  /// The reconstructor at pupil angle theta_deg (nearest_only: the nearest entry, no
  /// interpolation: the fallback). report.status says whether the MMSE solve succeeded.
  TableReconstruction at(double theta_deg, bool nearest_only = false);
  /// The same MMSE, factored and not solved (mmse->report.status says whether it succeeded).
  TableFactorization factor_at(double theta_deg, bool nearest_only = false);
  /// The interpolated (and mirrored) entry at theta_deg, without the MMSE solve.
  TableEntryAt entry_at(double theta_deg, bool nearest_only = false);
  /// The MMSE reconstructor (float32, n_vdm x n_signals) of an entry with the table's prior,
  /// alpha and precision, and its report: what at() solves (srtc table-check compares entries with it).
  TableSolve solve(const calibration::TableEntry& entry) const;
  const AngleTable& table() const { return *table_; }

 private:
  const calibration::TableEntry& load(int index);  ///< Cached; adds its reading time to load_time_s_.
  calibration::TableEntry timed_entry(double theta_deg, bool nearest_only, TableUse& use, double& time_load_s,
                                      double& time_interpolation_s);
  std::shared_ptr<const AngleTable> table_;
  EntryLoader loader_;
  std::map<int, calibration::TableEntry> cache_;  ///< At most the last two entries.
  std::vector<int> order_;
  double load_time_s_ = 0.0;
};

}  // namespace srtc::cm
