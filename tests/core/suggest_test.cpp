// edit_distance and closest_match (core/suggest.hpp): the "did you mean" hints of the YAML loader
// and of the CLI.
#include "srtc/core/suggest.hpp"

#include <gtest/gtest.h>

namespace {

TEST(Suggest, EditDistanceCountsInsertionsDeletionsAndSubstitutions) {
  EXPECT_EQ(srtc::edit_distance("", ""), 0u);
  EXPECT_EQ(srtc::edit_distance("abc", ""), 3u);
  EXPECT_EQ(srtc::edit_distance("", "abc"), 3u);
  EXPECT_EQ(srtc::edit_distance("calibrate", "calibrate"), 0u);
  EXPECT_EQ(srtc::edit_distance("clibrate", "calibrate"), 1u);    // insertion
  EXPECT_EQ(srtc::edit_distance("calibrrate", "calibrate"), 1u);  // deletion
  EXPECT_EQ(srtc::edit_distance("kitten", "sitting"), 3u);
  EXPECT_EQ(srtc::edit_distance("ab", "ba"), 2u);  // a transposition is two edits
  // Symmetric.
  EXPECT_EQ(srtc::edit_distance("rotation-deg", "rotaton-dge"), srtc::edit_distance("rotaton-dge", "rotation-deg"));
}

TEST(Suggest, ClosestMatchSuggestsTyposOnly) {
  const std::vector<std::string> names = {"calibrate", "cm", "config", "validate", "pipeline"};
  EXPECT_EQ(srtc::closest_match("clibrate", names).value_or(""), "calibrate");
  EXPECT_EQ(srtc::closest_match("confg", names).value_or(""), "config");
  EXPECT_EQ(srtc::closest_match("valdiate", names).value_or(""), "validate");
  EXPECT_FALSE(srtc::closest_match("xyzzy-frobnicate", names)) << "an unrelated name gets no suggestion";
  EXPECT_FALSE(srtc::closest_match("cm", names)) << "a known name is not a typo";
  EXPECT_FALSE(srtc::closest_match("anything", {}));
  // The allowance grows with the candidate: a third of its length, at least kMinSuggestDistance.
  EXPECT_EQ(srtc::closest_match("--rotaton-dge", {"--rotation-deg", "--out"}).value_or(""), "--rotation-deg");
  EXPECT_FALSE(srtc::closest_match("abcd", {"wxyz"}));
}

}  // namespace
