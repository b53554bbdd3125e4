#pragma once
// Options of the modulated pyramid WFS (section `wfs:` of the configuration).
// OWNER: the wfs module. The subaperture grid (geometry::WfsGridOptions) is visited inline so its
// keys appear directly under `wfs:` (e.g. wfs.n_subapertures). The optical model and its
// conventions are derived in libsrtc/doc/pyramid_model.md.
#include <string>
#include <string_view>
#include <vector>

#include "srtc/core/fields.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/geometry/wfs_grid.hpp"

namespace srtc::wfs {

/// Focal-plane field stop in front of the pyramid.
enum class FieldStop { kNone, kRound, kSquare };
std::string_view to_string(FieldStop f);
bool parse(std::string_view text, FieldStop& out);
std::vector<std::string_view> enum_names(FieldStop);

/// Which signals the sensor delivers.
enum class SignalType {
  kSlopes,     ///< Sx, Sy per valid subaperture: 2 n_valid signals.
  kFullFrame,  ///< The four normalised pupil images over the valid subapertures: 4 n_valid signals.
};
std::string_view to_string(SignalType s);
bool parse(std::string_view text, SignalType& out);
std::vector<std::string_view> enum_names(SignalType);

/// The normaliser n of the signals.
enum class Normalisation {
  kMeanFlux,      ///< n = mean over the valid subapertures of I1+I2+I3+I4 of the current frame.
  kIncidentFlux,  ///< n = incident photons per fully illuminated subaperture and frame (a constant).
};
std::string_view to_string(Normalisation n);
bool parse(std::string_view text, Normalisation& out);
std::vector<std::string_view> enum_names(Normalisation);

/// Physical ranges of the sensor keys (PyramidOptions::validate).
inline constexpr double kMinWavelengthM = 1e-8;   ///< 10 nm.
inline constexpr double kMaxWavelengthM = 1e-3;   ///< 1 mm.
inline constexpr double kMaxFrameRateHz = 1e6;    ///< 1 MHz (METIS: 1 kHz).
inline constexpr double kMaxLambdaOverD = 1000.0; ///< Modulation radius, samples per lambda/D.
inline constexpr int kMaxModulationPoints = 100000;
inline constexpr int kMaxFftSize = 65536;

/// Photon and detector noise (section `wfs.noise`).
struct NoiseOptions {
  /// false: noise-free frames (the interaction matrix is always computed noise-free).
  bool enabled = true;
  /// Guide-star magnitude in the WFS band (the seed's baseline 4.537).
  double magnitude = 4.537;
  /// Band-integrated zero point: photons/s/m^2 of a magnitude-0 star (K band, OOPAO: 1.9e9; physics.md s5).
  double zero_point_ph_s_m2 = 1.9e9;
  /// End-to-end throughput atmosphere x optics x detector QE (TIPTOP METIS: 0.9 x 0.25 x 0.7 = 0.1575).
  double throughput = 0.1575;
  /// Detector read noise, rms electrons per detector pixel and frame (TIPTOP METIS 0.3 e-).
  double read_noise_e = 0.3;
  /// Excess-noise factor: multiplies the photon-noise variance (F^2 of an avalanche detector; 1 = none;
  /// TIPTOP METIS 2.0).
  double excess_noise_factor = 2.0;
  /// Seed of the random numbers.
  int seed = 1234;

  template <class V>
  void visit_fields(V& v) {
    v.field("enabled", enabled, "Add photon and read noise to frames (false: noise-free).");
    v.field("magnitude", magnitude, "Guide-star magnitude in the WFS band.");
    v.field("zero_point_ph_s_m2", zero_point_ph_s_m2, "Band zero point: photons/s/m^2 for magnitude 0.");
    v.field("throughput", throughput, "End-to-end throughput (atmosphere, optics, detector QE).");
    v.field("read_noise_e", read_noise_e, "Read noise, rms e- per detector pixel per frame.");
    v.field("excess_noise_factor", excess_noise_factor, "Multiplies the photon-noise variance (1 = no excess noise).");
    v.field("seed", seed, "Seed of the noise random numbers.");
  }
  void validate(Problems& problems, const std::string& path) const {
    check_greater(problems, join_path(path, "zero_point_ph_s_m2"), zero_point_ph_s_m2, 0.0);
    // throughput 0 is a sensor without light: no signal to normalise, no valid subaperture.
    if (!(throughput > 0.0 && throughput <= 1.0))
      problems.add(join_path(path, "throughput"), value_text(throughput), "must be in (0, 1]");
    check_min(problems, join_path(path, "read_noise_e"), read_noise_e, 0.0);
    check_min(problems, join_path(path, "excess_noise_factor"), excess_noise_factor, 1.0);
    // A star of any brightness the noise model can carry: magnitude -30 (brighter than the Sun,
    // -26.7) to 50 (no photon in a year on the ELT); finiteness is checked for every key.
    check_range(problems, join_path(path, "magnitude"), magnitude, -30.0, 50.0);
  }
};

struct PyramidOptions {
  /// Subaperture grid. grid.valid_subaperture_threshold is used on the flat-wavefront pupil images:
  /// a detector pixel (one subaperture of one image) is valid when its flux is >= threshold x (incident
  /// photons per fully illuminated subaperture / 4); the valid subapertures are the union over the
  /// four images.
  geometry::WfsGridOptions grid;
  double wavelength_m = 2.2e-6;  ///< WFS wavelength (K band) [m].
  double frame_rate_hz = 1000.0; ///< Loop / frame rate [Hz].
  /// Diameter D that defines lambda/D for the modulation radius, the field stop and the sampling
  /// check: the ELT nominal diameter (not the grid span) [m].
  double lambda_over_d_diameter_m = 38.542;
  /// Nominal modulation radius [lambda/D] (METIS baseline 4).
  double modulation_radius_lambda_over_d = 4.0;
  /// Modulation points on the circle; -1 = automatic: 4 ceil(2 pi r / 4) (one point per lambda/D of
  /// circumference, a multiple of 4 so that the point set has the symmetry of the pyramid). 0 is invalid.
  int modulation_points = -1;
  /// Mis-modulation: the true radius is this factor times the nominal one (1 = perfect).
  double modulation_error_factor = 1.0;
  /// FFT size (pixels per side of the periodic computing grid); 0 = automatic (see pyramid_model.md).
  int fft_size = 0;
  /// Minimum focal-plane samples per lambda/D accepted (and used by the automatic FFT size).
  double min_samples_per_lambda_over_d = 2.0;
  FieldStop field_stop = FieldStop::kNone;
  /// Field-stop diameter (round) or side (square) [lambda/D].
  double field_stop_size_lambda_over_d = 0.0;
  /// Extra pupil-image shifts per face (prism angle errors) in pupil pixels: x1, y1, x2, y2, x3, y3,
  /// x4, y4 in the quadrant order of the signals (empty = none).
  std::vector<double> face_shifts_px = {};
  SignalType signal = SignalType::kSlopes;
  Normalisation normalisation = Normalisation::kMeanFlux;
  /// Threads of a PWFS frame (0 = all cores): min(threads, 4) frame workers propagate the
  /// modulation points, each FFT runs on threads / workers threads (pyramid_model.md).
  int n_threads = 0;
  NoiseOptions noise;

  template <class V>
  void visit_fields(V& v) {
    grid.visit_fields(v);
    v.field("wavelength_m", wavelength_m, "WFS wavelength [m].");
    v.field("frame_rate_hz", frame_rate_hz, "WFS frame rate [Hz].");
    v.field("lambda_over_d_diameter_m", lambda_over_d_diameter_m, "Diameter D defining lambda/D [m].");
    v.field("modulation_radius_lambda_over_d", modulation_radius_lambda_over_d, "Nominal modulation radius [lambda/D].");
    v.field("modulation_points", modulation_points, "Modulation points (-1 = automatic multiple of 4).");
    v.field("modulation_error_factor", modulation_error_factor, "True / nominal modulation radius (mis-modulation).");
    v.field("fft_size", fft_size, "FFT size in pixels (0 = automatic).");
    v.field("min_samples_per_lambda_over_d", min_samples_per_lambda_over_d, "Minimum focal-plane samples per lambda/D.");
    v.field("field_stop", field_stop, "Field stop: none, round or square.");
    v.field("field_stop_size_lambda_over_d", field_stop_size_lambda_over_d, "Field-stop diameter or side [lambda/D].");
    v.field("face_shifts_px", face_shifts_px, "Per-face pupil-image shifts x1,y1,...,x4,y4 [pupil pixels].");
    v.field("signal", signal, "Signals: slopes or full_frame.");
    v.field("normalisation", normalisation, "Normaliser: mean_flux (of the frame) or incident_flux (constant).");
    v.field("n_threads", n_threads, "Threads of a PWFS frame (0 = all cores): up to 4 workers, FFTs on the rest.");
    v.section("noise", noise, "Photon and detector noise.");
  }
  void validate(Problems& problems, const std::string& path) const;
};

/// Number of modulation points used: the option, or 4 ceil(2 pi r / 4) (>= 4) when automatic,
/// 1 when the radius is 0 and the number is automatic.
int resolved_modulation_points(const PyramidOptions& options);

}  // namespace srtc::wfs
