#include "misreg_common.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <string>
#include <utility>

#include "cli_common.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/hdf5.hpp"
#include "srtc/io/m4_files.hpp"
#include "srtc/io/provenance.hpp"

namespace srtc::cli {

MisregModel load_misreg_model(const std::string& config_path, const std::string& calibration_dir, double rotation_deg,
                              const misreg::IdentificationOptions& options, bool force_foreign) {
  Timer timer;
  MisregModel m;
  m.config = io::load_config(config_path);
  m.rotation_deg = rotation_deg;
  io::CalibrationFile file = io::read_calibration(calibration_dir);
  m.calibration = std::move(file.calibration);
  m.extras = std::move(file.extras);
  check_input_provenance("--calibration " + calibration_dir, io::calibration_hash(m.config), m.calibration.config_hash,
                         force_foreign);
  if (!m.extras.v2s)
    throw IoError("--calibration " + calibration_dir + ": no IM v2s stored (calibration pupil '" +
                  std::string(calibration::to_string(m.calibration.calibration_pupil)) +
                  "'); the identification needs it: use an actual-pupil or envelope calibration of `srtc calibrate` "
                  "(angle tables are not supported yet)");
  const geometry::SquareGrid grid = geometry::WfsGrid(m.config.wfs.grid).pupil_grid();
  if (m.calibration.pupil_grid.n != grid.n)
    throw IoError(expected_got("--calibration " + calibration_dir + " pupil grid", std::to_string(grid.n) + " pixels",
                               std::to_string(m.calibration.pupil_grid.n)));
  m.m4 = std::make_unique<dm::M4>(io::load_m4(m.config.m4, std::filesystem::path(config_path).parent_path().string()));
  if (m.m4->n_actuators() != m.calibration.n_act())
    throw IoError(expected_got("--calibration " + calibration_dir + " m2c", std::to_string(m.m4->n_actuators()) +
                                                                              " actuator rows (the configuration's M4)",
                               std::to_string(m.calibration.n_act())));
  const double angle = m.config.pupil.rotation_deg + rotation_deg;
  misreg::ModelInputs in;
  in.v2s = *m.extras.v2s;
  in.v2p = m.calibration.v2p;
  in.m2c = m.calibration.m2c;
  const dm::M4* m4 = m.m4.get();
  in.c2p = [m4, grid, angle](const geometry::Misregistration& p) { return m4->c2p(grid, angle, p); };
  geometry::PupilOptions p0 = m.config.pupil;
  p0.rotation_deg = 0.0;
  const geometry::Map w = geometry::ElPupil(p0).rotated(angle).sample(grid);
  in.weight = Eigen::Map<const Eigen::VectorXd>(w.data(), w.size());
  in.scale.subaperture_m = geometry::WfsGrid(m.config.wfs.grid).subaperture_m();
  in.scale.pupil_radius_m = m.config.pupil.nominal_diameter_m / 2;
  m.identifier = std::make_unique<misreg::Identifier>(std::move(in), options);
  m.time_load_s = timer.elapsed_s();
  return m;
}

namespace {

constexpr const char* kSensitivityFormat = "srtc misreg sensitivities 1";

/// FNV-1a 64 of bytes, continuing from h.
std::uint64_t fnv1a(const void* data, std::size_t n, std::uint64_t h = 0xcbf29ce484222325ULL) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < n; ++i) {
    h ^= p[i];
    h *= 0x100000001b3ULL;
  }
  return h;
}

std::string sensitivity_key(const Eigen::MatrixXd& d0, const std::vector<int>& modes, const Eigen::VectorXd& at,
                            double step) {
  std::uint64_t h = fnv1a(kSensitivityFormat, std::char_traits<char>::length(kSensitivityFormat));
  const std::int64_t shape[2] = {d0.rows(), d0.cols()};
  h = fnv1a(shape, sizeof shape, h);
  h = fnv1a(d0.data(), static_cast<std::size_t>(d0.size()) * sizeof(double), h);
  h = fnv1a(modes.data(), modes.size() * sizeof(int), h);
  h = fnv1a(at.data(), static_cast<std::size_t>(at.size()) * sizeof(double), h);
  h = fnv1a(&step, sizeof step, h);
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

Eigen::VectorXd point_vector(const geometry::Misregistration& p) {
  Eigen::VectorXd v(misreg::kNumParameters);
  v << p.shift_x_m, p.shift_y_m, p.rotation_deg, p.magnification_x, p.magnification_y;
  return v;
}

std::string sensitivity_dataset(int i) { return "s_" + std::string(misreg::parameter_name(i)); }

/// The cached sensitivities of path when they are of key, modes, at and step; nothing otherwise.
std::optional<misreg::Sensitivities> read_sensitivities(const std::string& path, const std::string& key,
                                                        const std::vector<int>& modes, const Eigen::VectorXd& at,
                                                        double step) {
  if (!std::filesystem::exists(path)) return std::nullopt;
  try {
    io::Hdf5Reader r(path);
    if (!r.has_attribute("", "key") || r.string_attribute("", "key") != key ||
        r.string_attribute("", "format") != kSensitivityFormat || r.double_attribute("", "step_edge_subapertures") != step)
      return std::nullopt;
    const Eigen::VectorXi m = r.read_vector_int("modes");
    const Eigen::VectorXd p = r.read_vector("at");
    if (m.size() != static_cast<Eigen::Index>(modes.size()) || !std::equal(modes.begin(), modes.end(), m.data()) ||
        p.size() != at.size() || p != at)
      return std::nullopt;
    misreg::Sensitivities s;
    s.modes = modes;
    s.at = {at(0), at(1), at(2), at(3), at(4)};
    s.step_edge_subapertures = step;
    s.d0 = r.read_matrix("d0");
    for (int i = 0; i < misreg::kNumParameters; ++i) s.d[i] = r.read_matrix(sensitivity_dataset(i));
    return s;
  } catch (const Error&) {
    return std::nullopt;  // truncated or corrupt: rebuild
  }
}

}  // namespace

SensitivityCache prepare_sensitivities(misreg::Identifier& id, const std::vector<int>& modes,
                                       const geometry::Misregistration& at, const std::string& dir) {
  SensitivityCache c;
  if (dir.empty()) return c;
  Timer timer;
  misreg::check_mode_set(modes, id.model().n_modes(), "measured IM");
  const double step = id.options().step_edge_subapertures;
  const Eigen::VectorXd p = point_vector(at);
  const std::string key = sensitivity_key(id.model().im(at, modes), modes, p, step);
  c.path = (std::filesystem::path(dir) / ("misreg-sens-" + key + ".h5")).string();
  if (auto s = read_sensitivities(c.path, key, modes, p, step)) {
    try {
      id.set_sensitivities(std::move(*s));
      c.outcome = "read";
      c.time_s = timer.elapsed_s();
      return c;
    } catch (const Error&) {
      // inconsistent with this model (shapes, non-finite): rebuild below
    }
  }
  const misreg::Sensitivities& s = id.sensitivities(modes, at);
  c.build_s = s.time_s;
  try {
    std::filesystem::create_directories(dir);
  } catch (const std::filesystem::filesystem_error& e) {
    throw IoError("--sensitivity-cache " + dir + ": cannot create the folder (" + e.what() + ")");
  }
  io::Hdf5Writer w(c.path);
  w.write("d0", s.d0);
  for (int i = 0; i < misreg::kNumParameters; ++i) w.write(sensitivity_dataset(i), s.d[i]);
  w.write("modes", modes);
  w.write("at", p);
  w.set_attribute("", "key", key);
  w.set_attribute("", "format", kSensitivityFormat);
  w.set_attribute("", "step_edge_subapertures", step);
  w.set_attribute("", "time_s", s.time_s);
  w.set_attribute("at", "units", "shift_x_m, shift_y_m [m], rotation_deg [deg], magnification_x, magnification_y");
  w.set_attribute("d0", "units", "signal units per mode unit: D(at), n_signals x modes");
  w.set_attribute("", "content",
                  "srtc misreg sensitivities: s_<parameter> = (D(at + h e_i) - D(at - h e_i)) / (2 h) per edge subaperture");
  w.commit();
  c.outcome = "built";
  c.time_s = timer.elapsed_s();
  return c;
}

void write_measured_im(const std::string& path, const misreg::MeasuredIm& im, double rotation_deg,
                       const io::FitsHeader& extra, const std::string& config_hash,
                       const Eigen::VectorXd& optical_gains) {
  io::FitsHeader h = io::provenance_header(io::make_provenance(config_hash, {}));
  h.set("ROTDEG", rotation_deg, "pupil angle of the measurement, extra to pupil.rotation_deg [deg]");
  h.set("BUNIT", "signal/mode", "signal units per unit of modal coefficient");
  h.set("CONTENT", "modal interaction matrix", "rows: PWFS signals (Sx then Sy); columns: modes (MODES)");
  for (const auto& k : extra.keywords) h.keywords.push_back(k);
  std::vector<io::FitsImageExtension> ext;
  Eigen::MatrixXd modes(1, static_cast<Eigen::Index>(im.modes.size()));
  for (size_t k = 0; k < im.modes.size(); ++k) modes(0, k) = im.modes[k];
  ext.push_back({"MODES", modes, io::FitsPixel::kFloat64, {}});
  if (im.noise_variance.size()) ext.push_back({"NOISEVAR", im.noise_variance, io::FitsPixel::kFloat64, {}});
  if (optical_gains.size() > 0) {
    if (optical_gains.size() != static_cast<Eigen::Index>(im.modes.size()))
      throw DimensionMismatch(expected_got(path + " OPTGAIN", std::to_string(im.modes.size()) + " gains (one per mode)",
                                           std::to_string(optical_gains.size())));
    ext.push_back({"OPTGAIN", Eigen::MatrixXd(optical_gains.transpose()), io::FitsPixel::kFloat64, {}});
  }
  io::write_fits_image(path, Eigen::MatrixXf(im.d.cast<float>()), h, ext);
}

MeasuredImFile read_measured_im(const std::string& path) {
  MeasuredImFile f;
  const io::FitsImage img = io::read_fits_matrix(path);
  f.im.d = img.data;
  const io::FitsImage modes = io::read_fits_extension(path, "MODES");
  if (modes.data.rows() != 1 || modes.data.cols() != f.im.d.cols())
    throw IoError(expected_got(path + " MODES", "1 x " + std::to_string(f.im.d.cols()) + " (one index per IM column)",
                               std::to_string(modes.data.rows()) + " x " + std::to_string(modes.data.cols())));
  for (Eigen::Index k = 0; k < modes.data.cols(); ++k) {
    const double v = modes.data(0, k);
    if (!(v >= 0) || v != std::floor(v) || v > 1e9)
      throw IoError(path + " MODES: entry " + std::to_string(k) + " is " + value_text(v) + ", expected a mode index");
    f.im.modes.push_back(static_cast<int>(v));
  }
  bool has_noise = false;
  for (const auto& hdu : io::list_fits_hdus(path))
    if (hdu.extname == "NOISEVAR") has_noise = true;
  if (has_noise) f.im.noise_variance = io::read_fits_extension(path, "NOISEVAR").data;
  if (const auto r = img.header.find_double("ROTDEG")) {
    f.rotation_deg = *r;
    f.has_rotation = true;
  }
  f.config_hash = io::provenance_from_header(img.header).config_hash;
  return f;
}

}  // namespace srtc::cli
