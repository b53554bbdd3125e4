#pragma once
// Low-wind effect (LWE) of the validation loop (issue 15 item 1; libsrtc/doc/simulation.md,
// "Robustness scenarios"): a time-varying OPD with discontinuities across the spiders, added to
// the open-loop phase of every frame (common path: WFS and science). Two sources, each off by
// default, summed, then scaled:
//
//   OPD_k(x, y) = mu g(k) [ C_{i(k)}(x, y) + L_k(x, y) ]            [m]
//
// (a) Cube playback: C_i = frame i of a FITS cube (m, validation.lwe_fits), resampled bilinearly
//     to the pupil grid (resample_bilinear), played at its own cadence R (lwe_fits_rate_hz) from
//     frame 0 of the loop at frame rate f: i(k) = floor(k R / f) mod n_z (k R / f computed in that
//     order: exact for whole rates).
// (b) Parametric model: on petal p (the simulated pupil's labels 1..n, petals.fits),
//       L_k(x, y) = P_p(k) + T_p(k) b_u(x, y) + S_p(k) b_v(x, y),
//     with the petal's axis the direction phi_p of its centroid (x_p, y_p) (transmission-weighted;
//     the bisector of its two spiders for equal petals), u = x cos phi_p + y sin phi_p (along the
//     axis), v = -x sin phi_p + y cos phi_p (across it, towards the spiders), u_p, v_p their
//     weighted means over the petal, sigma_u, sigma_v their weighted standard deviations, and
//       b_u = (u - u_p) / sigma_u   (tip: the step across each spider grows along it),
//       b_v = (v - v_p) / sigma_v   (tilt about the petal's axis: zero on the axis, extreme with
//                                    opposite signs on the petal's two spider edges, so the OPD
//                                    discontinuity between neighbouring petals is largest there).
//     Within a petal L is an exact plane; its weighted petal mean is P_p and the weighted petal
//     rms of each tip / tilt term is |T_p| / |S_p|. Pixels of label 0 get 0. Every coefficient
//     follows its own first-order Gauss-Markov (AR(1)) process, independent of the others:
//       a_k = rho a_{k-1} + sqrt(1 - rho^2) sigma e_k,  e_k ~ N(0, 1),  rho = exp(-dt / tau),
//     started stationary (a_0 ~ N(0, sigma^2)): stationary rms sigma, lag-1 correlation rho, the
//     sampled form of da/dt = -a / tau + white noise. sigma = lwe_rms_nm for P, lwe_tiptilt_fraction
//     x lwe_rms_nm for T and S; tau = lwe_time_constant_s; seed lwe_seed.
// Ramp-in: g(k) = min(1, max(0, (k - k_c) dt / T_ramp)) with k_c the closure frame
// (validation.open_loop_frames) and T_ramp = lwe_ramp_s; g = 1 when T_ramp = 0. The processes
// advance every frame whatever g is.
#include <Eigen/Core>
#include <cstdint>
#include <random>
#include <vector>

#include "srtc/geometry/grid.hpp"

namespace srtc::sim {

/// What the loop needs of the LWE (LoopInputs::lwe; filled by sim::apply_scenarios and the
/// pipeline's FITS reader).
struct LweInputs {
  /// Cube frames on the pupil grid [m] (already resampled); empty = no cube.
  std::vector<geometry::Map> cube_m;
  double cube_rate_hz = 0.0;          ///< Cadence R of the cube [frames / s] (> 0 with a cube).
  double rms_m = 0.0;                 ///< Parametric model: rms of each petal piston [m]; 0 = off.
  double tiptilt_fraction = 1.0;      ///< rms of each petal tip / tilt term over rms_m.
  double time_constant_s = 1.0;       ///< tau of the AR(1) processes [s].
  double mu = 1.0;                    ///< Overall scale of both sources (0 = no LWE at all).
  double ramp_s = 0.0;                ///< Ramp-in time from the loop closure [s]; 0 = full from frame 0.
  std::uint64_t seed = 3579;          ///< Seed of the parametric processes (run k: + k).
  /// True when the loop gets an LWE OPD (mu != 0 and a source).
  bool enabled() const { return mu != 0.0 && (!cube_m.empty() || rms_m > 0.0); }
};

/// rho = exp(-dt / tau) of the sampled AR(1) process.
double ar1_coefficient(double frame_period_s, double time_constant_s);

/// n independent AR(1) processes of rms sigma and coefficient rho, started stationary. next()
/// is allocation-free.
class GaussMarkov {
 public:
  GaussMarkov() = default;
  /// InvalidArgument unless n >= 0, sigma >= 0 and 0 <= rho < 1 (all finite).
  GaussMarkov(int n, double sigma, double rho, std::uint64_t seed);
  /// The state of the current frame (frame 0 after construction).
  const Eigen::VectorXd& value() const noexcept { return a_; }
  /// Advances to the next frame.
  void next() noexcept;

 private:
  Eigen::VectorXd a_;
  double sigma_ = 0.0, rho_ = 0.0;
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_;
};

/// Bilinear resampling of src (rows x cols, covering the same square extent as the n x n grid)
/// to n x n: destination pixel i (centre at (i + 1/2) / n of the extent) reads the source at
/// s = (i + 1/2) m / n - 1/2 (m the source size on that axis) between its neighbours
/// floor(s) and floor(s) + 1, clamped to [0, m - 2] so that the half-pixel border beyond the
/// outer source centres is extrapolated linearly (a linear map stays exactly linear). A source of
/// size n on an axis is copied; of size 1, constant. InvalidArgument for an empty source.
geometry::Map resample_bilinear(const Eigen::ArrayXXd& src, int n);

/// Cube frame index i(k) = floor(k R / f) mod n_z (see the top of this file).
long lwe_cube_frame(long k, double cube_rate_hz, double frame_rate_hz, long n_frames_in_cube);

/// Ramp factor g(k) (see the top of this file).
double lwe_ramp(long k, double frame_period_s, double ramp_s, long closure_frame);

/// The LWE generator of one loop.
class LowWindEffect {
 public:
  LowWindEffect() = default;
  /// pupil: transmission on the grid; petals: its labels (0 outside, 1..n). Throws ConfigError
  /// naming validation.lwe_* for bad inputs (a cube frame not on the grid, a cube without rate).
  LowWindEffect(const LweInputs& inputs, const geometry::SquareGrid& grid, const geometry::Map& pupil,
                const Eigen::ArrayXXi& petals, double frame_period_s, long closure_frame);
  bool empty() const noexcept { return !enabled_; }
  int n_petals() const noexcept { return n_petals_; }
  /// Adds OPD_k to opd and advances to frame k + 1 (call once per frame, frame 0 first).
  /// Allocation-free.
  void add_next(geometry::Map& opd) noexcept;
  /// The parametric coefficients of the last frame added (before mu and g) [m], petal p at
  /// index p - 1: piston P, tip T (along the axis), tilt S (across it).
  Eigen::VectorXd piston_m() const;
  Eigen::VectorXd tip_m() const;
  Eigen::VectorXd tilt_m() const;
  /// L for given coefficients (petal p at index p - 1) [m], into out (n x n).
  void parametric_map(const Eigen::VectorXd& piston_m, const Eigen::VectorXd& tip_m, const Eigen::VectorXd& tilt_m,
                      geometry::Map& out) const;
  /// The petal axis phi_p [rad] (index p - 1).
  const std::vector<double>& petal_axis_rad() const noexcept { return axis_rad_; }

 private:
  bool enabled_ = false;
  LweInputs in_;
  double dt_ = 0.0, frame_rate_hz_ = 0.0;
  long closure_ = 0, k_ = 0;
  int n_petals_ = 0;
  std::vector<Eigen::Index> pix_;       // labelled pixels
  std::vector<int> pix_petal_;          // their petal index (0-based)
  Eigen::VectorXd bu_, bv_;             // their tip / tilt basis values
  /// The petal plane at in-pupil pixel k: piston + tip b_u(k) + tilt b_v(k) (the one formula of
  /// parametric_map and add_next).
  double plane_at(std::size_t k, double piston, double tip, double tilt) const noexcept {
    const auto i = static_cast<Eigen::Index>(k);
    return piston + tip * bu_[i] + tilt * bv_[i];
  }
  std::vector<double> axis_rad_;
  GaussMarkov processes_;               // 3 n_petals: P_1..P_n, T_1..T_n, S_1..S_n
  Eigen::VectorXd last_;                // the coefficients of the last frame added
};

}  // namespace srtc::sim
