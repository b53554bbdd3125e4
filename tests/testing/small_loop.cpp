#include "testing/small_loop.hpp"

#include <utility>

#include "srtc/cm/cm_updater.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/pipeline/calibrate.hpp"
#include "srtc/pipeline/loop_inputs.hpp"

namespace srtc::testing {
namespace {
/// Layers of the small loop's atmosphere (compressed median profile): enough for a realistic
/// temporal spectrum, cheap to extend.
constexpr int kSmallLoopLayers = 3;
}  // namespace

io::Config small_loop_config(const SmallLoopOptions& o) {
  const SampleOptions sample = sample_options(o.n_subapertures);
  io::Config c;
  c.name = "small-loop";
  c.pupil = sample.pupil;
  c.vdm = sample.vdm;
  c.m4 = sample.m4;
  c.wfs.grid = sample.wfs;
  c.wfs.modulation_radius_lambda_over_d = o.modulation_lambda_over_d;
  c.wfs.noise.enabled = false;
  c.wfs.n_threads = 1;
  // The actual pupil at rotation 0: the loop runs at the calibration's angle.
  c.calibration.pupil = calibration::CalibrationPupil::kActual;
  c.calibration.rotation_deg = 0.0;
  c.calibration.n_threads = 1;
  c.reconstruction.alpha = o.alpha;
  c.basis.n_modes = o.n_modes;
  c.atmosphere.r0_m = o.r0_m;
  c.atmosphere.L0_m = o.L0_m;
  c.atmosphere.zenith_deg = o.zenith_deg;
  c.atmosphere.n_layers = kSmallLoopLayers;
  // The coarse M4 carries the thin-plate stiffness of the real shell with 30 x fewer actuators, so
  // its forces per actuator are far above the real ones (2 N for 100 nm of low-order modes): the
  // CCS measures forces but does not cut modes here (the CCS has its own tests).
  c.ccs.cut_modes = false;
  return c;
}

std::unique_ptr<SmallLoop> make_small_loop(const SmallLoopOptions& o) {
  auto s = std::make_unique<SmallLoop>();
  s->options = o;
  s->config = small_loop_config(o);
  s->system = make_sample_system(o.n_subapertures);
  const SampleSystem& sys = *s->system;
  const geometry::SquareGrid grid = sys.wfs.pupil_grid();
  s->wfs = s->config.wfs;

  // The shipped chain: IM, MMSE reconstructor, force-aware KL basis (floored variances), the
  // fitting cache (6-fold symmetrised when the pupil is), then the CM at the calibration's angle.
  s->calibration = pipeline::calibrate(s->config);
  if (!s->calibration.report.ok())
    throw NumericalError("small loop: calibration failed at stage " + s->calibration.report.stages.back().name);
  s->basis = s->calibration.basis;
  s->valid = s->calibration.extras.valid_subapertures->array() > 0.5;
  geometry::PupilOptions pupil0 = s->config.pupil;
  pupil0.rotation_deg = 0.0;
  const geometry::ElPupil pupil(pupil0);
  cm::CmUpdater updater(s->calibration.calibration, cm::make_angle_model(sys.m4, pupil, grid), s->config.fitting);
  s->s2m = updater.update(0.0, {}).cm.data;
  s->m2c = s->basis.m2c.cast<float>();
  s->c2p = sys.m4.c2p(grid, 0.0, {});
  return s;
}

sim::LoopInputs SmallLoop::loop_inputs() const {
  pipeline::LoopCm cm;
  cm.s2m = s2m;
  cm.m2c = m2c;
  cm.valid_subapertures = valid;
  return pipeline::make_loop_inputs(config, cm).inputs;
}

geometry::Map SmallLoop::mode_opd(const Eigen::VectorXd& a) const {
  const int n = system->wfs.pupil_grid().n;
  const Eigen::VectorXd p = c2p * (basis.m2c * a);
  return Eigen::Map<const geometry::Map>(p.data(), n, n);
}

const SmallLoop& shared_small_loop() {
  static const std::unique_ptr<SmallLoop> loop = make_small_loop();
  return *loop;
}

std::string validation_problems(const sim::SimOptions& o) {
  Problems p;
  o.validate(p, "validation");
  return p.to_string();
}

}  // namespace srtc::testing
