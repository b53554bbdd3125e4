// The loop inputs of srtc/pipeline/loop_inputs.hpp: the pupil angle's precedence (option, the
// CM's, validation.rotation_deg), the true M4 of the validation section, the valid subapertures
// recomputed when the CM has none, the initial CM's shape, and an NCPA map read from FITS (nm)
// added to the Zernike NCPA of the scenarios; the LWE cube (resampled, errors naming
// validation.lwe_fits) and the wind-shake PSD file (units, formats, errors naming the line).
#include "srtc/pipeline/loop_inputs.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/provenance.hpp"
#include "srtc/sim/scenarios.hpp"
#include "testing/small_loop.hpp"

namespace srtc::pipeline {
namespace {

LoopCm tiny_cm(const io::Config& config) {
  LoopCm cm;
  const int n_modes = 5, n_act = 7;
  cm.m2c = Eigen::MatrixXf::Ones(n_act, n_modes);
  const geometry::WfsGrid g(config.wfs.grid);
  cm.s2m = Eigen::MatrixXf::Zero(n_modes, 2 * g.n_subapertures() * g.n_subapertures());
  return cm;
}

TEST(MakeLoopInputs, ThePupilAngleComesFromTheOptionThenTheCmThenTheConfiguration) {
  io::Config config = testing::small_loop_config();
  config.validation.rotation_deg = 3.0;
  LoopCm cm = tiny_cm(config);
  LoopSetup s = make_loop_inputs(config, cm);
  EXPECT_EQ(s.rotation_source, RotationSource::kValidation);
  EXPECT_EQ(s.inputs.rotation_deg, 3.0);
  cm.rotation_deg = 7.5;
  s = make_loop_inputs(config, cm);
  EXPECT_EQ(s.rotation_source, RotationSource::kCm);
  EXPECT_EQ(s.inputs.rotation_deg, 7.5);
  LoopOptions o;
  o.rotation_deg = -2.0;
  s = make_loop_inputs(config, cm, o);
  EXPECT_EQ(s.rotation_source, RotationSource::kOption);
  EXPECT_EQ(s.inputs.rotation_deg, -2.0);
}

TEST(MakeLoopInputs, TheTrueM4IsTheValidationSections) {
  io::Config config = testing::small_loop_config();
  config.m4_misregistration.shift_x_m = 0.01;
  config.validation.m4_misregistration.shift_x_m = 0.02;
  config.validation.true_m4_coupling = 0.25;
  const LoopCm cm = tiny_cm(config);
  EXPECT_EQ(make_loop_inputs(config, cm).inputs.m4_misregistration.shift_x_m, 0.01);
  EXPECT_EQ(make_loop_inputs(config, cm).inputs.m4.coupling, 0.25);
  config.validation.use_config_misregistration = false;
  EXPECT_EQ(make_loop_inputs(config, cm).inputs.m4_misregistration.shift_x_m, 0.02);
}

TEST(MakeLoopInputs, TheValidSubaperturesAreRecomputedWhenTheCmHasNone) {
  const std::unique_ptr<testing::SmallLoop> loop = testing::make_small_loop();
  LoopCm cm;
  cm.s2m = loop->s2m;
  cm.m2c = loop->m2c;
  const LoopSetup s = make_loop_inputs(loop->config, cm);
  // The PWFS on the calibration pupil: the calibration's own set.
  ASSERT_EQ(s.inputs.valid_subapertures.rows(), loop->valid.rows());
  EXPECT_TRUE((s.inputs.valid_subapertures == loop->valid).all());
}

TEST(MakeLoopInputs, AnInitialCmOfAnotherShapeIsRefused) {
  const io::Config config = testing::small_loop_config();
  const LoopCm cm = tiny_cm(config);
  LoopOptions o;
  o.s2m_initial = Eigen::MatrixXf::Zero(cm.s2m.rows() + 1, cm.s2m.cols());
  EXPECT_THROW(make_loop_inputs(config, cm, o), DimensionMismatch);
  o.s2m_initial = Eigen::MatrixXf::Ones(cm.s2m.rows(), cm.s2m.cols());
  const LoopSetup s = make_loop_inputs(config, cm, o);
  EXPECT_EQ(s.inputs.s2m_initial, *o.s2m_initial);
}

TEST(MakeLoopInputs, AnNcpaMapInNanometresAddsToTheZernikeNcpa) {
  io::Config config = testing::small_loop_config();
  const geometry::SquareGrid grid = geometry::WfsGrid(config.wfs.grid).pupil_grid();
  const auto dir = std::filesystem::temp_directory_path() / ("srtc_pipeline_ncpa_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "ncpa.fits").string();
  const Eigen::MatrixXd nm = Eigen::MatrixXd::Constant(grid.n, grid.n, 20.0);
  io::write_fits_image(path, nm, io::provenance_header(io::make_provenance("test")));
  config.validation.ncpa_fits = path;
  const LoopCm cm = tiny_cm(config);
  const LoopSetup only_map = make_loop_inputs(config, cm);
  ASSERT_EQ(only_map.inputs.ncpa_opd_m.rows(), grid.n);
  EXPECT_NEAR(only_map.inputs.ncpa_opd_m(3, 4), 20e-9, 1e-20);
  config.validation.ncpa_zernike_nm = {0.0, 0.0, 0.0, 50.0};
  const LoopSetup both = make_loop_inputs(config, cm);
  const geometry::Map zernike = sim::zernike_opd_m(config.validation.ncpa_zernike_nm, grid, config.pupil.nominal_diameter_m);
  EXPECT_NEAR((both.inputs.ncpa_opd_m - only_map.inputs.ncpa_opd_m - zernike).abs().maxCoeff(), 0.0, 1e-18);
  // A map of another size is refused with the grid it must be on.
  const Eigen::MatrixXd wrong = Eigen::MatrixXd::Zero(grid.n + 1, grid.n);
  io::write_fits_image(path, wrong, io::provenance_header(io::make_provenance("test")));
  EXPECT_THROW(make_loop_inputs(config, cm), IoError);
  std::filesystem::remove_all(dir);
}

TEST(ValidationRecord, RecordsTheConfigurationTheCmAndTheAngleSource) {
  io::Config config = testing::small_loop_config();
  config.wfs.noise.magnitude = 9.5;
  LoopCm cm = tiny_cm(config);
  cm.rotation_deg = 7.5;
  LoopOptions o;
  o.rotation_deg = -2.0;
  const LoopSetup set = make_loop_inputs(config, cm, o);
  ValidationFiles files;
  files.cm_path = "cm.h5";
  files.rotation_option = "--rotation-deg";
  const io::Json r = validation_record(config, cm, set, files);
  EXPECT_EQ(r.at("config_hash"), io::config_hash(config));
  EXPECT_EQ(r.at("calibration_hash"), io::calibration_hash(config));
  EXPECT_EQ(r.at("magnitude").get<double>(), 9.5);
  EXPECT_EQ(r.at("noise").get<bool>(), config.wfs.noise.enabled);
  EXPECT_EQ(r.at("frame_rate_hz").get<double>(), config.wfs.frame_rate_hz);
  EXPECT_EQ(r.at("rotation_deg").get<double>(), -2.0);
  EXPECT_EQ(r.at("rotation_source"), "--rotation-deg");
  EXPECT_EQ(r.at("cm_kind"), "modal");
  EXPECT_EQ(r.at("cm"), "cm.h5");
  // Paths not given are not recorded, nor foreign inputs when there are none.
  EXPECT_FALSE(r.contains("config") || r.contains("out_dir") || r.contains("foreign_inputs") ||
               r.contains("zonal_span_residual"));
  // A zonal CM says so with its residual; the CM's own angle names itself; foreign inputs are listed.
  cm.zonal_residual = 1e-3;
  files.foreign_inputs = {"a", "b"};
  const io::Json z = validation_record(config, cm, make_loop_inputs(config, cm), files);
  EXPECT_EQ(z.at("cm_kind"), "zonal");
  EXPECT_EQ(z.at("zonal_span_residual").get<double>(), 1e-3);
  EXPECT_EQ(z.at("rotation_source"), "the CM's angle");
  EXPECT_EQ(z.at("foreign_inputs").size(), 2u);
  cm.rotation_deg.reset();
  EXPECT_EQ(validation_record(config, cm, make_loop_inputs(config, cm), files).at("rotation_source"),
            "validation.rotation_deg");
}

TEST(MakeLoopInputs, AnLweCubeIsResampledToThePupilGridAndBadCubesNameTheKey) {
  io::Config config = testing::small_loop_config();
  const geometry::SquareGrid grid = geometry::WfsGrid(config.wfs.grid).pupil_grid();
  const auto dir = std::filesystem::temp_directory_path() / ("srtc_pipeline_lwe_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "lwe.fits").string();
  // Three frames of 2n x 2n: constant 10 nm times (i + 1) plus a linear map of the extent.
  const int m = 2 * grid.n;
  std::vector<Eigen::ArrayXXd> frames;
  for (int i = 0; i < 3; ++i) {
    Eigen::ArrayXXd f(m, m);
    for (int c = 0; c < m; ++c)
      for (int r = 0; r < m; ++r) f(r, c) = (i + 1) * 1e-8 + 4e-8 * (c + 0.5) / m;
    frames.push_back(f);
  }
  io::write_fits_cube(path, frames, io::provenance_header(io::make_provenance("test")));
  config.validation.lwe_fits = path;
  config.validation.lwe_fits_rate_hz = 50.0;
  config.validation.lwe_mu = 0.5;
  const LoopCm cm = tiny_cm(config);
  const LoopSetup s = make_loop_inputs(config, cm);
  ASSERT_EQ(s.inputs.lwe.cube_m.size(), 3u);
  EXPECT_EQ(s.inputs.lwe.cube_rate_hz, 50.0);
  EXPECT_EQ(s.inputs.lwe.mu, 0.5);
  EXPECT_TRUE(s.inputs.lwe.enabled());
  double worst = 0;
  for (int i = 0; i < 3; ++i)
    for (int c = 0; c < grid.n; ++c)
      for (int r = 0; r < grid.n; ++r)
        worst = std::max(worst, std::abs(s.inputs.lwe.cube_m[static_cast<std::size_t>(i)](r, c) -
                                         ((i + 1) * 1e-8 + 4e-8 * (c + 0.5) / grid.n)));
  EXPECT_LT(worst, 1e-20);
  // A NaN, a 2-D image: IoError naming the key.
  frames[1](3, 4) = std::nan("");
  io::write_fits_cube(path, frames, io::provenance_header(io::make_provenance("test")));
  for (int bad = 0; bad < 2; ++bad) {
    const Eigen::MatrixXd flat = Eigen::MatrixXd::Zero(grid.n, grid.n);
    if (bad == 1) io::write_fits_image(path, flat, io::provenance_header(io::make_provenance("test")));
    try {
      make_loop_inputs(config, cm);
      ADD_FAILURE() << "bad cube " << bad << " accepted";
    } catch (const IoError& e) {
      EXPECT_NE(std::string(e.what()).find("validation.lwe_fits"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(bad == 0 ? "NaN" : "3-D"), std::string::npos) << e.what();
    }
  }
  std::filesystem::remove_all(dir);
}

TEST(MakeLoopInputs, AWindShakePsdCsvIsReadInRadiansSquaredPerHertz) {
  const auto dir = std::filesystem::temp_directory_path() / ("srtc_pipeline_ws_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "psd.csv").string();
  const double k = units::kRadToMas * units::kRadToMas;
  std::ofstream(path) << "# wind shake\nfrequency_hz,psd_x_mas2_per_hz,psd_y_mas2_per_hz\n0.1, 4, 2\n1,1,0.5\n\n10,0.01,0.005\n";
  const sim::WindShakePsd three = read_windshake_psd_csv(path);
  ASSERT_EQ(three.frequency_hz.size(), 3u);
  EXPECT_EQ(three.frequency_hz[1], 1.0);
  EXPECT_DOUBLE_EQ(three.psd_x_rad2_per_hz[0], 4.0 / k);
  EXPECT_DOUBLE_EQ(three.psd_y_rad2_per_hz[2], 0.005 / k);
  std::ofstream(path) << "0.1,4\n1,1\n";
  const sim::WindShakePsd two = read_windshake_psd_csv(path);
  EXPECT_EQ(two.psd_x_rad2_per_hz, two.psd_y_rad2_per_hz);
  // Through the configuration: the loop's PSD and the scenario's parameters.
  io::Config config = testing::small_loop_config();
  config.validation.windshake_psd = path;
  config.validation.windshake_rms_mas = 2.0;
  const LoopSetup s = make_loop_inputs(config, tiny_cm(config));
  EXPECT_EQ(s.inputs.windshake.psd.frequency_hz, two.frequency_hz);
  EXPECT_NEAR(s.inputs.windshake.rms_rad * units::kRadToMas, 2.0, 1e-12);
  // A line of 4 numbers, a line of text after the data, decreasing frequencies.
  for (const char* bad : {"0.1,4\n1,1,2,3\n", "0.1,4\nabc,1\n"}) {
    std::ofstream(path) << bad;
    try {
      read_windshake_psd_csv(path);
      ADD_FAILURE() << "accepted: " << bad;
    } catch (const IoError& e) {
      EXPECT_NE(std::string(e.what()).find("validation.windshake_psd"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("line 2"), std::string::npos) << e.what();
    }
  }
  std::ofstream(path) << "1,4\n0.5,1\n";
  try {
    read_windshake_psd_csv(path);
    ADD_FAILURE() << "decreasing frequencies accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("validation.windshake_psd.frequency_hz[1]"), std::string::npos) << e.what();
  }
  EXPECT_THROW(read_windshake_psd_csv((dir / "none.csv").string()), IoError);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace srtc::pipeline
