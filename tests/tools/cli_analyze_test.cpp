// `srtc analyze` on a small cube with a known rotating tilt and a piston on one fragment.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "srtc/core/units.hpp"
#include "srtc/io/fits.hpp"
#include "testing/json_parse.hpp"

namespace {
namespace fs = std::filesystem;
constexpr int kN = 32;
constexpr double kPixel_m = 0.5;

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Every number that follows "key": in order of appearance.
std::vector<double> values(const std::string& json, const std::string& key) {
  std::vector<double> out;
  const std::string k = "\"" + key + "\":";
  for (std::size_t p = json.find(k); p != std::string::npos; p = json.find(k, p + 1)) {
    std::size_t q = p + k.size();
    while (q < json.size() && (json[q] == ' ' || json[q] == '\n')) ++q;
    if (json[q] == '[') {  // array of numbers
      ++q;
      while (q < json.size() && json[q] != ']') {
        char* end = nullptr;
        const double v = std::strtod(json.c_str() + q, &end);
        if (end == json.c_str() + q) {
          ++q;
          continue;
        }
        out.push_back(v);
        q = static_cast<std::size_t>(end - json.c_str());
      }
    } else {
      out.push_back(std::strtod(json.c_str() + q, nullptr));
    }
  }
  return out;
}

TEST(CliAnalyze, KnownTiltAndPiston) {
  const fs::path dir = fs::temp_directory_path() / ("srtc_analyze_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  // Annulus with a cross of zero pixels: 4 fragments (labels in raster order, fragment 1 at x<0, y<0).
  Eigen::MatrixXd pupil(kN, kN);
  auto xc = [](int i) { return (i - 0.5 * (kN - 1)) * kPixel_m; };
  for (int ix = 0; ix < kN; ++ix)
    for (int iy = 0; iy < kN; ++iy) {
      const double x = xc(ix), y = xc(iy), r = std::hypot(x, y);
      pupil(iy, ix) = (r < 7.8 && r > 2.0 && std::abs(x) > 0.5 && std::abs(y) > 0.5) ? 1.0 : 0.0;
    }
  const double a_rad = 5e-8;  // 10.3 mas, about 0.4 lambda/D at 3.7 um over 16 m
  const double piston_nm = 40.0;
  const int frames = 8;
  std::vector<Eigen::ArrayXXd> cube;
  double rms_sum = 0.0;
  for (int k = 0; k < frames; ++k) {
    const double ph = 2.0 * srtc::units::kPi * k / frames;
    Eigen::ArrayXXd f(kN, kN);
    for (int ix = 0; ix < kN; ++ix)
      for (int iy = 0; iy < kN; ++iy)
        f(iy, ix) = 1e9 * a_rad * (std::cos(ph) * xc(ix) + std::sin(ph) * xc(iy)) +
                    ((xc(ix) > 0 && xc(iy) < 0) ? piston_nm : 0.0);  // fragment 2: x > 0, y < 0
    const Eigen::ArrayXXd w = pupil.array();
    const double mean = (f * w).sum() / w.sum();
    rms_sum += std::sqrt(((f - mean).square() * w).sum() / w.sum());
    cube.push_back(f);
  }
  srtc::io::write_fits_cube((dir / "cube.fits").string(), cube);
  srtc::io::write_fits_image((dir / "pupil.fits").string(), pupil);
  const std::string cmd = std::string(SRTC_CLI) + " analyze --phase " + (dir / "cube.fits").string() + " --pupil " +
                          (dir / "pupil.fits").string() +
                          " --pixel-scale-m 0.5 --unit nm --wavelength-m 3.7e-6 --psf-size 64 --loop-hz 1000 --json-out " +
                          (dir / "out.json").string() + " > " + (dir / "log.txt").string() + " 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << read_text(dir / "log.txt");
  const std::string j = read_text(dir / "out.json");
  const double a_mas = a_rad * srtc::units::kRadToMas;
  EXPECT_NEAR(values(j, "tt_jitter_wf_mas").at(0), a_mas, 1e-9 * a_mas);
  EXPECT_NEAR(values(j, "tt_q90_wf_mas").at(0), a_mas, 1e-9 * a_mas);
  EXPECT_NEAR(values(j, "tt_jitter_psf_mas").at(0), a_mas, 0.05 * a_mas);  // centroid on a finite array
  EXPECT_NEAR(values(j, "wavefront_rms_nm").at(0), rms_sum / frames, 1e-9 * rms_sum);
  const auto pm = values(j, "piston_mean_nm");
  ASSERT_EQ(pm.size(), 4u);
  EXPECT_NEAR(pm[1] - pm[0], piston_nm, 1e-6);
  EXPECT_NEAR(pm[2] - pm[0], 0.0, 1e-6);
  EXPECT_NEAR(pm[3] - pm[0], 0.0, 1e-6);
  for (double t : values(j, "tip_rms_mas")) EXPECT_NEAR(t, a_mas / std::sqrt(2.0), 1e-6 * a_mas);
  for (double t : values(j, "tilt_rms_mas")) EXPECT_NEAR(t, a_mas / std::sqrt(2.0), 1e-6 * a_mas);
  for (double t : values(j, "tip_mean_mas")) EXPECT_NEAR(t, 0.0, 1e-6 * a_mas);
  EXPECT_EQ(values(j, "zernike_mean_nm").size(), 21u);
  EXPECT_EQ(values(j, "zernike_rms_nm").size(), 21u);
  // Tip (j = 2) rms over time: the rotating tilt's x component, 1e9 a R / 2 / sqrt(2) nm with
  // Z2 = 2 x / R (R the Zernike radius): only checked to be of that order here.
  EXPECT_GT(values(j, "zernike_rms_nm").at(1), 0.0);
  const double sr_p = values(j, "strehl_peak").at(0), sr_w = values(j, "strehl_wavefront").at(0);
  EXPECT_GT(sr_p, 0.0);
  EXPECT_LE(sr_p, 1.0 + 1e-6);
  EXPECT_GT(sr_w, 0.0);
  EXPECT_EQ(values(j, "separation_arcsec").size(), 32u);
  EXPECT_EQ(values(j, "mean").size(), 2u * 32u);  // nocor and icor curves
  // The `aosat` block (AOSAT's definitions) and the `unbiased` tilts: the piston-free plane fit
  // and the circular PSF centroid (no lag-1 pixel pair straddles the 2-px spiders) give the
  // rotating tilt exactly, blind to the fragment's piston.
  EXPECT_NEAR(values(j, "s_psf").at(0), sr_p, 1e-5);
  const auto apm = values(j, "pist_mean_nm");
  ASSERT_EQ(apm.size(), 4u);
  EXPECT_NEAR(apm[1] - apm[0], piston_nm, 1e-6);
  EXPECT_NEAR(values(j, "ttjit_wf_pistfree_mas").at(0), a_mas, 1e-9 * a_mas);
  EXPECT_NEAR(values(j, "ttq90_wf_pistfree_mas").at(0), a_mas, 1e-9 * a_mas);
  EXPECT_NEAR(values(j, "ttjit_psf_circ_mas").at(0), a_mas, 1e-6 * a_mas);
  EXPECT_GT(values(j, "ttjit_wf_grad_mas").at(0), a_mas);  // the piston step reads as tilt
  // The global --json prints the same document on stdout, alone (--json-out is the file).
  const fs::path stdout_path = dir / "stdout.json";
  const std::string global = std::string(SRTC_CLI) + " --json analyze --phase " + (dir / "cube.fits").string() +
                             " --pupil " + (dir / "pupil.fits").string() +
                             " --pixel-scale-m 0.5 --psf-size 64 --json-out " + (dir / "out2.json").string() + " > " +
                             stdout_path.string() + " 2>/dev/null";
  ASSERT_EQ(std::system(global.c_str()), 0);
  EXPECT_EQ(read_text(stdout_path), read_text(dir / "out2.json"));
  EXPECT_NO_THROW(srtc::testing::parse_json(read_text(stdout_path))) << read_text(stdout_path);
  // --plots: the plots of the validation sheet that need no time series, no verdict.
  const fs::path plots = dir / "plots";
  const std::string with_plots = std::string(SRTC_CLI) + " analyze --phase " + (dir / "cube.fits").string() +
                                 " --pupil " + (dir / "pupil.fits").string() +
                                 " --pixel-scale-m 0.5 --psf-size 64 --control-radius-lambda-d 8 --plots " +
                                 plots.string() + " > " + (dir / "log3.txt").string() + " 2>&1";
  ASSERT_EQ(std::system(with_plots.c_str()), 0) << read_text(dir / "log3.txt");
  for (const char* f : {"psf.png", "residual_map.png", "residual_mean_map.png", "tvc.png", "zernike.png", "fragments.png",
                        "sheet.png", "sheet.pdf"}) {
    ASSERT_TRUE(fs::exists(plots / f)) << f;
    EXPECT_GT(fs::file_size(plots / f), 1000u) << f;
  }
  EXPECT_FALSE(fs::exists(plots / "strehl.png")) << "no time series in analyze";
  // A bad unit is a usage error.
  const std::string bad = std::string(SRTC_CLI) + " analyze --phase " + (dir / "cube.fits").string() + " --pupil " +
                          (dir / "pupil.fits").string() + " --pixel-scale-m 0.5 --unit furlong > /dev/null 2>&1";
  EXPECT_NE(std::system(bad.c_str()), 0);
  fs::remove_all(dir);
}

}  // namespace
