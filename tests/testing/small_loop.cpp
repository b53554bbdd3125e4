#include "testing/small_loop.hpp"

#include <vector>

#include "srtc/core/error.hpp"

#include "srtc/atmos/von_karman.hpp"
#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/fitting/fitting.hpp"
#include "srtc/reconstruction/mmse_reconstructor.hpp"

namespace srtc::testing {
namespace {
/// Layers of the small loop's atmosphere (compressed median profile): enough for a realistic
/// temporal spectrum, cheap to extend.
constexpr int kSmallLoopLayers = 3;
}  // namespace

std::unique_ptr<SmallLoop> make_small_loop(const SmallLoopOptions& o) {
  auto s = std::make_unique<SmallLoop>();
  s->options = o;
  s->system = make_sample_system(o.n_subapertures);
  const SampleSystem& sys = *s->system;
  const geometry::SquareGrid grid = sys.wfs.pupil_grid();

  s->wfs.grid = sys.options.wfs;
  s->wfs.modulation_radius_lambda_over_d = o.modulation_lambda_over_d;
  s->wfs.noise.enabled = false;
  s->wfs.n_threads = 1;
  wfs::PyramidWfs pwfs(sys.pupil_map, s->wfs);
  s->valid = pwfs.valid_subapertures();

  // IM of the valid VDM actuators (calibration module), then the MMSE reconstructor.
  calibration::ImOptions im_options;
  im_options.n_threads = 1;
  const calibration::ImResult im = calibration::compute_interaction_matrix(pwfs, sys.vdm, im_options);
  Eigen::MatrixX2d positions(im.kept.size(), 2);
  std::vector<Eigen::Triplet<double>> t;
  const Eigen::SparseMatrix<double>& v2p_all = sys.vdm.v2p();
  for (std::size_t j = 0; j < im.kept.size(); ++j) {
    positions.row(j) = sys.vdm.position_m(im.kept[j]).transpose();
    for (Eigen::SparseMatrix<double>::InnerIterator it(v2p_all, im.kept[j]); it; ++it)
      t.emplace_back(it.row(), static_cast<int>(j), it.value());
  }
  Eigen::SparseMatrix<double> v2p(v2p_all.rows(), static_cast<Eigen::Index>(im.kept.size()));
  v2p.setFromTriplets(t.begin(), t.end());
  const double r0 = atmos::r0_at_zenith(o.r0_m, o.zenith_deg);
  reconstruction::MmseOptions mmse;
  mmse.alpha = o.alpha;
  const reconstruction::Reconstructor rec =
      reconstruction::compute_mmse(im.v2s, pwfs.noise_variance(), positions, sys.wfs.subaperture_m(), mmse, r0, o.L0_m);
  if (rec.s2v.size() == 0) throw NumericalError("small loop: MMSE reconstructor failed: " + rec.report.message);

  // Force-aware KL modes of the coarse M4, the fit and the CM.
  s->c2p = sys.m4.c2p(grid, 0.0, {});
  basis::KlInputs kl{s->c2p, grid, sys.pupil_map, sys.pupil.petal_labels(grid), sys.m4.stiffness_n_per_m()};
  basis::KlOptions kl_options;
  kl_options.n_modes = o.n_modes;
  s->basis = basis::compute_kl_basis(kl, r0, o.L0_m, kl_options);
  const Eigen::VectorXd w = Eigen::Map<const Eigen::VectorXd>(sys.pupil_map.data(), sys.pupil_map.size());
  const fitting::FittingCache cache =
      fitting::build_fitting_cache(s->c2p, w, s->basis.m2c, s->basis.variance_m2, fitting::FittingOptions{});
  const fitting::Projector p = fitting::make_projector(s->c2p, w, v2p);
  const Eigen::MatrixXd s2m = fitting::v2m(cache, p) * rec.s2v;
  s->s2m = s2m.cast<float>();
  s->m2c = s->basis.m2c.cast<float>();
  return s;
}

sim::LoopInputs SmallLoop::loop_inputs() const {
  sim::LoopInputs in;
  in.pupil = system->options.pupil;
  in.wfs = wfs;
  in.m4 = system->options.m4;
  in.atmosphere.r0_m = options.r0_m;
  in.atmosphere.L0_m = options.L0_m;
  in.atmosphere.zenith_deg = options.zenith_deg;
  in.atmosphere.n_layers = kSmallLoopLayers;
  in.s2m = s2m;
  in.m2c = m2c;
  in.valid_subapertures = valid;
  // The coarse M4 carries the thin-plate stiffness of the real shell with 30 x fewer actuators, so
  // its forces per actuator are far above the real ones (2 N for 100 nm of low-order modes): the
  // CCS measures forces but does not cut modes here (the CCS has its own tests).
  in.ccs.cut_modes = false;
  return in;
}

geometry::Map SmallLoop::mode_opd(const Eigen::VectorXd& a) const {
  const int n = system->wfs.pupil_grid().n;
  const Eigen::VectorXd p = c2p * (basis.m2c * a);
  return Eigen::Map<const geometry::Map>(p.data(), n, n);
}

}  // namespace srtc::testing
