#pragma once
// On-the-fly CM updates for a new pupil rotation and/or M4 mis-registration (DESIGN.md
// section 3.7, libsrtc/doc/fitting.md). Everything that does not depend on the angle lives in a
// Calibration (IM-derived reconstructor s2v, modal basis m2c, variances Lambda, VDM influence
// functions v2p, the fitting cache Q = G^-1 m2c^T); an update only rebuilds the sparse projector
// P(theta) = c2p(theta, misreg)^T W(theta) v2p and computes
//   X = P(theta) s2v      (sparse x dense, 2 nnz(P) n_signals flop)
//   s2m = Q X             (ONE sgemm, n_modes x n_act x n_signals)
// and, for a zonal CM, s2c = m2c s2m (a second sgemm).
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/cm/command_matrix.hpp"
#include "srtc/cm/petal_correction.hpp"
#include "srtc/fitting/fitting.hpp"
#include "srtc/geometry/grid.hpp"
#include "srtc/geometry/misregistration.hpp"
#include "srtc/reconstruction/mmse_reconstructor.hpp"

namespace srtc::dm {
class M4;
}
namespace srtc::geometry {
class ElPupil;
}

namespace srtc::cm {

/// The angle-independent calibration (stored in a calibration directory by io/calibration_files).
struct Calibration {
  Eigen::MatrixXd s2v;                   ///< n_vdm x n_signals reconstructor (kept VDM actuators).
  Eigen::MatrixXd m2c;                   ///< n_act x n_modes modal basis [m surface per mode unit].
  Eigen::VectorXd lambda;                ///< n_modes modal variances.
  Eigen::SparseMatrix<double> v2p;       ///< N_pix x n_vdm VDM influence functions (kept actuators).
  geometry::SquareGrid pupil_grid;       ///< Grid of v2p and of c2p.
  fitting::FittingCache fitting;         ///< Q = G^-1 m2c^T and the penalty.
  double alpha = 0.0;                    ///< Reconstructor regularisation factor.
  calibration::CalibrationPupil calibration_pupil = calibration::CalibrationPupil::kEnvelope;  ///< Pupil of the IM (text only in files).
  double calibration_rotation_deg = 0.0; ///< Pupil angle of an "actual" calibration.
  std::string config_hash;               ///< Configuration the calibration was computed from.

  Eigen::Index n_vdm() const { return s2v.rows(); }
  Eigen::Index n_signals() const { return s2v.cols(); }
  Eigen::Index n_act() const { return m2c.rows(); }
  Eigen::Index n_modes() const { return m2c.cols(); }
  /// Throws DimensionMismatch naming the first inconsistent pair of sizes.
  void check() const;
};

/// What depends on the angle: M4 influence functions on the pupil grid and the pupil weight.
struct AngleModel {
  /// N_pix x n_act OPD per metre of command for the pupil rotated by rotation_deg, M4 mis-registered.
  std::function<Eigen::SparseMatrix<double>(double rotation_deg, const geometry::Misregistration&)> c2p;
  /// Pupil transmission (flattened, N_pix) of the actual telescope pupil rotated by rotation_deg.
  std::function<Eigen::VectorXd(double rotation_deg)> pupil;
};

/// The angle model of the real system: dm::M4::c2p and ElPupil::rotated(theta).sample(grid). The
/// model shares m4 and pupil (it keeps them alive: no reference can dangle).
AngleModel make_angle_model(std::shared_ptr<const dm::M4> m4, std::shared_ptr<const geometry::ElPupil> pupil,
                            const geometry::SquareGrid& grid);
/// The same with copies of m4 and pupil (for small systems; share them at full scale).
AngleModel make_angle_model(const dm::M4& m4, const geometry::ElPupil& pupil, const geometry::SquareGrid& grid);

/// Timing of one update [s] (a default one: nothing timed yet).
struct UpdateTiming {
  double projector_s = 0.0;  ///< c2p(theta), W(theta), P(theta) = c2p^T W v2p.
  double sparse_s = 0.0;     ///< X = P s2v (or F = Q P with a factored reconstructor).
  double solve_s = 0.0;      ///< Z = F A^-1 (factored reconstructor only).
  double gemm_s = 0.0;       ///< s2m = Q X (and s2c = m2c s2m).
  double refit_s = 0.0;      ///< G recomputed (exact mis-registration mode only).
  double petal_s = 0.0;      ///< Petal correction (PWFS of the actual pupil, s2p, rank update).
  double total_s = 0.0;
  Eigen::Index projector_nnz = 0;
};

/// What update() returns: the CM and the timing of the update that made it.
struct CmUpdate {
  CommandMatrix cm;
  UpdateTiming timing;
};

class CmUpdater {
 public:
  /// Shares calibration (kept alive by the updater) and keeps a float32 copy of s2v^T.
  CmUpdater(std::shared_ptr<const Calibration> calibration, AngleModel model, const fitting::FittingOptions& options);
  /// The same with a copy of calibration (for small systems; share it at full scale).
  CmUpdater(const Calibration& calibration, AngleModel model, const fitting::FittingOptions& options);

  /// The CM for the pupil at rotation_deg with M4 mis-registered by misreg, and the timing of
  /// this update. Fast mode reuses the cached Q; exact mode (options.misregistration_mode)
  /// recomputes G when misreg is not the identity. Not real-time (allocates the result).
  CmUpdate update(double rotation_deg, const geometry::Misregistration& misreg, CmKind kind = CmKind::kModal);
  /// The same into out, returning the timing: out.data is overwritten in place when it already has
  /// the CM's size (rows x n_signals: the buffer of a previous update of the same kind), resized
  /// otherwise; the other fields are replaced. What the Python module's zero-copy arrays view. Not
  /// real-time.
  UpdateTiming update(double rotation_deg, const geometry::Misregistration& misreg, CmKind kind, CommandMatrix& out);

  /// Enables the per-angle petal correction (petal_correction.hpp) for an envelope calibration:
  /// every update then adds s2m += (p2m - s2m P) s2p. v2s: the calibration's IM (n_signals x
  /// n_vdm). Throws DimensionMismatch.
  void set_petal_correction(std::shared_ptr<const PetalModel> model, const Eigen::MatrixXd& v2s, PetalPrior prior);
  bool petal_correction() const { return petal_model_ != nullptr; }
  /// Replaces the reconstructor used by the next updates (an angle table's s2v at the CM's
  /// angle, table_reconstructor.hpp): n_vdm x n_signals as the calibration's. Throws
  /// DimensionMismatch or InvalidArgument (a non-finite entry).
  void set_reconstructor(const Eigen::MatrixXd& s2v);
  void set_reconstructor(const Eigen::MatrixXf& s2v);
  /// Uses a factored reconstructor R = A^-1 B (an angle table's MMSE at the CM's angle) for the
  /// next updates, without ever forming R:
  ///   F = Q P(theta)   (k x n_vdm, fitting::left_apply_projector)
  ///   Z = F A^-1       (two triangular solves with the n_modes rows of F as right-hand sides)
  ///   s2m = Z B        (ONE sgemm, n_modes x n_vdm x n_signals)
  /// which replaces the n_signals right-hand sides of R's own solve by n_modes (4,656 instead of
  /// 11,992 at full scale). Not with the petal correction (envelope calibrations only). Throws
  /// DimensionMismatch or InvalidArgument (a failed factorisation).
  void set_reconstructor(std::shared_ptr<const reconstruction::FactoredMmse> factored);

  const Calibration& calibration() const { return *calibration_; }

 private:
  std::shared_ptr<const Calibration> calibration_;  ///< Shared with the caller: never dangles.
  AngleModel model_;
  fitting::FittingOptions options_;
  Eigen::MatrixXf s2v_t_;  ///< n_signals x n_vdm.
  Eigen::MatrixXf m2c_f_;  ///< n_act x n_modes (zonal CMs).
  Eigen::MatrixXf x_t_;    ///< Workspace n_signals x n_act.
  std::shared_ptr<const reconstruction::FactoredMmse> factored_;  ///< When set, used instead of s2v_t_.
  std::shared_ptr<const PetalModel> petal_model_;
  Eigen::MatrixXf v2s_f_;  ///< n_signals x n_vdm (petal correction only).
  PetalPrior petal_prior_;
};

/// Brute-force reference from the definition: s2m = v2m_direct(c2p, w, m2c, Lambda, v2p) s2v
/// (dense, double). For tests on small systems.
Eigen::MatrixXd s2m_direct(const Calibration& calibration, const AngleModel& model, double rotation_deg,
                           const geometry::Misregistration& misreg, double alpha_f);

}  // namespace srtc::cm
