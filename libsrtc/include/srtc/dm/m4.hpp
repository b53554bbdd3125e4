#pragma once
// ELT M4: 6 petals of actuators, analytic thin-shell influence functions, the influence operator
// c2p on a pupil grid for any pupil rotation and mis-registration, and the stiffness matrix K
// (forces = K x, N/m) from a thin-plate model of the 1.95 mm Zerodur shell. Real ESO data
// (positions, influence cube, stiffness) can replace each analytic part (see io/m4_files.hpp).
//
// Commands are metres of mirror surface; c2p maps them to OPD (reflection: OPD = 2 x surface).
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "srtc/core/fields.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/geometry/grid.hpp"
#include "srtc/geometry/misregistration.hpp"

namespace srtc::dm {

/// Analytic stiffness models (libsrtc/doc/m4_model.md section 3).
enum class StiffnessModel {
  kThinPlateSpline,  ///< Exact point-force solution of a thin plate: dense per-petal blocks, like ESO's P2F.
  kLocal,            ///< Local Kirchhoff energy from quadratic fits on the 1-ring: sparse, softer at Nyquist.
};
std::string to_string(StiffnessModel m);
/// Parses "thin_plate_spline" or "local"; InvalidArgument otherwise.
StiffnessModel parse_stiffness_model(std::string_view text);

/// Ranges of the layout keys (M4Options::validate): they bound the work of M4::generate_layout.
inline constexpr int kMaxPetals = 64;
inline constexpr int kMaxActuatorsPerPetal = 100000;  ///< ESO: 892.
inline constexpr double kMinPitchM = 1e-3;            ///< Actuator pitch projected on M1 [m] (ESO: 0.5).
inline constexpr double kMaxPitchM = 100.0;
inline constexpr double kMaxInnerRadiusPitches = 1000.0;  ///< inner_radius_m / pitch_m (ESO: 9.2).
inline constexpr double kMaxSupportRadiusPitches = 50.0;

struct M4Options {
  int n_petals = 6;
  int actuators_per_petal = 892;   ///< 892 x 6 = 5352 (ESO FEM data).
  double pitch_m = 0.5;            ///< Actuator pitch projected on M1 [m].
  double inner_radius_m = 4.6;     ///< No actuator closer to the centre than this [m on M1].
  /// Petal 0 is centred on this angle (counter-clockwise from +x) [deg]; petal k at +k*360/n_petals.
  /// The default puts the petal edges behind the default spiders (30 + k 60 deg).
  double petal_centre_deg = 0.0;
  /// Influence-function coupling: value of an influence function at one pitch from its actuator.
  double coupling = 0.2;
  /// Influence functions are truncated beyond this radius, in pitches.
  double support_radius_pitches = 2.5;
  /// Shell properties for the thin-plate stiffness model.
  double shell_thickness_m = 1.95e-3;
  double youngs_modulus_pa = 90.3e9;
  double poisson_ratio = 0.243;
  double shell_pitch_m = 0.0315;  ///< Actuator pitch on the M4 shell itself [m].
  /// "local" (default: Kirchhoff energy of each free petal; free edges, exact on quadratics) or
  /// "thin_plate_spline" (unbounded plate: right at high spatial frequency, but it loads the
  /// boundary actuators with tenths of a newton for low-order shapes); see StiffnessModel and
  /// m4_model.md. With the spline the full-METIS CCS-on loop lost lock after ~1200 frames.
  std::string stiffness_model = "local";
  /// Optional ESO data (FITS), empty = analytic model; see libsrtc/doc/m4_model.md for the layout.
  std::string positions_fits = "";
  std::string influence_fits = "";
  std::string stiffness_fits = "";

  template <class V>
  void visit_fields(V& v) {
    v.field("n_petals", n_petals, "Number of petals (shells).");
    v.field("actuators_per_petal", actuators_per_petal, "Actuators per petal.");
    v.field("pitch_m", pitch_m, "Actuator pitch projected on M1 [m].");
    v.field("inner_radius_m", inner_radius_m, "Minimum actuator radius on M1 [m].");
    v.field("petal_centre_deg", petal_centre_deg, "Direction of the centre of petal 0 [deg].");
    v.field("coupling", coupling, "Influence function value at one pitch (inter-actuator coupling).");
    v.field("support_radius_pitches", support_radius_pitches, "Influence-function truncation radius [pitches].");
    v.field("shell_thickness_m", shell_thickness_m, "Shell thickness [m].");
    v.field("youngs_modulus_pa", youngs_modulus_pa, "Young's modulus of the shell [Pa].");
    v.field("poisson_ratio", poisson_ratio, "Poisson ratio of the shell.");
    v.field("shell_pitch_m", shell_pitch_m, "Actuator pitch on the shell [m] (for the stiffness model).");
    v.field("stiffness_model", stiffness_model, "Analytic stiffness: local (free petal edges, sparse; default) or thin_plate_spline (unbounded plate, dense, right at high frequency).");
    v.field("positions_fits", positions_fits, "FITS file of actuator positions (empty: generated layout).");
    v.field("influence_fits", influence_fits, "FITS influence-function cube (empty: analytic model).");
    v.field("stiffness_fits", stiffness_fits, "FITS stiffness matrix in N/m (empty: thin-plate model).");
  }
  void validate(Problems& problems, const std::string& path) const;
};

/// Influence functions sampled on a regular grid (ESO's FEM cube), one map per actuator; all maps
/// share the grid: pixel (iy, ix) has its centre at origin_m + pixel_m * (ix, iy) in the M4 frame.
struct InfluenceCube {
  double pixel_m = 0.0;          ///< Pixel size in M1 coordinates [m].
  Eigen::Vector2d origin_m = Eigen::Vector2d::Zero();  ///< Position of pixel (0, 0)'s centre in the M4 frame [m].
  std::vector<Eigen::ArrayXXd> maps;  ///< maps[a](iy, ix): surface [m] per metre of command.
};

class M4 {
 public:
  /// Analytic M4 (generated layout, analytic influence functions, thin-plate stiffness).
  explicit M4(const M4Options& options);
  /// M4 from data: any of the optional parts replaces the analytic one.
  M4(const M4Options& options, std::optional<Eigen::MatrixX2d> positions_m,
     std::optional<InfluenceCube> influence, std::optional<Eigen::SparseMatrix<double>> stiffness_n_per_m);

  const M4Options& options() const { return options_; }
  int n_actuators() const { return static_cast<int>(positions_.rows()); }
  int n_petals() const { return options_.n_petals; }
  double pitch_m() const { return options_.pitch_m; }
  /// Actuator positions in the M4 frame (no rotation, no mis-registration) [m on M1], n_act x 2.
  const Eigen::MatrixX2d& positions_m() const { return positions_; }
  /// Petal (0..n_petals-1) of each actuator.
  const Eigen::VectorXi& petal() const { return petal_; }

  /// Positions in the PWFS frame: p' = misreg(R(rotation_deg) p).
  Eigen::MatrixX2d positions_in_wfs_frame(double rotation_deg, const geometry::Misregistration& misreg) const;
  /// Influence functions on the grid: N_pix x n_act, OPD [m] per metre of surface command
  /// (includes the factor 2 of reflection), for the pupil rotated by rotation_deg and M4
  /// mis-registered by misreg (DESIGN.md section 1 order).
  Eigen::SparseMatrix<double> c2p(const geometry::SquareGrid& grid, double rotation_deg,
                                  const geometry::Misregistration& misreg) const;
  /// The same with a width factor s_a per actuator of the analytic influence functions (the IF
  /// model error of a validation, sim/true_system.hpp): f_a(r) = f(r / s_a), truncated at s_a x
  /// support_radius_pitches pitches. An empty vector is all 1 (bit-identical to the call above).
  /// InvalidArgument when the vector is not empty or n_act long with finite factors > 0, or for
  /// influence functions from a FITS cube.
  Eigen::SparseMatrix<double> c2p(const geometry::SquareGrid& grid, double rotation_deg,
                                  const geometry::Misregistration& misreg, const Eigen::VectorXd& width_factors) const;
  /// Stiffness K [N/m]: forces = K x for surface positions x. Symmetric positive semi-definite,
  /// block diagonal over the petals.
  const Eigen::SparseMatrix<double>& stiffness_n_per_m() const { return stiffness_; }
  /// Actuator permutation of a rotation by k * 360/n_petals degrees: actuator a moves to
  /// the position of actuator perm[a].
  std::vector<int> rotation_permutation(int k) const;
  /// Surface value of the analytic influence function at distance r_m from its actuator (unit peak):
  /// f(r) = coupling^((r / pitch)^2) for r <= support_radius_pitches * pitch, else 0.
  double influence_function(double r_m) const;
  /// Petal (0..n_petals-1) of a point in the M4 frame: the 360/n_petals sector centred on
  /// petal_centre_deg + k * 360/n_petals that contains it.
  int petal_of(const Eigen::Vector2d& p_m) const;
  /// Flexural rigidity of the shell D_p = E t^3 / (12 (1 - nu^2)) [N m].
  double plate_rigidity_n_m() const;
  /// True when the positions were generated (not read from data).
  bool generated_layout() const { return generated_; }
  /// The generated layout (n_petals * actuators_per_petal x 2, petal-major) [m on M1].
  static Eigen::MatrixX2d generate_layout(const M4Options& options);

 private:
  M4Options options_;
  Eigen::MatrixX2d positions_;
  Eigen::VectorXi petal_;
  std::optional<InfluenceCube> cube_;
  std::vector<Eigen::Vector4i> cube_boxes_;  // non-zero box of each cube map: ix0, ix1, iy0, iy1
  Eigen::SparseMatrix<double> stiffness_;
  bool generated_ = true;

  double cube_value(std::size_t actuator, const Eigen::Vector2d& m4_point_m) const;
  Eigen::SparseMatrix<double> thin_plate_stiffness() const;
  Eigen::SparseMatrix<double> thin_plate_spline_stiffness() const;
};

/// A picture of the actuator layout (geometry reports, `srtc geometry --out`): each actuator a
/// disc of radius pitch / 4 with value 1 + its petal, 0 elsewhere, on a centred square grid of
/// pixel pitch / pixels_per_pitch whose side holds the layout plus one pitch on each side:
/// n = ceil((2 max|p| + 2 pitch) / pixel). InvalidArgument for pixels_per_pitch outside 1..64.
struct ActuatorMap {
  Eigen::MatrixXd map;  ///< map(iy, ix), the grid's pixel centres x_m(ix), y_m(iy).
  geometry::SquareGrid grid;
};
ActuatorMap actuator_disc_map(const M4& m4, int pixels_per_pitch);

}  // namespace srtc::dm
