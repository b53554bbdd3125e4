#include "srtc/io/provenance.hpp"

#include <gtest/gtest.h>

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

}  // namespace
}  // namespace srtc::io
