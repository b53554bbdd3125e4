#include "srtc/sim/true_system.hpp"

#include <cmath>
#include <random>
#include <string>

#include "srtc/core/error.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/dm/m4.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/sim/closed_loop.hpp"
#include "srtc/sim/scenarios.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace srtc::sim {
namespace {

constexpr int kFaces = 4;

}  // namespace

bool TrueSystemErrors::wfs_differs() const {
  if (modulation_error_lambda_over_d != 0.0) return true;
  for (double v : face_shifts_px)
    if (v != 0.0) return true;
  return false;
}

wfs::PyramidOptions true_wfs_options(const wfs::PyramidOptions& nominal, const TrueSystemErrors& errors) {
  wfs::PyramidOptions o = nominal;
  Problems p;
  const double e = errors.modulation_error_lambda_over_d;
  if (e != 0.0) {
    const double r_cal = nominal.modulation_radius_lambda_over_d * nominal.modulation_error_factor;
    if (!(nominal.modulation_radius_lambda_over_d > 0.0))
      p.add("validation.modulation_error_lambda_over_d", value_text(e),
            "needs a modulated sensor (wfs.modulation_radius_lambda_over_d > 0): the error is relative to its radius");
    else if (!(r_cal + e > 0.0))
      p.add("validation.modulation_error_lambda_over_d", value_text(e),
            "must leave a true modulation radius r + e > 0 (r = " + value_text(r_cal) + " lambda/D)");
    else
      o.modulation_error_factor = nominal.modulation_error_factor + e / nominal.modulation_radius_lambda_over_d;
  }
  const std::vector<double>& d = errors.face_shifts_px;
  if (!d.empty() && d.size() != 2 * kFaces)
    p.add("validation.pupil_face_shifts_px", std::to_string(d.size()) + " values",
          "must be empty or hold 8 values x1, y1, ..., x4, y4 [detector pixels]");
  p.throw_if_any("validation");
  bool any_shift = false;
  for (double v : d) any_shift = any_shift || v != 0.0;
  if (any_shift) {
    if (o.face_shifts_px.empty()) o.face_shifts_px.assign(2 * kFaces, 0.0);
    const double p_px = nominal.grid.pixels_per_subaperture;  // pupil pixels per detector pixel
    for (std::size_t i = 0; i < d.size(); ++i) o.face_shifts_px[i] += p_px * d[i];
  }
  return o;
}

std::vector<double> face_shifts_px(double common_px, const std::vector<double>& per_face_px) {
  if (common_px == 0.0 && per_face_px.empty()) return {};
  std::vector<double> out(2 * kFaces, 0.0);
  for (int q = 0; q < kFaces; ++q) {
    out[static_cast<std::size_t>(2 * q)] = wfs::kQuadrantSignX[static_cast<std::size_t>(q)] * common_px;
    out[static_cast<std::size_t>(2 * q + 1)] = wfs::kQuadrantSignY[static_cast<std::size_t>(q)] * common_px;
  }
  if (!per_face_px.empty() && per_face_px.size() != out.size())
    throw ConfigError(expected_got("validation.pupil_face_shifts_px", "empty or 8 values x1, y1, ..., x4, y4",
                                   std::to_string(per_face_px.size()) + " values"));
  for (std::size_t i = 0; i < per_face_px.size(); ++i) out[i] += per_face_px[i];
  return out;
}

M4IfErrors draw_m4_if_errors(int n_actuators, double gain_rms, double shape_rms, std::uint64_t seed) {
  if (n_actuators < 0 || !(gain_rms >= 0 && gain_rms <= kMaxIfErrorRms) || !(shape_rms >= 0 && shape_rms <= kMaxIfErrorRms))
    throw InvalidArgument("M4 IF errors: " + std::to_string(n_actuators) + " actuators, gain rms " + value_text(gain_rms) +
                          ", shape rms " + value_text(shape_rms) + " (expected n >= 0 and rms in [0, " +
                          value_text(kMaxIfErrorRms) + "])");
  M4IfErrors out;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::VectorXd n(n_actuators), m(n_actuators);
  for (Eigen::Index a = 0; a < n.size(); ++a) n[a] = normal(rng);
  for (Eigen::Index a = 0; a < m.size(); ++a) m[a] = normal(rng);
  if (gain_rms > 0) out.gain = (1.0 + gain_rms * n.array()).matrix();
  if (shape_rms > 0) out.width_factor = (shape_rms * m.array()).exp().matrix();
  return out;
}

geometry::PupilOptions true_pupil_options(const geometry::PupilOptions& pupil, const std::vector<int>& missing_segments,
                                          const std::vector<int>& missing_flowers) {
  geometry::PupilOptions o = pupil;
  if (missing_segments.empty() && missing_flowers.empty()) return o;
  const int n_ring = static_cast<int>(geometry::ElPupil(pupil).all_segments().size());
  Problems p;
  const auto check = [&](const char* key, const std::vector<int>& list) {
    for (std::size_t k = 0; k < list.size(); ++k)
      if (list[k] < 0 || list[k] >= n_ring)
        p.add("validation." + std::string(key) + "[" + std::to_string(k) + "]", std::to_string(list[k]),
              "must be a segment of the ring, in [0, " + std::to_string(n_ring - 1) +
                  "] (numbering of libsrtc/doc/pupil_model.md)");
  };
  check("true_missing_segments", missing_segments);
  check("true_missing_flowers", missing_flowers);
  p.throw_if_any("validation");
  o.missing_segments.insert(o.missing_segments.end(), missing_segments.begin(), missing_segments.end());
  o.missing_flowers.insert(o.missing_flowers.end(), missing_flowers.begin(), missing_flowers.end());
  return o;
}

void SimOptions::validate_true_system(Problems& problems, const std::string& path) const {
  const auto item = [&](const char* key, std::size_t i) { return join_path(path, key) + "[" + std::to_string(i) + "]"; };
  check_range(problems, join_path(path, "modulation_error_lambda_over_d"), modulation_error_lambda_over_d,
              -kMaxModulationErrorLambdaOverD, kMaxModulationErrorLambdaOverD);
  check_range(problems, join_path(path, "pupil_face_shift_px"), pupil_face_shift_px, -kMaxFaceShiftPx, kMaxFaceShiftPx);
  if (!(pupil_face_shifts_px.empty() || pupil_face_shifts_px.size() == 2 * kFaces))
    problems.add(join_path(path, "pupil_face_shifts_px"), std::to_string(pupil_face_shifts_px.size()) + " values",
                 "must be empty or hold 8 values x1, y1, ..., x4, y4 [detector pixels]");
  for (std::size_t i = 0; i < pupil_face_shifts_px.size(); ++i)
    if (!(std::abs(pupil_face_shifts_px[i]) <= kMaxFaceShiftPx))
      problems.add(item("pupil_face_shifts_px", i), value_text(pupil_face_shifts_px[i]),
                   "must be finite with |shift| <= " + value_text(kMaxFaceShiftPx) + " detector pixels");
  check_range(problems, join_path(path, "true_m4_gain_error_rms"), true_m4_gain_error_rms, 0.0, kMaxIfErrorRms);
  check_range(problems, join_path(path, "true_m4_shape_error_rms"), true_m4_shape_error_rms, 0.0, kMaxIfErrorRms);
  // The ring's size depends on the pupil: true_pupil_options checks the upper bound.
  for (std::size_t i = 0; i < true_missing_segments.size(); ++i)
    check_min(problems, item("true_missing_segments", i), true_missing_segments[i], 0);
  for (std::size_t i = 0; i < true_missing_flowers.size(); ++i)
    check_min(problems, item("true_missing_flowers", i), true_missing_flowers[i], 0);
}

std::unique_ptr<wfs::PyramidWfs> make_true_pwfs(const geometry::Map& pupil_map, const wfs::PyramidOptions& nominal,
                                                const TrueSystemErrors& errors, const wfs::BoolMap& valid) {
  auto pwfs = std::make_unique<wfs::PyramidWfs>(pupil_map, true_wfs_options(nominal, errors));
  const int n_sub = geometry::WfsGrid(nominal.grid).n_subapertures();
  if (valid.size() > 0) {
    if (valid.rows() != n_sub || valid.cols() != n_sub)
      throw DimensionMismatch(expected_got("valid subaperture mask", std::to_string(n_sub) + " x " + std::to_string(n_sub),
                                           std::to_string(valid.rows()) + " x " + std::to_string(valid.cols()),
                                           "use the mask of the calibration the CM was made from"));
    pwfs->set_valid_subapertures(valid);
  }
  if (errors.wfs_differs()) {
    wfs::PyramidWfs reference(pupil_map, nominal);
    if (valid.size() > 0)
      reference.set_valid_subapertures(valid);
    else
      pwfs->set_valid_subapertures(reference.valid_subapertures());
    pwfs->set_reference_signals(reference.reference_signals());
  }
  return pwfs;
}

Eigen::SparseMatrix<double> true_c2p(const dm::M4& m4, const geometry::SquareGrid& grid, double angle_deg,
                                     const geometry::Misregistration& misregistration, const TrueSystemErrors& errors) {
  const Eigen::Index n_act = m4.n_actuators();
  for (const Eigen::VectorXd* v : {&errors.m4_gain, &errors.m4_width_factor})
    if (v->size() > 0 && v->size() != n_act)
      throw DimensionMismatch(expected_got("true M4 gain / width errors", std::to_string(n_act) + " actuators",
                                           std::to_string(v->size()), "draw them for the true M4 (sim::apply_true_system)"));
  Eigen::SparseMatrix<double> c2p = m4.c2p(grid, angle_deg, misregistration, errors.m4_width_factor);
  if (errors.m4_gain.size() > 0) c2p = c2p * errors.m4_gain.asDiagonal();
  return c2p;
}

void apply_true_system(const SimOptions& o, LoopInputs& in) {
  {
    Problems p;
    o.validate_true_system(p, "validation");
    p.throw_if_any("validation");
  }
  in.true_errors.modulation_error_lambda_over_d = o.modulation_error_lambda_over_d;
  in.true_errors.face_shifts_px = face_shifts_px(o.pupil_face_shift_px, o.pupil_face_shifts_px);
  (void)true_wfs_options(in.wfs, in.true_errors);  // its ConfigErrors now, not in the loop's set-up
  if (o.true_m4_gain_error_rms > 0 || o.true_m4_shape_error_rms > 0) {
    const int n_act = in.m2c.rows() > 0 ? static_cast<int>(in.m2c.rows())
                                        : static_cast<int>(dm::M4::generate_layout(in.m4).rows());
    const M4IfErrors e = draw_m4_if_errors(n_act, o.true_m4_gain_error_rms, o.true_m4_shape_error_rms,
                                           static_cast<std::uint64_t>(o.true_m4_error_seed));
    in.true_errors.m4_gain = e.gain;
    in.true_errors.m4_width_factor = e.width_factor;
  }
  in.pupil = true_pupil_options(in.pupil, o.true_missing_segments, o.true_missing_flowers);
}

}  // namespace srtc::sim
