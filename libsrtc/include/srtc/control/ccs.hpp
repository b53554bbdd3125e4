#pragma once
// Model of the ELT Central Control System's M4 saturation management (DESIGN.md section 3 item
// 8, seed section on p_ccs; doc/control.md). It takes the modal command request of the RTC,
// enforces the gap, speed and force limits and echoes what it applied.
//
// Definitions (positions x = m2c a in metres of M4 surface, forces f = K x in newtons):
//   gap   = max_i |x_i|                    (excursion from the rest position, as the seed says)
//   speed = max_i |x_i,k - x_i,k-1| / T    (T = frame period; x_k-1 the previous applied shape)
//   force = max_i |f_i|
// Scheme per frame (request c, previous applied command a_prev):
//  (1) x50 = m2c[:, :N50] c[:N50]; if gap(x50) or speed(x50 vs the same 50-mode shape of a_prev)
//      exceeds its limit, c <- s c with the largest s in [0, 1] meeting both (closed form).
//  (2) x = m2c c, f = K x; while force(f) > max_force and cutting is enabled: zero the highest 40
//      modes still non-zero (x and f are updated by subtracting their contribution, K m2c
//      precomputed for that).
//      If cutting down to min_modes_kept_fraction of the modes would not meet the limit, nothing
//      is cut and the whole request is scaled by limit / force instead (forces are linear).
//  (3) if gap(x) or speed(x vs x_prev) exceeds its limit, drop the frame: a = a_prev.
// Cost per frame without cutting: one n_act x n_modes GEMV (x) and the block-diagonal stiffness
// product (K is split into its connected blocks, the petals, held dense in float).
//  (4) a is the echo (applied()), x its shape (applied_positions()).
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <string>
#include <vector>

#include "srtc/core/problems.hpp"

namespace srtc::control {

struct CcsOptions {
  /// Master switch: false passes every request through unchanged (forces are still measured).
  bool enabled = true;
  /// Maximum actuator excursion from the rest position, max_i |x_i| [m of surface] (seed 30 um).
  double max_gap_m = 30e-6;
  /// Maximum actuator speed, max_i |dx_i| / T [m/s] (seed 2.5 m/s as given; at 1 kHz that is
  /// 2.5 mm per frame, far beyond the gap: the seed's unit is doubtful, physics.md).
  double max_speed_m_per_s = 2.5;
  /// Maximum actuator force, max_i |(K x)_i| [N] (seed 1.2 N).
  double max_force_n = 1.2;
  /// Modes removed from the top of the command per force iteration (seed 40).
  int modes_cut_per_iteration = 40;
  /// Modes in the gap/speed analysis of step 1 (seed 50).
  int modes_in_gap_analysis = 50;
  /// Step 2 on/off; off measures the force the request would need (counters().max_requested_force_n).
  bool cut_modes = true;
  /// Step 2 never cuts below this fraction of the modes: if the force is still above the limit
  /// with only the lowest ceil(fraction x n_modes) modes left (the force comes from low modes),
  /// nothing is cut and the WHOLE request is scaled to meet the limit instead (counted in
  /// force_scaled_frames). 0 = the seed's scheme (cut down to nothing). With the analytic
  /// thin-plate stiffness the force of low-order modes peaks at the petals' inner corners (0.66 N
  /// rms for the first 50 modes of the full METIS basis), and the seed's scheme then occasionally
  /// cut 99 % of the modes in one frame and the loop lost lock (control.md, simulation.md).
  double min_modes_kept_fraction = 0.5;

  template <class V>
  void visit_fields(V& v) {
    v.field("enabled", enabled, "Enforce the CCS limits (false: apply every request unchanged).");
    v.field("max_gap_m", max_gap_m, "Maximum actuator excursion from rest, max |x| [m of surface].");
    v.field("max_speed_m_per_s", max_speed_m_per_s, "Maximum actuator speed, max |dx| / frame period [m/s].");
    v.field("max_force_n", max_force_n, "Maximum actuator force, max |K x| [N].");
    v.field("modes_cut_per_iteration", modes_cut_per_iteration, "Highest modes removed per force iteration.");
    v.field("modes_in_gap_analysis", modes_in_gap_analysis, "Modes used in the first gap/speed check.");
    v.field("cut_modes", cut_modes, "Cut modes when the force limit is exceeded (false: measure only).");
    v.field("min_modes_kept_fraction", min_modes_kept_fraction,
            "If cutting down to this fraction of the modes cannot meet the force limit, scale the whole request instead (0 = cut down to nothing).");
  }
  void validate(Problems& problems, const std::string& path) const;
};

/// What the CCS did to one frame.
struct CcsFrame {
  float scale = 1.0f;           ///< Step 1 factor (1: not scaled).
  float force_scale = 1.0f;     ///< Step 2 factor of the whole request when cutting cannot help (1: not scaled).
  int modes_cut = 0;            ///< Step 2: modes zeroed.
  bool dropped = false;         ///< Step 3: the previous command was re-applied.
  float requested_force_n = 0;  ///< max |f| after step 1, before cutting.
  float applied_force_n = 0;    ///< max |f| of the applied command.
};

/// Running counters since prepare()/reset_counters().
struct CcsCounters {
  long frames = 0;
  long scaled_frames = 0;
  long cut_frames = 0;
  long dropped_frames = 0;
  long force_scaled_frames = 0;        ///< Frames whose kept modes were scaled to meet the force limit.
  int max_modes_cut = 0;               ///< Most modes cut in one frame.
  double max_force_n = 0;              ///< Largest |f| of an applied command.
  double max_requested_force_n = 0;    ///< Largest |f| requested (after scaling, before cutting).
  double max_gap_m = 0;                ///< Largest |x| applied.
  double max_speed_m_per_s = 0;        ///< Largest |dx| / T applied.
};

class Ccs {
 public:
  explicit Ccs(CcsOptions options = {});
  const CcsOptions& options() const noexcept { return options_; }

  /// m2c: n_act x n_modes [m of surface per unit modal coefficient]; stiffness: n_act x n_act
  /// [N/m], forces = K x; frame_period_s > 0. Precomputes K m2c (n_act x n_modes, float).
  /// Allocates; throws DimensionMismatch / InvalidArgument.
  void prepare(const Eigen::Ref<const Eigen::MatrixXf>& m2c, const Eigen::SparseMatrix<double>& stiffness_n_per_m,
               double frame_period_s);
  /// Forgets the previous command (mirror at rest) and the counters.
  void reset() noexcept;
  void reset_counters() noexcept { counters_ = {}; }

  /// Runs steps 1-4 on the modal request (n_modes); writes the applied command (the echo) into
  /// applied (n_modes). Cost: one n_act x n_modes GEMV, the block stiffness product, two
  /// n_act x N50 GEMVs, and n_act x 40 ones per force iteration.
  /// Real-time path: noexcept, allocation-free.
  CcsFrame apply(const Eigen::Ref<const Eigen::VectorXf>& request, Eigen::Ref<Eigen::VectorXf> applied) noexcept;

  /// Shape x = m2c a of the last applied command [m of surface] (n_act).
  const Eigen::VectorXf& applied_positions() const noexcept { return x_prev_; }
  /// Forces K x of the last applied command [N] (n_act).
  const Eigen::VectorXf& applied_forces() const noexcept { return f_prev_; }
  const Eigen::VectorXf& last_applied() const noexcept { return a_prev_; }
  const CcsCounters& counters() const noexcept { return counters_; }
  int n_modes() const noexcept { return static_cast<int>(m2c_.cols()); }
  int n_actuators() const noexcept { return static_cast<int>(m2c_.rows()); }

 private:
  CcsOptions options_;
  double period_s_ = 1e-3;
  Eigen::MatrixXf m2c_;  ///< n_act x n_modes.
  Eigen::MatrixXf km_;   ///< K m2c, n_act x n_modes [N per unit modal coefficient].
  /// K as dense float blocks over its connected components (the petals): f(idx) = k x(idx).
  struct Block {
    std::vector<int> index;
    Eigen::MatrixXf k;
    Eigen::VectorXf x, f;  ///< Gather / scatter work space.
  };
  std::vector<Block> blocks_;
  void stiffness_times(const Eigen::VectorXf& x, Eigen::VectorXf& f) noexcept;
  int n50_ = 0;          ///< min(modes_in_gap_analysis, n_modes).
  // Work space and state (sized in prepare()).
  Eigen::VectorXf c_, x50_, x50_prev_, x_, f_, x_prev_, f_prev_, a_prev_, c_save_, x_save_, f_save_;
  CcsCounters counters_;
};

}  // namespace srtc::control
