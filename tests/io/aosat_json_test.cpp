// The `aosat` JSON block, and its numbers against AOSAT's own, run by hand on the cubes this test
// writes (tests/io/data/aosat/README.md: the commands; aosat_reference.json: AOSAT's numbers).
#include "srtc/io/aosat_json.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "srtc/core/units.hpp"
#include "srtc/geometry/fragments.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/metrics/metrics_accumulator.hpp"
#include "srtc/metrics/zernike.hpp"
#include "testing/json_parse.hpp"

namespace srtc::io {
namespace {
namespace fs = std::filesystem;
using testing::JsonValue;

constexpr int kN = 128;
constexpr double kPixel_m = 0.3;
constexpr int kFrames = 50;
const geometry::SquareGrid kGrid{kN, kPixel_m};
constexpr double kMasToRad = units::kPi / 180.0 / 3600.0 / 1000.0;

/// ELT-like: disk of 128 px, central obstruction, 6 spider arms (3 lines through the centre at
/// 30, 90 and 150 degrees, 0.5 m wide): 6 fragments, 4-connected.
geometry::Map elt_pupil() {
  geometry::Map t = geometry::Map::Zero(kN, kN);
  for (int ix = 0; ix < kN; ++ix)
    for (int iy = 0; iy < kN; ++iy) {
      const double x = kGrid.x_m(ix), y = kGrid.y_m(iy), r = std::hypot(x, y);
      bool in = r <= 0.5 * kN * kPixel_m && r >= 5.5;
      for (double a_deg : {30.0, 90.0, 150.0}) {
        const double a = a_deg * units::kPi / 180.0;
        if (std::abs(-std::sin(a) * x + std::cos(a) * y) < 0.25) in = false;
      }
      t(iy, ix) = in ? 1.0 : 0.0;
    }
  return t;
}

/// The residual cubes [nm, float32 values]: "ao" (frozen-flow sum of 12 cosines, ~60 nm rms),
/// "petal" (0.3 ao plus a time-varying piston on fragment 2), "tt" (pure tip-tilt, 3 and 2 mas
/// per axis), "z6" (static 100 nm Noll Z6).
std::vector<Eigen::ArrayXXd> cube(const std::string& name, const geometry::Map& pupil, int n_frames = kFrames) {
  const Eigen::ArrayXXi labels = geometry::label_fragments(pupil, 0.5);
  const geometry::Map z6 = metrics::zernike_map(6, kGrid, 0.5 * kN * kPixel_m, false);
  std::vector<Eigen::ArrayXXd> frames;
  for (int t = 0; t < n_frames; ++t) {
    Eigen::ArrayXXd w(kN, kN);
    const double ax = 3.0 * kMasToRad * std::cos(0.7 * t + 0.2), ay = 2.0 * kMasToRad * std::sin(1.3 * t + 0.5);
    for (int ix = 0; ix < kN; ++ix)
      for (int iy = 0; iy < kN; ++iy) {
        const double x = kGrid.x_m(ix), y = kGrid.y_m(iy);
        double ao = 0;
        for (int m = 0; m < 12; ++m) {
          const double f = 0.05 * (m + 1), th = 0.9 * m + 0.3;
          ao += 60.0 / (1.0 + m) * std::cos(2 * units::kPi * (f * std::cos(th) * (x - 0.25 * t) + f * std::sin(th) * y) + 2.1 * m);
        }
        double v = 0;
        if (name == "ao") v = ao;
        if (name == "petal") v = 0.3 * ao + (labels(iy, ix) == 2 ? 120.0 + 40.0 * std::sin(0.4 * t) : 0.0);
        if (name == "tt") v = (ax * x + ay * y) * 1e9;
        if (name == "z6") v = 100.0 * z6(iy, ix);
        w(iy, ix) = static_cast<float>(v);
      }
    frames.push_back(w);
  }
  return frames;
}

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::vector<double> numbers(const JsonValue& v) {
  std::vector<double> out;
  if (v.is_array()) {
    for (const auto& i : v) out.push_back(i.is_number() ? i.get<double>() : NAN);
  } else {
    out.push_back(v.is_number() ? v.get<double>() : NAN);
  }
  return out;
}

/// Every number of `ours` (our aosat block) against AOSAT's: relative rtol of the largest |value|
/// of the list (a floor for values near 0) or, per_element, of each value; nulls at the same places.
/// Worst |srtc - AOSAT| over the tolerance's basis (|AOSAT| or its list's largest), printed per run.
double g_worst_rel = 0;
std::string g_worst_key;

void expect_close(const JsonValue& ours, const JsonValue& ref, const std::string& key, double rtol, double atol, const std::string& run,
                  bool per_element = false) {
  const auto a = numbers(ours), b = numbers(ref);
  ASSERT_EQ(a.size(), b.size()) << run << " " << key;
  double scale = 0;
  for (double v : b)
    if (std::isfinite(v)) scale = std::max(scale, std::abs(v));
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (std::isnan(b[i])) {
      EXPECT_TRUE(std::isnan(a[i])) << run << " " << key << "[" << i << "] AOSAT null, srtc " << a[i];
      continue;
    }
    EXPECT_NEAR(a[i], b[i], std::max(atol, rtol * (per_element ? std::abs(b[i]) : scale))) << run << " " << key << "[" << i << "]";
    const double basis = per_element ? std::abs(b[i]) : scale;
    if (basis > atol && rtol > 0 && std::abs(a[i] - b[i]) / basis > g_worst_rel)
      g_worst_rel = std::abs(a[i] - b[i]) / basis, g_worst_key = key + "[" + std::to_string(i) + "]";
  }
}

TEST(AosatJson, BlockCarriesAosatsKeyNamesAndNulls) {
  metrics::AosatOptions o;
  o.psf_size = 256;
  o.zterms = 5;
  const geometry::Map pupil = elt_pupil();
  metrics::AosatAccumulator acc(o, kGrid, pupil);
  const auto frames = cube("ao", pupil, 3);
  for (int t = 0; t < 3; ++t) acc.add(frames[t] * 1e-9);
  const JsonValue j = testing::parse_json(json_text(aosat_json(acc.summary()), 1));
  for (const char* k : {"s_psf", "s_wf", "ttjit_psf_mas", "ttq90_psf_mas", "ttjit_wf_mas", "ttq90_wf_mas", "std_wf_nm"})
    ASSERT_TRUE(j.contains(k)) << k;
  ASSERT_EQ(j.at("frg").at("pist_mean_nm").size(), 6u);
  ASSERT_EQ(j.at("zrn").at("modes_std_nm").size(), 5u);
  const JsonValue& tvc = j.at("tvc_icor");
  ASSERT_EQ(tvc.at("tvc_ctrstmean").size(), 50u);
  EXPECT_TRUE(tvc.at("tvc_ctrstmean")[0].is_null());
  EXPECT_TRUE(tvc.at("raw_ctrstmax")[5].is_number());
  ASSERT_TRUE(tvc.contains("estim_corr_time_ms"));
  const JsonValue u = testing::parse_json(json_text(aosat_unbiased_json(acc.summary()), 1));
  EXPECT_GT(u.at("ttjit_wf_pistfree_mas").get<double>(), 0.0);
}

// AOSAT's numbers on the same cubes (50 frames, 128 px pupil, sdim 512, 1 and 3.7 um): 1e-5
// relative (Strehls, TT from the wavefront, PHS, FRG, ZRN, TVC with the stable sort), the
// Gaussian-fit TT to 1e-3 mas. SRTC_AOSAT_CUBES_DIR=DIR writes the cubes for AOSAT instead.
TEST(AosatParity, MatchesAosatOnTheGeneratedCubes) {
  const geometry::Map pupil = elt_pupil();
  const char* out_dir = std::getenv("SRTC_AOSAT_CUBES_DIR");
  if (out_dir) {
    write_fits_image((fs::path(out_dir) / "pupil.fits").string(), Eigen::MatrixXd(pupil.matrix()));
    for (const char* name : {"ao", "petal", "tt", "z6"}) {
      fs::create_directories(fs::path(out_dir) / name);
      write_fits_cube((fs::path(out_dir) / name / "cube_1.fits").string(), cube(name, pupil), {}, FitsPixel::kFloat32);
    }
    GTEST_SKIP() << "cubes written to " << out_dir << "; run AOSAT on them (tests/io/data/aosat/README.md)";
  }
  const fs::path ref_path = fs::path(SRTC_SOURCE_DIR) / "tests/io/data/aosat/aosat_reference.json";
  ASSERT_TRUE(fs::exists(ref_path)) << ref_path;
  const JsonValue ref = testing::parse_json(read_text(ref_path));
  const JsonValue& runs = ref.at("runs");
  ASSERT_EQ(runs.size(), 8u);
  for (const auto& [run, r] : runs.items()) {
    const std::string name = run.substr(0, run.find('_'));
    const double lambda_m = run.find("3.7um") != std::string::npos ? 3.7e-6 : 1e-6;
    g_worst_rel = 0;
    metrics::AosatOptions o;
    o.wavelength_m = lambda_m;
    o.psf_size = 512;
    o.zterms = 20;
    o.loop_hz = 1000.0;
    metrics::AosatAccumulator acc(o, kGrid, pupil);
    for (const auto& f : cube(name, pupil)) acc.add(f * 1e-9);
    const JsonValue j = testing::parse_json(json_text(aosat_json(acc.summary()), 1));
    EXPECT_EQ(j.at("pupildiam_px").get<double>(), r.at("pupildiam_px").get<double>()) << run;
    for (const char* k : {"s_psf", "s_wf", "std_wf_nm", "aspp_arcsec"}) expect_close(j.at(k), r.at(k), k, 1e-5, 0.0, run);
    // The static Z6 has a tilt of ~1e-15 mas (round-off) in both.
    for (const char* k : {"ttjit_wf_mas", "ttq90_wf_mas"}) expect_close(j.at(k), r.at(k), k, 1e-5, 1e-9, run);
    for (const char* k : {"ttjit_psf_mas", "ttq90_psf_mas"}) expect_close(j.at(k), r.at(k), k, 0.0, 1e-3, run);
    for (const char* k : {"pist_mean_nm", "pist_std_nm", "ttx_mean_mas", "ttx_std_mas", "tty_mean_mas", "tty_std_mas"})
      expect_close(j.at("frg").at(k), r.at("frg").at(k), std::string("frg.") + k, 1e-5, 1e-6, run);
    for (const char* k : {"modes_mean_nm", "modes_std_nm"})
      expect_close(j.at("zrn").at(k), r.at("zrn").at(k), std::string("zrn.") + k, 1e-5, 1e-5, run);
    for (const char* t : {"tvc_nocor", "tvc_icor"})
      for (const char* k : {"sepvec_arcsec", "tvc_ctrstmean", "tvc_ctrstmin", "tvc_ctrstmax", "raw_ctrstmean", "raw_ctrstmin",
                            "raw_ctrstmax", "estim_corr_time_ms"})
        expect_close(j.at(t).at(k), r.at(t).at(k), std::string(t) + "." + k, 1e-5, 1e-12, run, true);
    std::printf("%-11s worst relative difference to AOSAT %.2e (%s); Gaussian-fit TT jitter %.7f vs %.7f mas\n", run.c_str(),
                g_worst_rel, g_worst_key.c_str(), j.at("ttjit_psf_mas").get<double>(), r.at("ttjit_psf_mas").get<double>());
  }
}

}  // namespace
}  // namespace srtc::io
