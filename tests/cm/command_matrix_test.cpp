// Tests of srtc/cm/command_matrix.hpp.
#include "srtc/cm/command_matrix.hpp"

#include <gtest/gtest.h>

#include "srtc/core/error.hpp"

namespace srtc::cm {
namespace {

TEST(CommandMatrix, KindRoundTrip) {
  for (CmKind k : {CmKind::kModal, CmKind::kZonal}) {
    CmKind back;
    ASSERT_TRUE(parse(to_string(k), back));
    EXPECT_EQ(back, k);
  }
  CmKind k;
  EXPECT_FALSE(parse("diagonal", k));
  EXPECT_EQ(enum_names(CmKind{}).size(), 2u);
}

TEST(CommandMatrix, MismatchedProvenanceIsRefusedWithTheBothHashes) {
  EXPECT_NO_THROW(check_provenance("calibration", "aaaa", "aaaa"));
  try {
    check_provenance("calibration DIR", "aaaa", "bbbb");
    FAIL() << "no exception";
  } catch (const ConfigError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("aaaa"), std::string::npos);
    EXPECT_NE(msg.find("bbbb"), std::string::npos);
    EXPECT_EQ(e.category(), ErrorCategory::kInvalidConfiguration);  // CLI exit code 3
  }
}

}  // namespace
}  // namespace srtc::cm
