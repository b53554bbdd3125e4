#pragma once
// Builds the KlInputs of the KL basis from an M4 model and the ELT pupil (pupil rotation 0, no
// mis-registration: the basis is a property of the mirror, defined once in the M4 frame).
#include "srtc/basis/kl_basis.hpp"
#include "srtc/dm/m4.hpp"
#include "srtc/geometry/pupil.hpp"

namespace srtc::basis {

/// A square grid of `pixels_per_pitch` pixels per M4 pitch spanning span_m (rounded up to whole
/// pixels). 3 pixels per pitch sample the analytic influence functions (coupling 0.2) well enough
/// for Delta and HHt (libsrtc/doc/kl_basis.md).
geometry::SquareGrid kl_grid(const dm::M4& m4, double span_m, int pixels_per_pitch = 3);

/// c2p at rotation 0 without mis-registration, the pupil transmission (the full pupil with gaps
/// and spiders, or its envelope when envelope = true) and the petal labels on grid, K of M4.
KlInputs make_kl_inputs(const dm::M4& m4, const geometry::ElPupil& pupil, const geometry::SquareGrid& grid,
                        bool envelope = false);

}  // namespace srtc::basis
