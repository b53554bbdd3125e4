// ESO 35-layer profiles: the embedded table against the shared CSV, sums, sourced derived
// parameters, zenith scaling and compression invariants.
#include "srtc/atmos/profile.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <cctype>

#include "srtc/core/error.hpp"

namespace srtc::atmos {
namespace {
// The published percentages have at most 0.005 rounding each: 35 layers, |sum - 100| <= 0.175.
constexpr double kSumRounding_pct = kEsoLayers * 0.005;

TEST(Profile, PublishedPercentagesSumTo100WithinRounding) {
  for (int k = 0; k < 5; ++k) {
    double s = 0.0;
    for (const auto& r : eso_35_layer_table()) s += r.pct[k];
    EXPECT_NEAR(s, 100.0, kSumRounding_pct) << "profile " << k;
    double f = 0.0;
    for (const auto& l : eso_layers(static_cast<ProfileName>(k))) f += l.cn2_fraction;
    EXPECT_NEAR(f, 1.0, 1e-12);
  }
}

TEST(Profile, EmbeddedTableEqualsSharedCsv) {
  const auto path = std::filesystem::path(SRTC_SOURCE_DIR) / ".." / "shared" / "data" / "eso_35_layer_profile.csv";
  std::ifstream in(path);
  if (!in) GTEST_SKIP() << "no " << path;
  std::string line;
  int row = 0;
  while (std::getline(in, line)) {
    if (line.empty() || !std::isdigit(static_cast<unsigned char>(line[0]))) continue;
    std::stringstream ss(line);
    std::string cell;
    std::vector<double> v;
    while (std::getline(ss, cell, ',')) v.push_back(std::stod(cell));
    ASSERT_EQ(v.size(), 9u);
    ASSERT_LT(row, kEsoLayers);
    const auto& t = eso_35_layer_table()[row];
    EXPECT_EQ(v[0], row + 1);
    EXPECT_EQ(v[1], t.height_m) << "row " << row;
    for (int k = 0; k < 5; ++k) EXPECT_EQ(v[2 + k], t.pct[k]) << "row " << row << " col " << k;
    EXPECT_EQ(v[7], t.wind_m_s) << "row " << row;
    EXPECT_EQ(v[8], t.wind_dir_deg) << "row " << row;
    ++row;
  }
  EXPECT_EQ(row, kEsoLayers);
}

TEST(Profile, DerivedMomentsMatchPhysicsTable) {
  // physics.md section 4 (3 significant digits): median h = 4414 m, v = 8.76 m/s base, 9.21 scaled;
  // Q4 h = 2923 m, v = 7.15 / 9.79.
  EXPECT_NEAR(height_moment_m(eso_layers(ProfileName::kMedian)), 4414.0, 1.0);
  EXPECT_NEAR(wind_moment_m_s(eso_layers(ProfileName::kMedian, false)), 8.76, 0.005);
  EXPECT_NEAR(wind_moment_m_s(eso_layers(ProfileName::kMedian, true)), 9.21, 0.005);
  EXPECT_NEAR(height_moment_m(eso_layers(ProfileName::kQ4)), 2923.0, 1.0);
  EXPECT_NEAR(wind_moment_m_s(eso_layers(ProfileName::kQ4, false)), 7.15, 0.005);
  EXPECT_NEAR(wind_moment_m_s(eso_layers(ProfileName::kQ4, true)), 9.79, 0.005);
  EXPECT_DOUBLE_EQ(eso_r0_m(ProfileName::kMedian), 0.157);
  EXPECT_DOUBLE_EQ(eso_wind_factor(ProfileName::kQ4), 1.370);
}

TEST(Profile, ZenithScalesHeights) {
  const auto z = at_zenith_angle(eso_layers(ProfileName::kMedian), 60.0);
  EXPECT_NEAR(z.back().height_m, 2.0 * eso_35_layer_table().back().height_m, 1e-9);
  EXPECT_THROW(at_zenith_angle(z, 90.0), InvalidArgument);
}

TEST(Profile, CompressionPreservesTotalCn2AndMoments) {
  const auto full = eso_layers(ProfileName::kMedian);
  for (int n : {1, 2, 5, 10, 20, 34}) {
    const auto c = compress_layers(full, n);
    ASSERT_EQ(static_cast<int>(c.size()), n);
    double s = 0.0;
    for (const auto& l : c) s += l.cn2_fraction;
    EXPECT_NEAR(s, 1.0, 1e-12);  // total Cn2, hence r0, unchanged
    EXPECT_NEAR(height_moment_m(c) / height_moment_m(full), 1.0, 1e-12);
    EXPECT_NEAR(wind_moment_m_s(c) / wind_moment_m_s(full), 1.0, 1e-12);
    for (std::size_t i = 1; i < c.size(); ++i) EXPECT_GT(c[i].height_m, c[i - 1].height_m);
  }
  // One layer: AnisoCADO's single "gendron" layer at 4414 m.
  EXPECT_NEAR(compress_layers(full, 1)[0].height_m, 4414.0, 1.0);
  EXPECT_EQ(compress_layers(full, 35).size(), 35u);
  EXPECT_THROW(compress_layers(full, 0), InvalidArgument);
}

TEST(Profile, EnumRoundTrip) {
  for (auto name : enum_names(ProfileName{})) {
    ProfileName p;
    ASSERT_TRUE(parse(name, p));
    EXPECT_EQ(to_string(p), name);
  }
  ProfileName p;
  EXPECT_FALSE(parse("q5", p));
}

}  // namespace
}  // namespace srtc::atmos
