#include "misreg_common.hpp"

#include <cmath>
#include <filesystem>
#include <utility>

#include "cli_common.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/fits.hpp"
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

void write_measured_im(const std::string& path, const misreg::MeasuredIm& im, double rotation_deg,
                       const io::FitsHeader& extra, const std::string& config_hash) {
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
