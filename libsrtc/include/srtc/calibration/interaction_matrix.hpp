#pragma once
// The synthetic interaction matrix v2s of the virtual Fried DM through the pyramid WFS model
// (DESIGN.md section 3 item 3; derivation of the exact fast method in
// libsrtc/doc/interaction_matrix.md).
//
//   v2s(:, j) = (s(+a h_j) - s(-a h_j)) / (2 a)        a = vdm.push_amplitude_m, noise-free
//
// h_j: unit-peak influence function of valid VDM actuator j (column j of VirtualDm::v2p()), so v2s
// is in signal units per metre of OPD at the actuator. Columns whose norm is below
// norm_threshold x (median column norm) are dropped; the kept list is returned.
#include <Eigen/Core>
#include <cmath>
#include <string>
#include <string_view>
#include <vector>

#include "srtc/core/fields.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/core/progress.hpp"
#include "srtc/core/status.hpp"
#include "srtc/dm/virtual_dm.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace srtc::calibration {

/// How the push-pull frames are computed.
enum class ImMethod {
  kFast,   ///< Exact superposition of precomputed template responses (one FFT pair per modulation
           ///< point and sign for all actuators), see interaction_matrix.md.
  kBrute,  ///< One full propagation per push and modulation point (2 n_act n_mod FFT pairs) of the
           ///< pushed field, written E0 + L[dE] so that single precision does not cancel: the reference.
};
std::string_view to_string(ImMethod m);
bool parse(std::string_view text, ImMethod& out);
std::vector<std::string_view> enum_names(ImMethod);

/// Pupil on which the IM is calibrated.
enum class CalibrationPupil {
  kEnvelope,  ///< ElPupil::sample_envelope: no spiders, gaps or missing segments (rotation-invariant).
  kActual,    ///< ElPupil::sample of the pupil rotated by calibration.rotation_deg.
  kTable,     ///< A table of actual-pupil IMs over the fundamental angle domain (angle_table.hpp),
              ///< on fixed index sets: the union of the pupil envelope over all angles.
};
std::string_view to_string(CalibrationPupil p);
bool parse(std::string_view text, CalibrationPupil& out);
std::vector<std::string_view> enum_names(CalibrationPupil);

/// Largest ImOptions::edge_tolerance accepted: beyond it pixels half outside the pupil (spiders,
/// edges) would be taken as clear, which is no longer an approximation of the calibration pupil.
inline constexpr double kMaxEdgeTolerance = 0.5;

/// Options of the interaction-matrix calibration (section `calibration:`).
struct ImOptions {
  ImMethod method = ImMethod::kFast;
  /// Norm-thresholding filter: keep actuator j when |v2s(:, j)| >= norm_threshold x median |v2s(:, k)|
  /// (the seed's "threshold 0.03" with filter method norm thresholding).
  double norm_threshold = 0.03;
  CalibrationPupil pupil = CalibrationPupil::kEnvelope;
  /// Extra rotation of the calibration pupil, counter-clockwise, on top of pupil.rotation_deg [deg].
  double rotation_deg = 0.0;
  /// Worker threads of the fast method (0 = all cores).
  int n_threads = 0;
  /// Angle table (pupil: table): entries at start, start + step, ..., stop [deg] in the
  /// fundamental domain ([0, 30] deg for the symmetric ELT pupil); a negative stop means the
  /// end of the domain.
  double table_start_deg = 0.0;
  double table_stop_deg = -1.0;
  double table_step_deg = 1.0;
  /// Fast method: a support pixel whose calibration-pupil transmission A satisfies
  /// |A - 1| <= edge_tolerance is treated as fully transmitting (no edge correction). The default
  /// only absorbs round-off: the envelope pupil's interior pixels come out of the area sampling at
  /// 1 - 1e-12 or so, and correcting one costs 2 n_mod complex multiply-adds per detector pixel for
  /// a change of order 1e-12 relative. 0 corrects every pixel with A != 1. Larger values are an
  /// approximation: 0.05 drops the ELT's 4 mm segment gaps (they dim the pixels they cross by a few
  /// percent) and keeps the spiders and the pupil edges exact; its error against the exact IM is
  /// measured in libsrtc/doc/interaction_matrix.md (about 1 % at METIS scale, hence off by
  /// default). In [0, kMaxEdgeTolerance]. Ignored by the brute force (always exact).
  double edge_tolerance = 1e-9;

  template <class V>
  void visit_fields(V& v) {
    v.field("method", method, "IM method: fast (exact template superposition) or brute (one propagation per push).");
    v.field("norm_threshold", norm_threshold, "Drop actuators whose IM column norm < this x median column norm.");
    v.field("pupil", pupil, "Calibration pupil: envelope (rotation-invariant), actual (at rotation_deg) or table (actual-pupil angle table).");
    v.field("rotation_deg", rotation_deg, "Extra rotation of the calibration pupil [deg, counter-clockwise].");
    v.field("n_threads", n_threads, "Worker threads of the fast method (0 = all cores).");
    v.field("table_start_deg", table_start_deg, "Angle table (pupil: table): first entry [deg, in the fundamental domain].");
    v.field("table_stop_deg", table_stop_deg, "Angle table: last entry [deg]; negative: the end of the fundamental domain.");
    v.field("table_step_deg", table_step_deg, "Angle table: step between entries [deg].");
    v.field("edge_tolerance", edge_tolerance,
            "Fast method: support pixels with |transmission - 1| <= this are treated as fully transmitting "
            "(default 1e-9: round-off only, exact; 0.05 skips the segment gaps, an approximation).");
  }
  void validate(Problems& problems, const std::string& path) const {
    check_min(problems, join_path(path, "norm_threshold"), norm_threshold, 0.0);
    check_range(problems, join_path(path, "n_threads"), n_threads, 0, geometry::kMaxThreads);
    check_range(problems, join_path(path, "table_start_deg"), table_start_deg, 0.0, 360.0);
    if (!std::isfinite(table_stop_deg) || table_stop_deg > 360.0)
      problems.add(join_path(path, "table_stop_deg"), value_text(table_stop_deg), "must be finite and <= 360 (negative: end of the domain)");
    check_range(problems, join_path(path, "table_step_deg"), table_step_deg, 1e-3, 60.0);
    check_range(problems, join_path(path, "edge_tolerance"), edge_tolerance, 0.0, kMaxEdgeTolerance);
  }
};

/// The calibration pupil transmission on grid.pupil_grid().
geometry::Map calibration_pupil(const geometry::PupilOptions& pupil, const geometry::WfsGrid& grid,
                                const ImOptions& options);

struct ImReport : Report {
  std::string method;
  int n_valid_actuators = 0;   ///< VDM valid actuators pushed.
  int n_kept = 0;              ///< Kept by the norm filter.
  int n_signals = 0;
  int n_valid_subapertures = 0;
  int n_patterns = 0;          ///< Distinct influence-function templates (fast method).
  int n_edge_actuators = 0;    ///< Actuators with partly illuminated support (fast method).
  long n_edge_entries = 0;     ///< Support pixels corrected for |A - 1| > edge_tolerance, all actuators.
  int n_blocks = 0;            ///< Blocks of neighbouring actuators computed together (fast method).
  double median_column_norm = 0.0;
  double time_setup_s = 0.0;   ///< Templates, reference fields.
  double time_columns_s = 0.0;
};

struct ImResult {
  Eigen::MatrixXd v2s;             ///< n_signals x n_kept [signal units per m of OPD].
  std::vector<int> kept;           ///< Indices into VirtualDm::valid_indices() of the kept columns.
  Eigen::VectorXd column_norms;    ///< Norm of every column before filtering (n_valid_actuators).
  Eigen::VectorXd reference;       ///< The WFS reference (flat-wavefront) signals.
  ImReport report;
};

/// Unfiltered push-pull columns and how they were made.
struct ImColumns {
  Eigen::MatrixXd v2s;  ///< n_signals x actuators.size() [signal units per m of OPD].
  /// method, n_signals, n_valid_subapertures, the fast method's patterns, edge actuators and
  /// blocks, the times; status kSuccess. n_valid_actuators and n_kept are those of the columns asked.
  ImReport report;
};

/// Push-pull columns of the given valid actuators (indices into vdm.valid_indices()), unfiltered.
/// wfs is used for its optics and signals (its frame buffers are overwritten by the brute-force
/// method).
ImColumns interaction_columns(wfs::PyramidWfs& wfs, const dm::VirtualDm& vdm, const std::vector<int>& actuators,
                              ImMethod method, int n_threads = 0, const ProgressFn& progress = {});

/// The same with every option of the fast method (options.method, n_threads, edge_tolerance; the
/// norm filter and pupil fields are not used here). Throws ConfigError naming the field when an
/// option is out of range. The overload above uses ImOptions' defaults for the others.
ImColumns interaction_columns(wfs::PyramidWfs& wfs, const dm::VirtualDm& vdm, const std::vector<int>& actuators,
                              const ImOptions& options, const ProgressFn& progress = {});

/// The full IM of every valid actuator, then the norm filter. Throws DimensionMismatch when the
/// VDM and the WFS do not share the pupil grid.
ImResult compute_interaction_matrix(wfs::PyramidWfs& wfs, const dm::VirtualDm& vdm, const ImOptions& options,
                                    const ProgressFn& progress = {});

}  // namespace srtc::calibration
