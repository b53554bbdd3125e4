// Calibration directories and CM files (srtc/io/calibration_files.hpp).
#include "srtc/io/calibration_files.hpp"

#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "srtc/core/error.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/core/shape.hpp"
#include "srtc/io/atomic_file.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/hdf5.hpp"

namespace srtc::io {
namespace fs = std::filesystem;
namespace {

std::string extension_of(const std::string& path) { return fs::path(path).extension().string(); }

/// The enumerations of the files: text in the file, enum in memory. An unknown text is an
/// IoError naming the file, the attribute and the values it may take.
calibration::CalibrationPupil calibration_pupil_text(const std::string& path, const std::string& text) {
  calibration::CalibrationPupil p{};
  if (!calibration::parse(text, p))
    throw IoError(expected_got(path + ": attribute calibration_pupil", "one of envelope, actual, table", "'" + text + "'"));
  return p;
}

fitting::FittingMode fitting_mode_text(const std::string& path, const std::string& text) {
  fitting::FittingMode m{};
  if (!fitting::parse(text, m))
    throw IoError(expected_got(path + ": attribute fitting_mode", "fast or exact", "'" + text + "'"));
  return m;
}

// Units of the matrices of a CM file (libsrtc/doc/conventions.md, section 3): signals are
// dimensionless (normalised intensities), modal coefficients are metres rms of OPD over the pupil
// (the basis is normalised to 1 m rms OPD), M4 commands metres of mirror surface.
constexpr const char* kUnitsS2m = "m";
constexpr const char* kUnitsS2mText = "modal coefficient [m rms OPD over the pupil] per signal unit (signals dimensionless)";
constexpr const char* kUnitsS2c = "m";
constexpr const char* kUnitsS2cText = "M4 command [m of mirror surface] per signal unit (signals dimensionless)";
constexpr const char* kUnitsM2c = "m/m";
constexpr const char* kUnitsM2cText = "M4 command [m of mirror surface] per modal coefficient [m rms OPD]";
constexpr const char* kUnitsDimensionless = "1";

/// What the signal description says, computed once for both formats.
struct SignalDescription {
  bool slopes = true;
  std::int64_t n_sub_side = 0;  ///< 0 when no mask is stored.
  std::int64_t n_subap = 0;     ///< valid subapertures
  std::int64_t n_signals = 0;
  std::string order, numbering, sx, sy, layout, normalisation, mode_order;
};

SignalDescription describe_signals(const std::string& path, const cm::CommandMatrix& cm, const CmFileContents& c) {
  SignalDescription d;
  if (c.signal != "slopes" && c.signal != "full_frame")
    throw InvalidArgument(expected_got("CM " + path + ": signal", "slopes or full_frame", "'" + c.signal + "'"));
  if (c.normalisation != "mean_flux" && c.normalisation != "incident_flux")
    throw InvalidArgument(
        expected_got("CM " + path + ": normalisation", "mean_flux or incident_flux", "'" + c.normalisation + "'"));
  if (c.n_petals < 0) throw InvalidArgument(expected_got("CM " + path + ": n_petals", ">= 0", std::to_string(c.n_petals)));
  d.slopes = c.signal == "slopes";
  const std::int64_t per_subap = d.slopes ? 2 : 4;  // Sx, Sy or I1..I4 per subaperture
  d.n_signals = cm.n_signals();
  if (d.n_signals % per_subap != 0)
    throw DimensionMismatch(expected_got("CM " + path + ": n_signals", "a multiple of " + std::to_string(per_subap) +
                                             " (" + c.signal + ")", std::to_string(d.n_signals)));
  d.n_subap = d.n_signals / per_subap;
  if (c.valid_subapertures) {
    const Eigen::MatrixXd& m = *c.valid_subapertures;
    if (m.rows() != m.cols() || m.rows() == 0)
      throw DimensionMismatch(expected_got("CM " + path + ": valid_subapertures", "a square n_sub x n_sub map",
                                           shape_text(m.rows(), m.cols())));
    std::int64_t count = 0;
    for (Eigen::Index i = 0; i < m.size(); ++i) {
      if (m(i) != 0.0 && m(i) != 1.0)
        throw InvalidArgument(expected_got("CM " + path + ": valid_subapertures value", "0 or 1", std::to_string(m(i))));
      count += m(i) == 1.0;
    }
    if (count != d.n_subap)
      throw DimensionMismatch(expected_got("CM " + path + ": valid subapertures", std::to_string(d.n_subap) + " (n_signals " +
                                               std::to_string(d.n_signals) + " / " + std::to_string(per_subap) + ")",
                                           std::to_string(count), "the mask must be the calibration's"));
    d.n_sub_side = m.rows();
  }
  if (c.reference) check_size("CM " + path + ": reference signals", c.reference->size(), d.n_signals);
  d.order = d.slopes ? "Sx of the NSUBAP valid subapertures, then Sy of the same subapertures"
                     : "I1, I2, I3, I4 blocks of the NSUBAP valid subapertures";
  d.numbering = "valid subapertures by increasing iy + NSUBSIDE * ix (column-major; numpy: np.flatnonzero(mask.T))";
  d.sx = d.slopes ? "Sx = (I1 - I2 + I4 - I3) / norm - REFSIG" : "Ik / norm - REFSIG";
  d.sy = d.slopes ? "Sy = (I1 + I2 - I3 - I4) / norm - REFSIG" : "Ik / norm - REFSIG";
  d.layout = "2 NSUBSIDE x 2 NSUBSIDE frame f[iy, ix] (y up), n = NSUBSIDE: I1 = f[n:, n:], I2 = f[n:, :n], "
             "I3 = f[:n, :n], I4 = f[:n, n:]";
  d.normalisation = c.normalisation == "mean_flux"
                        ? "mean_flux: norm = sum of I1..I4 over the valid subapertures / NSUBAP"
                        : "incident_flux: norm = incident photons per subaperture (not stored)";
  d.mode_order = c.n_petals > 0 ? "petal pistons 0.." + std::to_string(c.n_petals - 1) + ", tip " +
                                      std::to_string(c.n_petals) + ", tilt " + std::to_string(c.n_petals + 1) +
                                      ", then KL modes by decreasing variance"
                                : "tip 0, tilt 1, then KL modes by decreasing variance";
  return d;
}

void cm_attributes(Hdf5Writer& w, const cm::CommandMatrix& cm) {
  w.set_attribute("/", "kind", std::string(cm::to_string(cm.kind)));
  w.set_attribute("/", "rotation_deg", cm.rotation_deg);
  w.set_attribute("/", "shift_x_m", cm.misregistration.shift_x_m);
  w.set_attribute("/", "shift_y_m", cm.misregistration.shift_y_m);
  w.set_attribute("/", "misregistration_rotation_deg", cm.misregistration.rotation_deg);
  w.set_attribute("/", "magnification_x", cm.misregistration.magnification_x);
  w.set_attribute("/", "magnification_y", cm.misregistration.magnification_y);
  w.set_attribute("/", "alpha", cm.alpha);
  w.set_attribute("/", "alpha_f", cm.alpha_f);
  w.set_attribute("/", "n_modes", static_cast<std::int64_t>(cm.n_modes));
  w.set_attribute("/", "fitting_mode", std::string(fitting::to_string(cm.fitting_mode)));
  w.set_attribute("/", "calibration_pupil", std::string(calibration::to_string(cm.calibration_pupil)));
  w.set_attribute("/", "calibration_hash", cm.config_hash);
  if (!cm.table_hash.empty()) {
    w.set_attribute("/", "table_hash", cm.table_hash);
    w.set_attribute("/", "table_lo_deg", cm.table_lo_deg);
    w.set_attribute("/", "table_hi_deg", cm.table_hi_deg);
    w.set_attribute("/", "table_weight", cm.table_weight);
    w.set_attribute("/", "table_domain_deg", cm.table_domain_deg);
    w.set_attribute("/", "table_mirrored", static_cast<std::int64_t>(cm.table_mirrored));
  }
}

FitsHeader cm_header(const cm::CommandMatrix& cm, const Provenance& provenance) {
  FitsHeader h = provenance_header(provenance);
  h.set("CMKIND", std::string(cm::to_string(cm.kind)), "modal: rows = modes (s2m); zonal: rows = actuators (s2c)");
  h.set("ROTATION", cm.rotation_deg, "[deg] pupil rotation, counter-clockwise");
  h.set("SHIFTX", cm.misregistration.shift_x_m, "[m] M4 shift along x (pupil plane)");
  h.set("SHIFTY", cm.misregistration.shift_y_m, "[m] M4 shift along y (pupil plane)");
  h.set("MISROT", cm.misregistration.rotation_deg, "[deg] M4 mis-registration rotation");
  h.set("MAGX", cm.misregistration.magnification_x, "M4 magnification along x");
  h.set("MAGY", cm.misregistration.magnification_y, "M4 magnification along y");
  h.set("ALPHA", cm.alpha, "reconstructor regularisation factor");
  h.set("ALPHAF", cm.alpha_f, "fitting regularisation factor");
  h.set("NMODES", cm.n_modes, "number of controlled modes");
  h.set("CALHASH", cm.config_hash, "calibration_hash: hash of the sections of the calibration");
  h.set("SRTCVER", cm.srtc_version, "srtc version that computed the CM");
  h.set("FITMODE", std::string(fitting::to_string(cm.fitting_mode)), "fast or exact mis-registration fitting");
  h.set("CALPUPIL", std::string(calibration::to_string(cm.calibration_pupil)), "pupil of the interaction matrix");
  if (!cm.table_hash.empty()) {
    h.set("TBLHASH", cm.table_hash, "angle table the reconstructor was interpolated from");
    h.set("TBLLO", cm.table_lo_deg, "[deg] lower bracketing table entry (domain angle)");
    h.set("TBLHI", cm.table_hi_deg, "[deg] upper bracketing table entry (domain angle)");
    h.set("TBLW", cm.table_weight, "IM = (1 - TBLW) E(TBLLO) + TBLW E(TBLHI)");
    h.set("TBLDOM", cm.table_domain_deg, "[deg] CM angle mapped into the table domain");
    h.set("TBLMIR", static_cast<int>(cm.table_mirrored), "1: mirrored entries (y -> -y) were used");
  }
  return h;
}

/// The checks of a calibration read from path that its shapes alone (Calibration::check) do
/// not make: every attribute in its range, every enumeration known, the optional datasets of
/// the same sizes as the matrices (libsrtc/doc/file_formats.md, "Calibration directory").
void check_read_calibration(const std::string& path, const cm::Calibration& c, const CalibrationExtras* extras) {
  Problems p;
  const auto finite_at_least = [&](const char* key, double v, double lo, bool strict) {
    if (!std::isfinite(v) || (strict ? !(v > lo) : !(v >= lo)))
      p.add(key, value_text(v), std::string("must be finite and ") + (strict ? "> " : ">= ") + value_text(lo));
  };
  finite_at_least("alpha", c.alpha, 0.0, false);
  finite_at_least("alpha_f", c.fitting.alpha_f, 0.0, false);
  finite_at_least("scale_s", c.fitting.scale_s, 0.0, true);
  finite_at_least("rcond_g", c.fitting.rcond, 0.0, false);
  finite_at_least("pupil_grid_pixel_m", c.pupil_grid.pixel_m, 0.0, true);
  if (c.pupil_grid.n < 1) p.add("pupil_grid_n", std::to_string(c.pupil_grid.n), "must be >= 1");
  if (!(std::abs(c.calibration_rotation_deg) <= 360.0))
    p.add("calibration_rotation_deg", value_text(c.calibration_rotation_deg), "must be finite, in [-360, 360]");
  if (c.n_signals() == 0 || c.n_vdm() == 0 || c.n_modes() == 0 || c.n_act() == 0)
    p.add("s2v / m2c", shape_text(c.n_vdm(), c.n_signals()) + " / " + shape_text(c.n_act(), c.n_modes()), "must not be empty");
  if (c.fitting.penalty.size() != c.n_modes())
    p.add("penalty", std::to_string(c.fitting.penalty.size()) + " values",
          "must hold one value per mode (" + std::to_string(c.n_modes()) + ")");
  else if ((c.fitting.penalty.array() < 0).any())
    p.add("penalty", "a negative value", "the penalty alpha_f s / lambda must be >= 0");
  if (c.lambda.size() == c.n_modes() && !(c.lambda.array() >= 0).all())
    p.add("lambda", "a negative value", "modal variances must be >= 0");
  if (extras) {
    const auto& e = *extras;
    if (e.v2s && (e.v2s->rows() != c.n_signals() || e.v2s->cols() != c.n_vdm()))
      p.add("v2s", shape_text(e.v2s->rows(), e.v2s->cols()), "must be " + shape_text(c.n_signals(), c.n_vdm()) + " (n_signals x n_vdm of s2v)");
    if (e.reference && e.reference->size() != c.n_signals())
      p.add("reference", std::to_string(e.reference->size()) + " values",
            "must hold one value per signal (" + std::to_string(c.n_signals()) + ")");
    if (e.vdm_kept) {
      const auto& k = *e.vdm_kept;
      if (static_cast<Eigen::Index>(k.size()) != c.n_vdm())
        p.add("vdm_kept", std::to_string(k.size()) + " indices", "must hold one index per VDM actuator of s2v (" +
                                                                   std::to_string(c.n_vdm()) + ")");
      for (std::size_t i = 0; i < k.size(); ++i)
        if (k[i] < 0 || (i > 0 && k[i] <= k[i - 1])) {
          p.add("vdm_kept[" + std::to_string(i) + "]", std::to_string(k[i]), "indices must be >= 0 and increasing");
          break;
        }
    }
    if (e.valid_subapertures) {
      const Eigen::MatrixXd& m = *e.valid_subapertures;
      const bool binary = ((m.array() == 0.0) || (m.array() == 1.0)).all();
      const Eigen::Index count = static_cast<Eigen::Index>((m.array() == 1.0).count());
      if (m.rows() != m.cols() || m.size() == 0 || !binary)
        p.add("valid_subapertures", shape_text(m.rows(), m.cols()) + (binary ? "" : ", values other than 0 and 1"),
              "must be a square 0/1 map");
      else if (2 * count != c.n_signals() && 4 * count != c.n_signals())
        p.add("valid_subapertures", std::to_string(count) + " valid",
              "2 (slopes) or 4 (full frame) signals per valid subaperture must give the " + std::to_string(c.n_signals()) +
                  " signals of s2v");
    }
    if (e.table) {
      const auto& t = *e.table;
      for (std::size_t i = 0; i < t.angles_deg.size(); ++i)
        if (!std::isfinite(t.angles_deg[i]) || (i > 0 && !(t.angles_deg[i] > t.angles_deg[i - 1]))) {
          p.add("table_angles_deg[" + std::to_string(i) + "]", value_text(t.angles_deg[i]), "must be finite and increasing");
          break;
        }
      if (!(t.period_deg > 0.0 && t.period_deg <= 360.0))
        p.add("table_period_deg", value_text(t.period_deg), "must be in (0, 360]");
      if (!(t.step_deg > 0.0 && t.step_deg <= 360.0)) p.add("table_step_deg", value_text(t.step_deg), "must be in (0, 360]");
      if (t.signal != "slopes" && t.signal != "full_frame")
        p.add("table_signal", "'" + t.signal + "'", "must be slopes or full_frame");
      if (t.vdm_n_side < 1) p.add("table_vdm_n_side", std::to_string(t.vdm_n_side), "must be >= 1");
      const long long n_grid = static_cast<long long>(t.vdm_n_side) * t.vdm_n_side;
      for (std::size_t i = 0; i < t.vdm_grid_indices.size(); ++i)
        if (t.vdm_grid_indices[i] < 0 || t.vdm_grid_indices[i] >= n_grid) {
          p.add("vdm_grid_indices[" + std::to_string(i) + "]", std::to_string(t.vdm_grid_indices[i]),
                "must be in [0, table_vdm_n_side^2 = " + std::to_string(n_grid) + ")");
          break;
        }
      if (t.hash.empty()) p.add("table_hash", "''", "must not be empty");
    }
  }
  if (!p.empty()) throw IoError(path + ": invalid calibration:\n" + p.to_string());
}

/// What read_cm checks beyond the readers' types and finiteness: the CM's shape against its own
/// keywords, and every number in its range.
void check_read_cm(const std::string& path, const cm::CommandMatrix& cm) {
  Problems p;
  if (cm.data.size() == 0) p.add("CM", shape_text(cm.data.rows(), cm.data.cols()), "must not be empty");
  if (!cm.data.allFinite()) p.add("CM", "a NaN or Inf", "every coefficient must be finite");
  if (cm.n_modes < 1) p.add("n_modes", std::to_string(cm.n_modes), "must be >= 1");
  if (cm.kind == cm::CmKind::kModal && cm.data.rows() != cm.n_modes)
    p.add("CM rows", std::to_string(cm.data.rows()), "a modal CM has one row per mode (n_modes " + std::to_string(cm.n_modes) + ")");
  const auto finite = [&](const char* key, double v) {
    if (!std::isfinite(v)) p.add(key, value_text(v), "must be finite");
  };
  if (!(std::abs(cm.rotation_deg) <= 360.0)) p.add("rotation_deg", value_text(cm.rotation_deg), "must be finite, in [-360, 360]");
  finite("shift_x_m", cm.misregistration.shift_x_m);
  finite("shift_y_m", cm.misregistration.shift_y_m);
  finite("misregistration_rotation_deg", cm.misregistration.rotation_deg);
  if (!(cm.misregistration.magnification_x > 0.0) || !std::isfinite(cm.misregistration.magnification_x))
    p.add("magnification_x", value_text(cm.misregistration.magnification_x), "must be finite and > 0");
  if (!(cm.misregistration.magnification_y > 0.0) || !std::isfinite(cm.misregistration.magnification_y))
    p.add("magnification_y", value_text(cm.misregistration.magnification_y), "must be finite and > 0");
  if (!(cm.alpha >= 0.0) || !std::isfinite(cm.alpha)) p.add("alpha", value_text(cm.alpha), "must be finite and >= 0");
  if (!(cm.alpha_f >= 0.0) || !std::isfinite(cm.alpha_f)) p.add("alpha_f", value_text(cm.alpha_f), "must be finite and >= 0");
  if (cm.config_hash.empty()) p.add("calibration_hash", "''", "must name the calibration the CM was made from");
  if (!p.empty()) throw IoError(path + ": invalid CM file:\n" + p.to_string());
}

}  // namespace

std::string calibration_hash(const Config& config) {
  // The per-CM choices of the fitting section (how `srtc cm` treats mis-registration, the
  // projector's sparsity, the petal correction) do not enter calibration.h5: hashed at their
  // defaults so that changing them needs no new calibration.
  Config c = config;
  const fitting::FittingOptions defaults;
  c.fitting.misregistration_mode = defaults.misregistration_mode;
  c.fitting.projector_drop_tolerance = defaults.projector_drop_tolerance;
  c.fitting.petal_correction = defaults.petal_correction;
  // The atmosphere enters a calibration through its statistics (r0, L0, the profile: the MMSE
  // prior), never through its random draw: a validation with another atmosphere seed uses the
  // same calibration and CMs.
  c.atmosphere.seed = atmos::AtmosphereOptions{}.seed;
  return section_hash(c, {"pupil", "wfs", "vdm", "m4", "reconstruction", "basis", "calibration", "fitting", "atmosphere"});
}

cm::AngleTable angle_table(const std::string& dir, const cm::Calibration& cal, const CalibrationExtras& extras) {
  const std::string path = (fs::path(dir) / kCalibrationFile).string();
  if (!extras.table || !extras.valid_subapertures)
    throw IoError(expected_got(path, "an angle-table calibration (srtc calibrate --angle-table)",
                               "calibration pupil '" + std::string(calibration::to_string(cal.calibration_pupil)) + "' without a table"));
  const auto& t = *extras.table;
  cm::AngleTable out;
  out.angles_deg = t.angles_deg;
  out.symmetry.period_deg = t.period_deg;
  out.symmetry.mirror = t.mirror;
  out.symmetry.message = t.symmetry_message;
  out.prior_inverse = t.prior_inverse;
  out.alpha = cal.alpha;
  out.hash = t.hash;
  wfs::SignalType signal = wfs::SignalType::kSlopes;
  if (!wfs::parse(t.signal, signal)) throw IoError(path + ": unknown table_signal '" + t.signal + "'");
  if (t.mirror) {
    try {
      out.mirror = calibration::make_mirror_map(extras.valid_subapertures->array() > 0.5, signal, t.vdm_grid_indices,
                                                t.vdm_n_side);
    } catch (const Error& e) {
      throw IoError(path + ": angle table marked mirror-symmetric but " + e.what());
    }
  }
  return out;
}

std::string stored_section_hash(const Hdf5Reader& reader, const std::string& attribute) {
  if (reader.has_attribute("/", attribute)) return reader.string_attribute("/", attribute);
  return reader.provenance().config_hash;
}

std::string table_entry_path(const std::string& dir, double angle_deg) {
  char name[64];
  std::snprintf(name, sizeof name, "entry_%09.5f.h5", angle_deg);
  return (fs::path(dir) / "table" / name).string();
}

void write_table_entry(const std::string& dir, const calibration::TableEntry& e, const std::string& table_hash,
                       const Provenance& provenance) {
  if (!e.v2s.allFinite() || !e.noise_variance.allFinite() || !e.reference.allFinite())
    throw NumericalError("table entry at " + value_text(e.angle_deg) + " deg: a NaN or Inf in v2s, noise or reference");
  const std::string path = table_entry_path(dir, e.angle_deg);
  std::error_code ec;
  fs::create_directories(fs::path(path).parent_path(), ec);
  if (ec) throw IoError("cannot create table folder " + fs::path(path).parent_path().string() + ": " + ec.message());
  Hdf5Writer w(path);
  w.write("v2s", e.v2s);
  w.write("noise_variance", e.noise_variance);
  w.write("reference", e.reference);
  w.set_provenance(provenance);
  w.set_attribute("/", "table_hash", table_hash);
  w.set_attribute("/", "angle_deg", e.angle_deg);
  w.set_attribute("/", "im_method", e.report.method);
  w.set_attribute("/", "time_s", e.report.wall_time_s);
  w.commit();
}

bool table_entry_done(const std::string& dir, double angle_deg, const std::string& table_hash) {
  const std::string path = table_entry_path(dir, angle_deg);
  if (!fs::exists(path)) return false;
  try {
    Hdf5Reader r(path);
    return r.string_attribute("/", "table_hash") == table_hash &&
           std::abs(r.double_attribute("/", "angle_deg") - angle_deg) < 1e-9 && r.has("v2s") &&
           r.has("noise_variance") && r.has("reference");
  } catch (const Error&) {
    return false;  // unreadable (an interrupted write is never renamed into place, but be safe)
  }
}

calibration::TableEntry read_table_entry(const std::string& dir, double angle_deg, const std::string& table_hash) {
  const std::string path = table_entry_path(dir, angle_deg);
  if (!fs::exists(path))
    throw IoError(expected_got("angle table entry " + path, "a file", "none",
                               "rerun srtc calibrate with the same --angle-table: it resumes and builds the missing entries"));
  Hdf5Reader r(path);
  const std::string h = r.string_attribute("/", "table_hash");
  if (h != table_hash) throw IoError(expected_got(path + " table_hash", table_hash, h, "the entry belongs to another table"));
  calibration::TableEntry e;
  e.angle_deg = r.double_attribute("/", "angle_deg");
  if (std::abs(e.angle_deg - angle_deg) > 1e-9)
    throw IoError(expected_got(path + " angle_deg", value_text(angle_deg), value_text(e.angle_deg)));
  e.v2s = r.read_matrix_f32("v2s");
  e.noise_variance = r.read_vector("noise_variance");
  e.reference = r.read_vector("reference");
  if (e.noise_variance.size() != e.v2s.rows() || e.reference.size() != e.v2s.rows())
    throw IoError(path + ": noise_variance / reference sizes differ from the v2s rows");
  if (!e.v2s.allFinite() || !e.noise_variance.allFinite() || !e.reference.allFinite())
    throw IoError(path + ": a NaN or Inf in v2s, noise_variance or reference");
  if (!(e.noise_variance.array() > 0).all()) throw IoError(path + ": a noise variance <= 0");
  e.report.method = r.string_attribute("/", "im_method");
  return e;
}

std::string m2c_fits_path(const std::string& cm_fits_path) {
  const fs::path p(cm_fits_path);
  return (p.parent_path() / (p.stem().string() + "_m2c.fits")).string();
}

void write_calibration(const std::string& dir, const cm::Calibration& c, const Provenance& provenance,
                       const CalibrationExtras& extras) {
  c.check();
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw IoError("cannot create calibration directory " + dir + ": " + ec.message());
  Hdf5Writer w((fs::path(dir) / kCalibrationFile).string());
  w.set_attribute("/", "calibration_hash", c.config_hash);
  w.write("s2v", c.s2v);
  w.write("m2c", c.m2c);
  w.write("lambda", c.lambda);
  w.write("v2p", c.v2p);
  w.write("q", c.fitting.q);
  w.write("penalty", c.fitting.penalty);
  if (extras.v2s) w.write("v2s", *extras.v2s);
  if (extras.vdm_kept) w.write("vdm_kept", *extras.vdm_kept);
  if (extras.valid_subapertures) w.write("valid_subapertures", *extras.valid_subapertures);
  if (extras.reference) w.write("reference", *extras.reference);
  if (extras.table) {
    const auto& t = *extras.table;
    w.write("table_angles_deg", Eigen::VectorXd(Eigen::Map<const Eigen::VectorXd>(t.angles_deg.data(), t.angles_deg.size())));
    w.write("prior_inverse", t.prior_inverse);
    w.write("vdm_grid_indices", t.vdm_grid_indices);
    w.set_attribute("/", "table_vdm_n_side", static_cast<std::int64_t>(t.vdm_n_side));
    w.set_attribute("/", "table_signal", t.signal);
    w.set_attribute("/", "table_period_deg", t.period_deg);
    w.set_attribute("/", "table_mirror", static_cast<std::int64_t>(t.mirror));
    w.set_attribute("/", "table_step_deg", t.step_deg);
    w.set_attribute("/", "table_hash", t.hash);
    w.set_attribute("/", "table_symmetry", t.symmetry_message);
    w.set_attribute("/", "table_im_periodic_relative", t.im_periodic_relative);
    w.set_attribute("/", "table_im_mirror_relative", t.im_mirror_relative);
  }
  w.set_provenance(provenance);
  w.set_attribute("/", "alpha", c.alpha);
  w.set_attribute("/", "alpha_f", c.fitting.alpha_f);
  w.set_attribute("/", "scale_s", c.fitting.scale_s);
  w.set_attribute("/", "rcond_g", c.fitting.rcond);
  w.set_attribute("/", "calibration_pupil", std::string(calibration::to_string(c.calibration_pupil)));
  w.set_attribute("/", "calibration_rotation_deg", c.calibration_rotation_deg);
  w.set_attribute("/", "pupil_grid_n", static_cast<std::int64_t>(c.pupil_grid.n));
  w.set_attribute("/", "pupil_grid_pixel_m", c.pupil_grid.pixel_m);
  w.commit();
}

calibration::CalibrationPupil calibration_pupil_of(const std::string& dir) {
  const std::string path = (fs::path(dir) / kCalibrationFile).string();
  if (!fs::exists(path))
    throw IoError(expected_got("calibration directory " + dir, std::string("a file ") + kCalibrationFile, "no such file",
                               "run `srtc calibrate CONFIG --out " + dir + "` first"));
  return calibration_pupil_text(path, Hdf5Reader(path).string_attribute("/", "calibration_pupil"));
}

CalibrationFile read_calibration(const std::string& dir, CalibrationParts parts) {
  const std::string path = (fs::path(dir) / kCalibrationFile).string();
  if (!fs::exists(path))
    throw IoError(expected_got("calibration directory " + dir, std::string("a file ") + kCalibrationFile,
                               "no such file", "run `srtc calibrate CONFIG --out " + dir + "` first"));
  Hdf5Reader r(path);
  CalibrationFile out;
  cm::Calibration& c = out.calibration;
  c.s2v = r.read_matrix("s2v");
  c.m2c = r.read_matrix("m2c");
  c.lambda = r.read_vector("lambda");
  c.v2p = r.read_sparse("v2p");
  c.fitting.q = r.read_matrix_f32("q", c.m2c.cols(), c.m2c.rows());
  c.fitting.penalty = r.read_vector("penalty");
  c.alpha = r.double_attribute("/", "alpha");
  c.fitting.alpha_f = r.double_attribute("/", "alpha_f");
  c.fitting.scale_s = r.double_attribute("/", "scale_s");
  c.fitting.rcond = r.double_attribute("/", "rcond_g");
  c.calibration_pupil = calibration_pupil_text(path, r.string_attribute("/", "calibration_pupil"));
  c.calibration_rotation_deg = r.double_attribute("/", "calibration_rotation_deg");
  c.pupil_grid.n = static_cast<int>(r.int_attribute("/", "pupil_grid_n"));
  c.pupil_grid.pixel_m = r.double_attribute("/", "pupil_grid_pixel_m");
  out.provenance = r.provenance();
  c.config_hash = stored_section_hash(r, "calibration_hash");
  const bool read_extras = parts != CalibrationParts::kCalibration;
  if (read_extras) {
    CalibrationExtras* extras = &out.extras;
    if (parts == CalibrationParts::kAll && r.has("v2s")) extras->v2s = r.read_matrix("v2s");
    if (r.has("vdm_kept")) {
      const Eigen::VectorXi k = r.read_vector_int("vdm_kept");
      extras->vdm_kept = std::vector<int>(k.data(), k.data() + k.size());
    }
    if (r.has("valid_subapertures")) extras->valid_subapertures = r.read_matrix("valid_subapertures");
    if (r.has("reference")) extras->reference = r.read_vector("reference");
    if (r.has("table_angles_deg")) {
      CalibrationExtras::Table t;
      const Eigen::VectorXd a = r.read_vector("table_angles_deg");
      t.angles_deg.assign(a.data(), a.data() + a.size());
      t.prior_inverse = r.read_matrix("prior_inverse");
      const Eigen::VectorXi g = r.read_vector_int("vdm_grid_indices");
      t.vdm_grid_indices.assign(g.data(), g.data() + g.size());
      t.vdm_n_side = static_cast<int>(r.int_attribute("/", "table_vdm_n_side"));
      t.signal = r.string_attribute("/", "table_signal");
      t.period_deg = r.double_attribute("/", "table_period_deg");
      t.mirror = r.int_attribute("/", "table_mirror") != 0;
      t.step_deg = r.double_attribute("/", "table_step_deg");
      t.hash = r.string_attribute("/", "table_hash");
      t.symmetry_message = r.string_attribute("/", "table_symmetry");
      t.im_periodic_relative = r.double_attribute("/", "table_im_periodic_relative");
      t.im_mirror_relative = r.double_attribute("/", "table_im_mirror_relative");
      if (t.prior_inverse.rows() != c.n_vdm() || t.prior_inverse.cols() != c.n_vdm() ||
          static_cast<Eigen::Index>(t.vdm_grid_indices.size()) != c.n_vdm() || t.angles_deg.empty() ||
          !t.prior_inverse.allFinite())
        throw IoError(path + ": inconsistent angle table: prior_inverse " + std::to_string(t.prior_inverse.rows()) + " x " +
                      std::to_string(t.prior_inverse.cols()) + ", vdm_grid_indices " +
                      std::to_string(t.vdm_grid_indices.size()) + ", expected n_vdm " + std::to_string(c.n_vdm()) +
                      " and finite values");
      extras->table = std::move(t);
    }
  }
  try {
    c.check();
  } catch (const DimensionMismatch& e) {
    throw IoError(path + ": inconsistent calibration: " + e.what());
  }
  check_read_calibration(path, c, read_extras ? &out.extras : nullptr);
  return out;
}

void write_cm(const std::string& path, const cm::CommandMatrix& cm, const Eigen::MatrixXd& m2c,
              const Provenance& provenance, const CmFileContents& contents) {
  const std::string ext = extension_of(path);
  if (m2c.cols() != cm.n_modes)
    throw DimensionMismatch(expected_got("write_cm m2c", "n_act x " + std::to_string(cm.n_modes),
                                         shape_text(m2c.rows(), m2c.cols())));
  const bool modal = cm.kind == cm::CmKind::kModal;
  // Never a CM of NaNs on disk: a non-finite coefficient is a failed computation.
  if (!cm.data.allFinite() || !m2c.allFinite())
    throw NumericalError("CM " + path + ": a NaN or Inf in the " + std::string(cm.data.allFinite() ? "m2c" : "CM") +
                         "; nothing written (check the calibration's matrices: srtc inspect)");
  if (ext != ".h5" && ext != ".fits")
    throw IoError(expected_got("CM output " + path, "a .fits or .h5 extension", "'" + ext + "'",
                               "name the file FILE.fits or FILE.h5"));
  const SignalDescription d = describe_signals(path, cm, contents);
  const Eigen::MatrixXf m2c_f = m2c.cast<float>();
  if (ext == ".h5") {
    Hdf5Writer w(path);
    const std::string cm_name = modal ? "s2m" : "s2c";
    w.write(cm_name, cm.data);
    w.set_attribute(cm_name, "units", modal ? kUnitsS2m : kUnitsS2c);
    w.set_attribute(cm_name, "units_description", modal ? kUnitsS2mText : kUnitsS2cText);
    w.write("m2c", m2c_f);
    w.set_attribute("m2c", "units", kUnitsM2c);
    w.set_attribute("m2c", "units_description", kUnitsM2cText);
    if (contents.valid_subapertures) {
      w.write("valid_subapertures", *contents.valid_subapertures);
      w.set_attribute("valid_subapertures", "units", kUnitsDimensionless);
      w.set_attribute("valid_subapertures", "units_description", "1 = valid; map(iy, ix), numpy mask[iy, ix] (y up)");
    }
    if (contents.reference) {
      w.write("reference_signals", *contents.reference);
      w.set_attribute("reference_signals", "units", kUnitsDimensionless);
      w.set_attribute("reference_signals", "units_description",
                      "flat-wavefront signals, subtracted from the measured ones, in signal_order");
    }
    w.set_provenance(provenance);
    cm_attributes(w, cm);
    w.set_attribute("/", "n_subapertures", d.n_subap);
    if (d.n_sub_side > 0) w.set_attribute("/", "n_subapertures_side", d.n_sub_side);
    w.set_attribute("/", "n_signals", d.n_signals);
    w.set_attribute("/", "signal", contents.signal);
    w.set_attribute("/", "signal_order", d.order);
    w.set_attribute("/", "subaperture_numbering", d.numbering);
    w.set_attribute("/", "signal_formula_x", d.sx);
    w.set_attribute("/", "signal_formula_y", d.sy);
    w.set_attribute("/", "detector_layout", d.layout);
    w.set_attribute("/", "normalisation", d.normalisation);
    w.set_attribute("/", "n_petals", static_cast<std::int64_t>(contents.n_petals));
    w.set_attribute("/", "mode_order", d.mode_order);
    w.commit();
  } else {
    FitsHeader h = cm_header(cm, provenance);
    h.set("NSUBAP", d.n_subap, "valid subapertures");
    if (d.n_sub_side > 0) h.set("NSUBSIDE", d.n_sub_side, "subapertures per side of the grid");
    h.set("NSLOPES", d.n_signals, "signals (NAXIS1 of the CM): 2 NSUBAP slopes");
    h.set("SIGTYPE", contents.signal, "slopes or full_frame");
    h.set("SIGORDER", d.order, "order of the signal vector");
    h.set("SUBAPNUM", d.numbering, "subaperture numbering");
    h.set("SXFORM", d.sx, "x signal from the four pupil images");
    h.set("SYFORM", d.sy, "y signal from the four pupil images");
    h.set("DETLAYOU", d.layout, "pupil images I1..I4 on the detector frame");
    h.set("NORMALIS", d.normalisation, "normaliser norm of the signals");
    h.set("NPETALS", static_cast<std::int64_t>(contents.n_petals), "petal pistons at the head of the basis");
    h.set("MODEORD", d.mode_order, "order of the modes (rows of s2m, columns of m2c)");
    FitsHeader m2c_header = h;
    m2c_header.set("BUNIT", kUnitsM2c, kUnitsM2cText);
    h.set("BUNIT", modal ? kUnitsS2m : kUnitsS2c, modal ? kUnitsS2mText : kUnitsS2cText);
    const std::string m2c_path = m2c_fits_path(path);
    h.set("M2CFILE", fs::path(m2c_path).filename().string(), "m2c of this CM (same folder)");
    h.set("M2CHASH", float32_data_hash(m2c_f), "FNV-1a 64 of the m2c data bytes (big-endian float32)");
    std::vector<FitsImageExtension> ext_hdus;
    if (contents.valid_subapertures) {
      FitsImageExtension e{"VALIDSUB", *contents.valid_subapertures, FitsPixel::kFloat64, {}};
      e.header.set("BUNIT", kUnitsDimensionless, "1 = valid subaperture; NAXIS1 = x, NAXIS2 = y");
      ext_hdus.push_back(std::move(e));
    }
    if (contents.reference) {
      FitsImageExtension e{"REFSIG", Eigen::MatrixXd(contents.reference->transpose()), FitsPixel::kFloat64, {}};
      e.header.set("BUNIT", kUnitsDimensionless, "reference signals (1 x NSLOPES), subtracted");
      ext_hdus.push_back(std::move(e));
    }
    // The m2c first: a CM on disk always has the m2c it names; one group: a failure of either
    // leaves both previous files.
    CommitGroup both;
    write_fits_image(m2c_path, m2c_f, m2c_header);
    write_fits_image(path, cm.data, h, ext_hdus);
    both.commit();
  }
}

std::string float32_data_hash(const Eigen::MatrixXf& m) {
  constexpr std::uint64_t kOffsetBasis = 0xcbf29ce484222325ULL;  // FNV-1a 64 parameters
  constexpr std::uint64_t kPrime = 0x100000001b3ULL;
  std::uint64_t h = kOffsetBasis;
  for (Eigen::Index i = 0; i < m.rows(); ++i)
    for (Eigen::Index j = 0; j < m.cols(); ++j) {
      const std::uint32_t bits = std::bit_cast<std::uint32_t>(m(i, j));
      for (int shift = 24; shift >= 0; shift -= 8) {  // big-endian, as in FITS
        h ^= (bits >> shift) & 0xffu;
        h *= kPrime;
      }
    }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

cm::CommandMatrix read_cm(const std::string& path) {
  cm::CommandMatrix cm;
  const std::string ext = extension_of(path);
  if (ext == ".h5") {
    Hdf5Reader r(path);
    std::string kind = r.string_attribute("/", "kind");
    if (!cm::parse(kind, cm.kind)) throw IoError(path + ": unknown CM kind '" + kind + "'");
    cm.data = r.read_matrix_f32(cm.kind == cm::CmKind::kModal ? "s2m" : "s2c");
    cm.rotation_deg = r.double_attribute("/", "rotation_deg");
    cm.misregistration.shift_x_m = r.double_attribute("/", "shift_x_m");
    cm.misregistration.shift_y_m = r.double_attribute("/", "shift_y_m");
    cm.misregistration.rotation_deg = r.double_attribute("/", "misregistration_rotation_deg");
    cm.misregistration.magnification_x = r.double_attribute("/", "magnification_x");
    cm.misregistration.magnification_y = r.double_attribute("/", "magnification_y");
    cm.alpha = r.double_attribute("/", "alpha");
    cm.alpha_f = r.double_attribute("/", "alpha_f");
    cm.n_modes = static_cast<int>(r.int_attribute("/", "n_modes"));
    cm.fitting_mode = fitting_mode_text(path, r.string_attribute("/", "fitting_mode"));
    cm.calibration_pupil = calibration_pupil_text(path, r.string_attribute("/", "calibration_pupil"));
    if (r.has_attribute("/", "table_hash")) {
      cm.table_hash = r.string_attribute("/", "table_hash");
      cm.table_lo_deg = r.double_attribute("/", "table_lo_deg");
      cm.table_hi_deg = r.double_attribute("/", "table_hi_deg");
      cm.table_weight = r.double_attribute("/", "table_weight");
      cm.table_domain_deg = r.double_attribute("/", "table_domain_deg");
      cm.table_mirrored = r.int_attribute("/", "table_mirrored") != 0;
    }
    const Provenance p = r.provenance();
    // calibration_hash since the two hashes were separated; before, config_hash held it.
    cm.config_hash = r.has_attribute("/", "calibration_hash") ? r.string_attribute("/", "calibration_hash") : p.config_hash;
    cm.srtc_version = p.srtc_version;
  } else if (ext == ".fits") {
    const FitsImage img = read_fits_matrix(path);
    const FitsHeader& h = img.header;
    cm.data = img.data.cast<float>();
    if (!cm::parse(h.get_string("CMKIND"), cm.kind)) throw IoError(path + ": unknown CMKIND");
    cm.rotation_deg = h.get_double("ROTATION");
    cm.misregistration.shift_x_m = h.get_double("SHIFTX");
    cm.misregistration.shift_y_m = h.get_double("SHIFTY");
    cm.misregistration.rotation_deg = h.get_double("MISROT");
    cm.misregistration.magnification_x = h.get_double("MAGX");
    cm.misregistration.magnification_y = h.get_double("MAGY");
    cm.alpha = h.get_double("ALPHA");
    cm.alpha_f = h.get_double("ALPHAF");
    cm.n_modes = static_cast<int>(h.get_int("NMODES"));
    cm.config_hash = h.has("CALHASH") ? h.get_string("CALHASH") : h.get_string("CFGHASH");
    cm.srtc_version = h.get_string("SRTCVER");
    cm.fitting_mode = fitting_mode_text(path, h.get_string("FITMODE"));
    cm.calibration_pupil = calibration_pupil_text(path, h.get_string("CALPUPIL"));
    if (h.has("TBLHASH")) {
      cm.table_hash = h.get_string("TBLHASH");
      cm.table_lo_deg = h.get_double("TBLLO");
      cm.table_hi_deg = h.get_double("TBLHI");
      cm.table_weight = h.get_double("TBLW");
      cm.table_domain_deg = h.get_double("TBLDOM");
      cm.table_mirrored = h.get_int("TBLMIR") != 0;
    }
  } else {
    throw IoError(expected_got("CM file " + path, "a .fits or .h5 extension", "'" + ext + "'"));
  }
  check_read_cm(path, cm);
  return cm;
}

CmFileContents read_cm_contents(const std::string& path, const cm::CommandMatrix& cm) {
  CmFileContents c;
  const std::string ext = extension_of(path);
  if (ext == ".h5") {
    Hdf5Reader r(path);
    if (r.has("valid_subapertures")) c.valid_subapertures = r.read_matrix("valid_subapertures");
    if (r.has("reference_signals")) c.reference = r.read_vector("reference_signals");
    if (r.has_attribute("/", "signal")) c.signal = r.string_attribute("/", "signal");
    if (r.has_attribute("/", "n_petals")) c.n_petals = static_cast<int>(r.int_attribute("/", "n_petals"));
  } else if (ext == ".fits") {
    const std::vector<FitsHduInfo> hdus = list_fits_hdus(path);  // headers only
    const FitsHeader& h = hdus.at(0).header;
    if (h.has("SIGTYPE")) c.signal = h.get_string("SIGTYPE");
    if (h.has("NPETALS")) c.n_petals = static_cast<int>(h.get_int("NPETALS"));
    if (h.has("M2CFILE")) c.m2c_file = h.get_string("M2CFILE");
    if (h.has("M2CHASH")) c.m2c_hash = h.get_string("M2CHASH");
    for (const FitsHduInfo& hdu : hdus) {
      if (hdu.extname == "VALIDSUB") c.valid_subapertures = read_fits_extension(path, "VALIDSUB").data;
      if (hdu.extname == "REFSIG") {
        const Eigen::MatrixXd r = read_fits_extension(path, "REFSIG").data;
        if (r.rows() != 1) throw IoError(expected_got(path + " REFSIG", "1 x NSLOPES", shape_text(r.rows(), r.cols())));
        c.reference = r.row(0).transpose();
      }
    }
  } else {
    throw IoError(expected_got("CM file " + path, "a .fits or .h5 extension", "'" + ext + "'"));
  }
  try {
    describe_signals(path, cm, c);  // mask 0/1 with n_signals / (2 or 4) valid, reference of n_signals
  } catch (const Error& e) {
    throw IoError(std::string(e.what()) + " (in the file " + path + ")");
  }
  return c;
}

}  // namespace srtc::io
