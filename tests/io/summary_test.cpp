// The summary sheet of a synthetic validation result: the fragment numbering is the petal
// numbering of petals.fits in summary.txt, summary.json and the plots; every plot is written.
#include "srtc/io/summary.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>

#include "srtc/geometry/fragments.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/metrics/metrics_accumulator.hpp"
#include "temp_dir.hpp"
#include "testing/json_parse.hpp"

namespace srtc::io {
namespace {

using testing::TempDir;
constexpr int kN = 32;
constexpr double kPixel_m = 0.5;

double coord(int i) { return (i - 0.5 * (kN - 1)) * kPixel_m; }

/// An annulus cut by a cross into 4 fragments; petals numbered counter-clockwise from +x, +y,
/// so that the raster order of the fragments (from the bottom row) differs from the petal order:
/// fragment 1 (x<0, y<0) = petal 3, 2 (x>0, y<0) = petal 4, 3 (x<0, y>0) = petal 2, 4 = petal 1.
sim::ValidationResult synthetic_result() {
  sim::ValidationResult r;
  r.pupil = Eigen::ArrayXXd::Zero(kN, kN);
  r.petal_labels = Eigen::ArrayXXi::Zero(kN, kN);
  for (int ix = 0; ix < kN; ++ix)
    for (int iy = 0; iy < kN; ++iy) {
      const double x = coord(ix), y = coord(iy), rr = std::hypot(x, y);
      if (rr < 7.8 && rr > 2.0 && std::abs(x) > 0.5 && std::abs(y) > 0.5) {
        r.pupil(iy, ix) = 1.0;
        r.petal_labels(iy, ix) = x > 0 ? (y > 0 ? 1 : 4) : (y > 0 ? 2 : 3);
      }
    }
  int n_frag = 0;
  const Eigen::ArrayXXi frag = geometry::label_fragments(r.pupil, 0.5, &n_frag);
  EXPECT_EQ(n_frag, 4);
  r.fragment_petal = geometry::fragment_petals(frag, n_frag, r.petal_labels);
  // Each fragment's piston mean is 10 x its petal label (read from the map, not the mapping).
  for (int f = 1; f <= n_frag; ++f) {
    metrics::FragmentStats s;
    double sx = 0, sy = 0;
    int petal = 0;
    for (int ix = 0; ix < kN; ++ix)
      for (int iy = 0; iy < kN; ++iy)
        if (frag(iy, ix) == f) sx += coord(ix), sy += coord(iy), ++s.n_pixels, petal = r.petal_labels(iy, ix);
    s.centroid_x_m = sx / s.n_pixels;
    s.centroid_y_m = sy / s.n_pixels;
    s.piston_mean_nm = 10.0 * petal;
    s.piston_rms_nm = 1.0 + petal;
    s.tip_rms_mas = 0.1 * petal;
    s.tilt_rms_mas = 0.2 * petal;
    r.metrics.fragments.push_back(s);
  }
  r.n_frames = 60;
  r.warmup_frames = 10;
  r.science_wavelength_m = 3.7e-6;
  r.frame_period_s = 1e-3;
  r.pupil_pixel_m = kPixel_m;
  r.lambda_over_d_diameter_m = 16.0;
  r.control_radius_lambda_d = 4.0;
  r.thresholds.max_petal_piston_nm = 50.0;
  r.thresholds.max_tt_jitter_mas = 2.0;
  r.thresholds.min_strehl = 0.5;
  auto& m = r.metrics;
  m.strehl_peak = 0.8;
  m.wavefront_rms_nm = 100.0;
  m.tt_jitter_wf_mas = 1.5;
  m.tt_jitter_psf_mas = 0.7;
  m.psf_pixel_mas = 12.0;
  m.long_exposure_psf = Eigen::ArrayXXd::Zero(64, 64);
  for (int ix = 0; ix < 64; ++ix)
    for (int iy = 0; iy < 64; ++iy) m.long_exposure_psf(iy, ix) = 0.8 * std::exp(-0.1 * (std::pow(ix - 32, 2) + std::pow(iy - 32, 2)));
  m.mean_residual_nm = r.pupil * 3.0;
  m.rms_residual_nm = r.pupil * 100.0;
  for (int j = 1; j <= 21; ++j) m.zernike_rms_nm.push_back(50.0 / j), m.zernike_mean_nm.push_back(j % 2 ? 1.0 : -1.0);
  for (int k = 0; k < 32; ++k) {
    m.tvc.separation_arcsec.push_back(k * 0.012);
    m.tvc.nocor_mean.push_back(1e-2 / (1 + k)), m.tvc.nocor_max.push_back(2e-2 / (1 + k));
    m.tvc.icor_mean.push_back(1e-3 / (1 + k)), m.tvc.raw_contrast.push_back(1.0 / (1 + k * k));
  }
  const int frames = r.n_frames - r.warmup_frames;
  for (int k = 0; k < frames; ++k) {
    r.strehl_t.push_back(0.8 + 0.01 * std::sin(k));
    r.tip_mas_t.push_back(std::cos(0.3 * k)), r.tilt_mas_t.push_back(std::sin(0.3 * k));
  }
  r.petal_piston_nm_t.assign(4, {});
  r.petal_piston_tt_removed_nm_t.assign(4, {});
  for (int p = 0; p < 4; ++p)
    for (int k = 0; k < frames; ++k) {
      r.petal_piston_nm_t[p].push_back(10.0 * (p + 1) + std::sin(k));
      r.petal_piston_tt_removed_nm_t[p].push_back(5.0 * (4 - p) + std::cos(k));  // another series: petal 1 worst
    }
  r.modal_variance_nm2 = Eigen::VectorXd::LinSpaced(20, 100.0, 1.0);
  r.ccs.frames = frames;
  sim::apply_thresholds(r.thresholds, r);
  return r;
}

std::string read_text(const std::string& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

TEST(Summary, FragmentMappingFollowsThePetalLabels) {
  const sim::ValidationResult r = synthetic_result();
  EXPECT_EQ(r.fragment_petal, (std::vector<int>{3, 4, 2, 1}));
  // Wrong sizes or no petals: unknown (0), not a guess.
  EXPECT_EQ(geometry::fragment_petals(Eigen::ArrayXXi::Ones(3, 3), 1, Eigen::ArrayXXi::Ones(2, 2)), std::vector<int>{0});
  EXPECT_EQ(geometry::fragment_petals(Eigen::ArrayXXi::Ones(2, 2), 1, Eigen::ArrayXXi::Zero(2, 2)), std::vector<int>{0});
}

TEST(Summary, NumberingIsTheSameInTextJsonAndPetalsFits) {
  TempDir dir;
  const sim::ValidationResult r = synthetic_result();
  const auto files = write_summary(dir.path().string(), r);
  // petals.fits: the labels of the simulated pupil.
  const FitsImage petals = read_fits_image(dir.file("petals.fits"));
  ASSERT_EQ(petals.data.rows(), kN);
  EXPECT_DOUBLE_EQ(petals.header.get_double("PIXSIZE"), kPixel_m);
  auto label_at = [&](double x_m, double y_m) {
    const int ix = static_cast<int>(std::lround(x_m / kPixel_m + 0.5 * (kN - 1)));
    const int iy = static_cast<int>(std::lround(y_m / kPixel_m + 0.5 * (kN - 1)));
    return static_cast<int>(petals.data(iy, ix));
  };
  // summary.json: fragments in petal order; each entry's centroid lies on its petal in petals.fits
  // and carries that petal's numbers.
  const auto json = srtc::testing::parse_json(read_text(dir.file("summary.json")));
  const auto* frags = json.contains("fragments") ? &json.at("fragments") : nullptr;
  ASSERT_NE(frags, nullptr);
  ASSERT_EQ(frags->size(), 4u);
  for (std::size_t k = 0; k < 4; ++k) {
    const auto& f = frags->at(k);
    const int petal = f.at("petal").get<int>();
    EXPECT_EQ(petal, static_cast<int>(k) + 1);
    EXPECT_EQ(f.at("name").get<std::string>(), "petal " + std::to_string(petal));
    EXPECT_EQ(label_at(f.at("centroid_x_m").get<double>(), f.at("centroid_y_m").get<double>()), petal);
    EXPECT_DOUBLE_EQ(f.at("piston_mean_nm").get<double>(), 10.0 * petal);
  }
  EXPECT_EQ(frags->at(0).at("fragment").get<int>(), 4);  // petal 1 is the last fragment in raster order
  // The petal time series: series p is petal p + 1 (its mean is 10 (p + 1) here).
  const auto& series = json.at("time_series").at("petal_piston_nm");
  ASSERT_EQ(series.size(), 4u);
  EXPECT_NEAR(series[2][0].get<double>(), 30.0, 1.0);
  // The gated quantity per petal: the rms over time of the tip-tilt-removed series,
  // sqrt(mean_k (5 (4 - p) + cos k)^2), here against a direct sum; the gate value is the largest
  // (petal 1). The rms with the tip-tilt left in is reported beside it, from the other series.
  const auto& series_tt = json.at("time_series").at("petal_piston_tt_removed_nm");
  ASSERT_EQ(series_tt.size(), 4u);
  const auto& rms = json.at("petal_piston_rms_nm");
  const auto& rms_with = json.at("petal_piston_with_tt_rms_nm");
  ASSERT_EQ(rms.size(), 4u);
  ASSERT_EQ(rms_with.size(), 4u);
  const auto rms_of = [](const auto& t) {
    double s2 = 0;
    for (const auto& v : t) s2 += v.template get<double>() * v.template get<double>();
    return std::sqrt(s2 / static_cast<double>(t.size()));
  };
  for (std::size_t p = 0; p < 4; ++p) {
    EXPECT_NEAR(rms[p].get<double>(), rms_of(series_tt[p]), 1e-9);
    EXPECT_NEAR(rms_with[p].get<double>(), rms_of(series[p]), 1e-9);
  }
  EXPECT_DOUBLE_EQ(json.at("max_petal_piston_rms_nm").get<double>(), rms[0].get<double>());
  // summary.txt: "petal P piston mean/std nm  10P / ...", in petal order.
  const std::string text = read_text(dir.file("summary.txt"));
  std::size_t last = 0;
  for (int p = 1; p <= 4; ++p) {
    const std::regex line("petal " + std::to_string(p) + " piston mean/std nm +([0-9.]+) / ");
    std::smatch m;
    ASSERT_TRUE(std::regex_search(text, m, line)) << text;
    EXPECT_DOUBLE_EQ(std::stod(m[1].str()), 10.0 * p);
    const std::size_t at = static_cast<std::size_t>(m.position(0));
    EXPECT_GT(at, last);
    last = at;
  }
  EXPECT_NE(text.find("no gradient inside a fragment"), std::string::npos) << "the two tip-tilt estimators explained";
  EXPECT_NE(text.find("2.38095"), std::string::npos) << "all 21 Zernike terms (50/21 = 2.38095)";
}

TEST(Summary, WritesEveryPlot) {
  TempDir dir;
  const auto files = write_summary(dir.path().string(), synthetic_result());
  for (const char* f : {"psf.png", "residual_map.png", "residual_mean_map.png", "strehl.png", "tiptilt.png",
                        "petal_piston.png", "modal_variance.png", "tvc.png", "zernike.png", "fragments.png", "sheet.png",
                        "sheet.pdf"}) {
    ASSERT_TRUE(std::filesystem::exists(dir.file(f))) << f;
    EXPECT_GT(std::filesystem::file_size(dir.file(f)), 1000u) << f;
    EXPECT_NE(std::find(files.begin(), files.end(), dir.file(f)), files.end()) << f << " listed";
  }
  // Nothing else than the listed files (no temporaries).
  EXPECT_EQ(dir.count(), static_cast<int>(files.size()));
  // No data, no plot (and no error): an empty result gives only the text, JSON and the sheet.
  TempDir empty;
  const auto few = write_summary(empty.path().string(), sim::ValidationResult{});
  EXPECT_FALSE(std::filesystem::exists(empty.file("psf.png")));
  EXPECT_TRUE(std::filesystem::exists(empty.file("sheet.png")));
  EXPECT_EQ(empty.count(), static_cast<int>(few.size()));
}

}  // namespace
}  // namespace srtc::io
