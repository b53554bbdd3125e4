#pragma once
// M4 data for users with ESO's files (layouts: libsrtc/doc/file_formats.md, "M4 data"):
// actuator positions, an influence-function cube and a stiffness matrix, each a FITS file, read
// into the parts of dm::M4's data constructor. IoError for a missing file or a wrong layout.
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <string>

#include "srtc/dm/m4.hpp"

namespace srtc::io {

/// Positions, n_act x 2 image (NAXIS1 = 2: x, y) in metres on M1 (BUNIT 'm' default, or 'mm').
Eigen::MatrixX2d read_m4_positions(const std::string& path);
/// Influence cube: NAXIS3 = n_act frames (ny x nx), PIXSIZE [m], X0/Y0 [m] or XCENTER/YCENTER
/// (1-based pixel of the M4 centre), else the frame centre.
dm::InfluenceCube read_m4_influence(const std::string& path);
/// Stiffness n_act x n_act, BUNIT/UNIT 'N/m' (default) or 'N/um'; checked symmetric, symmetrised.
Eigen::SparseMatrix<double> read_m4_stiffness(const std::string& path);

/// The M4 of options: analytic, with each part replaced by the FITS file named in
/// options.positions_fits / influence_fits / stiffness_fits; relative paths are resolved against
/// base_dir (the folder of the configuration file). The actuator counts of the files must agree.
dm::M4 load_m4(const dm::M4Options& options, const std::string& base_dir = "");

}  // namespace srtc::io
