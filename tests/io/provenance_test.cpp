#include "srtc/io/provenance.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <regex>

#include "srtc/core/version.hpp"

namespace srtc::io {
namespace {

TEST(Provenance, FilledFromThisBuild) {
  const Provenance p = make_provenance("0123456789abcdef", {{"alpha", "0.1"}});
  EXPECT_EQ(p.srtc_version, srtc::version());
  EXPECT_EQ(p.git_revision, srtc::git_revision());
  EXPECT_EQ(p.config_hash, "0123456789abcdef");
  EXPECT_EQ(p.options.at("alpha"), "0.1");
  // UTC ISO 8601 with seconds and the Z suffix.
  EXPECT_TRUE(std::regex_match(p.created_utc, std::regex(R"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ)"))) << p.created_utc;
}

TEST(Provenance, OptionTextReadsBackToTheSameDouble) {
  // push_amplitude_m 5e-8 was stored as std::to_string's "0.000000": the value was lost.
  EXPECT_EQ(option_text(5e-8), "5e-08");
  EXPECT_EQ(option_text(0.1), "0.1");
  const double values[] = {5e-8, 0.1, 1.0 / 3.0, 2.2e-6, -12.5, 1e-300, 4.9e-324, 1.7976931348623157e308,
                           std::nextafter(0.1, 1.0), 123456789.123456789, 0.0};
  for (double v : values) {
    const std::string t = option_text(v);
    const double back = std::strtod(t.c_str(), nullptr);
    EXPECT_EQ(std::memcmp(&back, &v, sizeof v), 0) << v << " -> '" << t << "'";
  }
  EXPECT_EQ(option_text(-0.0), "-0");
  EXPECT_EQ(option_text(std::numeric_limits<double>::infinity()), "inf");
  EXPECT_EQ(option_text(-std::numeric_limits<double>::infinity()), "-inf");
  EXPECT_EQ(option_text(std::numeric_limits<double>::quiet_NaN()), "nan");
}

}  // namespace
}  // namespace srtc::io
