#pragma once
// Modal PI controller with leakage, per-mode gains, fractional loop delay and anti-windup by
// error deflation with the CCS echo (DESIGN.md sections 2 and 3 item 8; doc/control.md).
//
// Per frame k, for each mode j (the modal error e_k = s2m s_k comes from the CM):
//   c_k = gamma_j a_{k-1} + (gI_j + gP_j) e_k - gP_j e_{k-1}        (request, step())
// where a_{k-1} is the command the CCS actually applied at frame k-1 (its echo, accept()). With
// anti_windup off, a_{k-1} is the previous request c_{k-1} (the textbook PI of the seed).
// Without a CCS, a_k = c_k. The delay line then gives the command on the mirror:
//   y_k = (1 - f) a_{k-n} + f a_{k-n-1},   delay_frames = n + f, n integer, 0 <= f < 1,
// and y_k is the shape seen by the WFS exposure of frame k+1 (COMPASS convention: delay 0 is
// already one frame between a measurement and the first measurement that sees its correction).
#include <Eigen/Core>
#include <string>
#include <vector>

#include "srtc/core/problems.hpp"

namespace srtc::control {

/// Largest loop delay accepted [frames] (the delay line holds floor(delay) + 2 commands).
inline constexpr double kMaxDelayFrames = 16.0;

struct ControllerOptions {
  /// Proportional gain of the tip-tilt modes (seed: 0.3).
  double tt_gain_p = 0.3;
  /// Integral gain of the tip-tilt modes (seed: 0.29).
  double tt_gain_i = 0.29;
  /// Proportional gain of the high-order modes (seed: 0).
  double ho_gain_p = 0.0;
  /// Integral gain of the high-order modes (seed: 0.45).
  double ho_gain_i = 0.45;
  /// Leakage gamma of the integrator, "close to 1" in the seed. 0.999 forgets a command with a
  /// time constant of 1000 frames (1 s at 1 kHz); the static error it leaves on a constant
  /// disturbance is (1 - gamma) / (1 - gamma + gI), 0.2 % for gI = 0.45.
  double leakage = 0.999;
  /// Optional per-mode leakages gamma_j of the first modes (mode 0, 1, ...; each in (0, 1]; the
  /// modes after the list keep `leakage`, so six values set the petal modes of the KL basis). With a modal error that reads the mode's own command with a gain G_j
  /// (e = -G_j a + ...), the integrator's recursion is a_k = (gamma_j - gI G_j) a_{k-1} + ...: a
  /// leakage keeps it stable for |G_j| < (1 - gamma_j) / gI even when the sensor's gain on the
  /// mode has turned slightly negative about the running residual (the petal channel:
  /// libsrtc/doc/simulation.md), at the price of a static error (1 - gamma_j) / (1 - gamma_j + gI G_j).
  std::vector<double> leakage_per_mode;
  /// Indices of the tip-tilt modes in the modal basis (they get the TT gains). Default: the
  /// order of basis::compute_kl_basis, 6 petal pistons (0-5), then tip (6) and tilt (7).
  std::vector<int> tt_modes = {6, 7};
  /// Optional per-mode proportional gains (empty: TT/HO gains above; else one per mode).
  std::vector<double> gain_p_per_mode;
  /// Optional per-mode integral gains (empty: TT/HO gains above; else one per mode).
  std::vector<double> gain_i_per_mode;
  /// Loop delay in frames, n + f (seed: 1.1): y_k = (1 - f) a_{k-n} + f a_{k-n-1}.
  double delay_frames = 1.1;
  /// Anti-windup by error deflation: the integrator restarts from the CCS echo.
  bool anti_windup = true;

  template <class V>
  void visit_fields(V& v) {
    v.field("tt_gain_p", tt_gain_p, "Proportional gain of the tip-tilt modes.");
    v.field("tt_gain_i", tt_gain_i, "Integral gain of the tip-tilt modes.");
    v.field("ho_gain_p", ho_gain_p, "Proportional gain of the high-order modes.");
    v.field("ho_gain_i", ho_gain_i, "Integral gain of the high-order modes.");
    v.field("leakage", leakage, "Integrator leakage gamma (1 = none).");
    v.field("leakage_per_mode", leakage_per_mode, "Leakages of modes 0, 1, ... (the modes after the list keep leakage).");
    v.field("tt_modes", tt_modes, "Indices of the tip-tilt modes in the modal basis.");
    v.field("gain_p_per_mode", gain_p_per_mode, "Per-mode proportional gains (empty: TT/HO gains).");
    v.field("gain_i_per_mode", gain_i_per_mode, "Per-mode integral gains (empty: TT/HO gains).");
    v.field("delay_frames", delay_frames, "Loop delay in frames (fractional: linear interpolation).");
    v.field("anti_windup", anti_windup, "Restart the integrator from the CCS echo (error deflation).");
  }
  void validate(Problems& problems, const std::string& path) const;
};

/// The modal PI + delay line. prepare() allocates; step(), accept() and the accessors are
/// noexcept and allocation-free (real-time path).
class ModalController {
 public:
  explicit ModalController(ControllerOptions options = {});
  const ControllerOptions& options() const noexcept { return options_; }

  /// Sizes every buffer for n_modes modes and sets the gains from the options; throws
  /// InvalidArgument when a per-mode gain vector or a TT index does not fit n_modes.
  void prepare(int n_modes);
  /// Replaces the gains (one per mode each); set-up call, throws DimensionMismatch.
  void set_gains(const Eigen::Ref<const Eigen::VectorXf>& gain_p, const Eigen::Ref<const Eigen::VectorXf>& gain_i);
  /// Zero state, zero delay line.
  void reset() noexcept;

  /// Computes the request c_k from the modal error e_k (n_modes) and, as if the CCS applied it
  /// unchanged, pushes it into the delay line. Returns c_k.
  const Eigen::VectorXf& step(const Eigen::Ref<const Eigen::VectorXf>& error) noexcept;
  /// The CCS echo a_k of frame k (what was applied instead of c_k): replaces the newest command
  /// in the delay line and, with anti_windup, the integrator state.
  void accept(const Eigen::Ref<const Eigen::VectorXf>& applied) noexcept;
  /// y_k = (1 - f) a_{k-n} + f a_{k-n-1}: the modal command on M4 for the next exposure.
  const Eigen::VectorXf& mirror_command() const noexcept { return mirror_; }

  int n_modes() const noexcept { return static_cast<int>(state_.size()); }
  const Eigen::VectorXf& gain_p() const noexcept { return gain_p_; }
  const Eigen::VectorXf& gain_i() const noexcept { return gain_i_; }
  const Eigen::VectorXf& leakage() const noexcept { return leakage_; }
  /// The integrator state a_k (echo, or request without anti-windup).
  const Eigen::VectorXf& state() const noexcept { return state_; }
  long frame() const noexcept { return frame_; }
  /// The delay split d = n + f of delay_frames (n whole frames, 0 <= f < 1).
  int delay_whole() const noexcept { return delay_whole_; }
  float delay_fraction() const noexcept { return delay_fraction_; }

 private:
  void update_mirror() noexcept;
  const Eigen::VectorXf& history(int age) const noexcept;  ///< a_{k-age}

  ControllerOptions options_;
  Eigen::VectorXf gain_p_, gain_i_, leakage_;
  Eigen::VectorXf state_;       ///< a_{k-1} before step(), a_k after.
  Eigen::VectorXf request_;     ///< c_k.
  Eigen::VectorXf last_error_;  ///< e_{k-1}.
  Eigen::VectorXf mirror_;      ///< y_k.
  std::vector<Eigen::VectorXf> line_;  ///< Ring buffer of the last n + 2 applied commands.
  int head_ = 0;                ///< Slot of a_k.
  int delay_whole_ = 1;         ///< n.
  float delay_fraction_ = 0.1f; ///< f.
  long frame_ = 0;
};

}  // namespace srtc::control
