// On-the-fly CM updates (srtc/cm/cm_updater.hpp).
#include "srtc/cm/cm_updater.hpp"

#include "srtc/core/error.hpp"
#include "srtc/core/shape.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/core/version.hpp"
#include "srtc/linalg/blas.hpp"

namespace srtc::cm {
void Calibration::check() const {
  const Eigen::Index n_pix = pupil_grid.size();
  check_shape("calibration v2p", v2p.rows(), v2p.cols(), n_pix, n_vdm(), " (N_pix x n_vdm of s2v)");
  check_size("calibration lambda", lambda.size(), n_modes(), " modal variances");
  check_shape("calibration fitting cache Q", fitting.q.rows(), fitting.q.cols(), n_modes(), n_act(), " (n_modes x n_act)",
              "the fitting cache was computed for another basis: rerun srtc calibrate");
}

CmUpdater::CmUpdater(const Calibration& calibration, AngleModel model, const fitting::FittingOptions& options)
    : CmUpdater(std::make_shared<const Calibration>(calibration), std::move(model), options) {}

CmUpdater::CmUpdater(std::shared_ptr<const Calibration> calibration, AngleModel model,
                     const fitting::FittingOptions& options)
    : calibration_(calibration ? std::move(calibration) : throw InvalidArgument("CmUpdater: no calibration")),
      model_(std::move(model)),
      options_(options) {
  calibration_->check();
  if (!model_.c2p || !model_.pupil)
    throw InvalidArgument("CmUpdater: the angle model needs both c2p and pupil functions");
  s2v_t_ = calibration_->s2v.transpose().cast<float>();
  x_t_.resize(calibration_->n_signals(), calibration_->n_act());
  linalg::prefer_huge_pages(x_t_.data(), sizeof(float) * static_cast<std::size_t>(x_t_.size()));
}

void CmUpdater::set_petal_correction(std::shared_ptr<const PetalModel> model, const Eigen::MatrixXd& v2s,
                                     PetalPrior prior) {
  if (!model) throw InvalidArgument("CmUpdater::set_petal_correction: no petal model");
  if (factored_) throw InvalidArgument("CmUpdater: the petal correction cannot be combined with a factored reconstructor");
  check_shape("petal correction v2s", v2s.rows(), v2s.cols(), calibration_->n_signals(), calibration_->n_vdm(), " (as s2v^T)",
              "use the IM of this calibration");
  check_size("petal correction noise variance", prior.noise_variance.size(), calibration_->n_signals());
  petal_model_ = std::move(model);
  v2s_f_ = v2s.cast<float>();
  petal_prior_ = std::move(prior);
}

void CmUpdater::set_reconstructor(std::shared_ptr<const reconstruction::FactoredMmse> f) {
  if (!f) throw InvalidArgument("CmUpdater::set_reconstructor: no factored reconstructor");
  if (!f->report.ok()) throw InvalidArgument("CmUpdater::set_reconstructor: the MMSE factorisation failed: " + f->report.message);
  if (f->b.rows() != calibration_->n_vdm() || f->b.cols() != calibration_->n_signals() || f->cholesky.rows() != calibration_->n_vdm())
    throw DimensionMismatch(expected_got("factored reconstructor B", shape_text(calibration_->n_vdm(), calibration_->n_signals()) + " (n_vdm x n_signals)",
                                         shape_text(f->b.rows(), f->b.cols())));
  if (petal_model_) throw InvalidArgument("CmUpdater: a factored reconstructor cannot be combined with the petal correction");
  factored_ = std::move(f);
  s2v_t_.resize(0, 0);
  x_t_.resize(0, 0);
}

void CmUpdater::set_reconstructor(const Eigen::MatrixXd& s2v) { set_reconstructor(Eigen::MatrixXf(s2v.cast<float>())); }

void CmUpdater::set_reconstructor(const Eigen::MatrixXf& s2v) {
  check_shape("reconstructor s2v", s2v.rows(), s2v.cols(), calibration_->n_vdm(), calibration_->n_signals(), " (n_vdm x n_signals)");
  if (!s2v.allFinite()) throw InvalidArgument("reconstructor s2v: expected finite entries, got a NaN or Inf");
  s2v_t_ = s2v.transpose();
  factored_.reset();
}

CmUpdate CmUpdater::update(double rotation_deg, const geometry::Misregistration& misreg, CmKind kind) {
  CmUpdate u;
  u.timing = update(rotation_deg, misreg, kind, u.cm);
  return u;
}

UpdateTiming CmUpdater::update(double rotation_deg, const geometry::Misregistration& misreg, CmKind kind,
                               CommandMatrix& cm) {
  Timer total;
  UpdateTiming timing;
  Timer t;
  const Eigen::SparseMatrix<double> c2p = model_.c2p(rotation_deg, misreg);
  const Eigen::VectorXd w = model_.pupil(rotation_deg);
  check_shape("CmUpdater c2p", c2p.rows(), c2p.cols(), calibration_->pupil_grid.size(), calibration_->n_act(), "",
              "the M4 model differs from the calibration's");
  const fitting::Projector p = fitting::make_projector(c2p, w, calibration_->v2p, options_.projector_drop_tolerance);
  timing.projector_s = t.elapsed_s();
  timing.projector_nnz = p.s.nonZeros();

  const bool exact = options_.misregistration_mode == fitting::FittingMode::kExact && !misreg.is_identity();
  fitting::FittingCache refit;
  if (exact) {
    t.reset();
    refit = fitting::build_fitting_cache_with_penalty(c2p, w, calibration_->m2c, calibration_->fitting);
    timing.refit_s = t.elapsed_s();
  }
  const Eigen::MatrixXf& q = exact ? refit.q : calibration_->fitting.q;

  // The modal CM is computed in cm.data itself (kept when it has the size already: the buffer
  // of the previous update is overwritten in place); a zonal CM needs s2m beside it.
  Eigen::MatrixXf s2m_zonal;
  Eigen::MatrixXf& s2m = kind == CmKind::kModal ? cm.data : s2m_zonal;
  if (s2m.rows() != calibration_->n_modes() || s2m.cols() != calibration_->n_signals()) {
    s2m.resize(calibration_->n_modes(), calibration_->n_signals());
    linalg::prefer_huge_pages(s2m.data(), sizeof(float) * static_cast<std::size_t>(s2m.size()));
  }
  if (factored_) {
    t.reset();
    Eigen::MatrixXf z = fitting::left_apply_projector(p, q);  // F = Q P
    timing.sparse_s = t.elapsed_s();
    t.reset();
    factored_->solve_right_in_place(z);  // Z = F A^-1
    timing.solve_s = t.elapsed_s();
    t.reset();
    linalg::gemm(1.0f, z, false, factored_->b, false, 0.0f, s2m);  // s2m = Z B
    timing.gemm_s = t.elapsed_s();
  } else {
    if (x_t_.rows() != calibration_->n_signals() || x_t_.cols() != calibration_->n_act()) {
      x_t_.resize(calibration_->n_signals(), calibration_->n_act());
      linalg::prefer_huge_pages(x_t_.data(), sizeof(float) * static_cast<std::size_t>(x_t_.size()));
    }
    t.reset();
    fitting::apply_projector_transposed(p, s2v_t_, x_t_);  // X^T = (P s2v)^T
    timing.sparse_s = t.elapsed_s();
    t.reset();
    linalg::gemm(1.0f, q, false, x_t_, true, 0.0f, s2m);  // s2m = Q X
    timing.gemm_s = t.elapsed_s();
  }
  if (petal_model_) {
    // Petal pistons sensed on the actual pupil at this angle (petal_correction.hpp).
    t.reset();
    const PetalSensing ps = petal_model_->sense(rotation_deg);
    check_size("petal IM rows", ps.im.rows(), calibration_->n_signals(), "", "the petal model must use the calibration's valid subapertures");
    const fitting::Projector pp = fitting::make_projector(c2p, w, Eigen::SparseMatrix<double>(ps.maps.sparseView()));
    const Eigen::MatrixXd p2m = linalg::multiply(q, pp.dense().cast<float>()).cast<double>();  // Q c2p^T W maps
    const Eigen::MatrixXd s2p = petal_estimator(v2s_f_, s2v_t_, ps.im, petal_prior_);
    apply_petal_correction(p2m, ps.im, s2p, s2m);
    timing.petal_s = t.elapsed_s();
  }
  t.reset();
  if (kind == CmKind::kZonal) {
    if (m2c_f_.size() == 0) m2c_f_ = calibration_->m2c.cast<float>();
    if (cm.data.rows() != calibration_->n_act() || cm.data.cols() != calibration_->n_signals()) {
      cm.data.resize(calibration_->n_act(), calibration_->n_signals());
      linalg::prefer_huge_pages(cm.data.data(), sizeof(float) * static_cast<std::size_t>(cm.data.size()));
    }
    linalg::gemm(1.0f, m2c_f_, false, s2m, false, 0.0f, cm.data);  // s2c = m2c s2m
  }
  timing.gemm_s += t.elapsed_s();

  cm.kind = kind;
  cm.rotation_deg = rotation_deg;
  cm.misregistration = misreg;
  cm.alpha = calibration_->alpha;
  cm.alpha_f = calibration_->fitting.alpha_f;
  cm.n_modes = static_cast<int>(calibration_->n_modes());
  cm.fitting_mode = exact ? fitting::FittingMode::kExact : fitting::FittingMode::kFast;
  cm.calibration_pupil = calibration_->calibration_pupil;
  cm.config_hash = calibration_->config_hash;
  cm.srtc_version = version();
  timing.total_s = total.elapsed_s();
  return timing;
}

Eigen::MatrixXd s2m_direct(const Calibration& calibration, const AngleModel& model, double rotation_deg,
                           const geometry::Misregistration& misreg, double alpha_f) {
  const Eigen::SparseMatrix<double> c2p = model.c2p(rotation_deg, misreg);
  const Eigen::VectorXd w = model.pupil(rotation_deg);
  return fitting::v2m_direct(c2p, w, calibration.m2c, calibration.lambda, calibration.v2p, alpha_f,
                             calibration.fitting.scale_s) *
         calibration.s2v;
}

}  // namespace srtc::cm
