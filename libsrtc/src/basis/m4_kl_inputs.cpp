#include "srtc/basis/m4_kl_inputs.hpp"

#include <cmath>

#include "srtc/core/error.hpp"
#include "srtc/core/problems.hpp"

namespace srtc::basis {

geometry::SquareGrid kl_grid(const dm::M4& m4, double span_m, int pixels_per_pitch) {
  if (pixels_per_pitch < 1 || !(span_m > 0.0))
    throw InvalidArgument(expected_got("kl_grid", "pixels_per_pitch >= 1 and span_m > 0",
                                       std::to_string(pixels_per_pitch) + ", " + value_text(span_m)));
  const double pixel = m4.pitch_m() / pixels_per_pitch;
  return geometry::SquareGrid{int(std::ceil(span_m / pixel)), pixel};
}

KlInputs make_kl_inputs(const dm::M4& m4, const geometry::ElPupil& pupil, const geometry::SquareGrid& grid,
                        bool envelope) {
  KlInputs in;
  in.grid = grid;
  in.c2p = m4.c2p(grid, 0.0, geometry::Misregistration{});
  in.pupil = envelope ? pupil.sample_envelope(grid) : pupil.sample(grid);
  in.petal_labels = pupil.petal_labels(grid);
  in.stiffness_n_per_m = m4.stiffness_n_per_m();
  return in;
}

}  // namespace srtc::basis
