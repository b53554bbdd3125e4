#include "srtc/geometry/misregistration.hpp"

#include <gtest/gtest.h>

#include <limits>

namespace srtc::geometry {
namespace {

constexpr double kEps = std::numeric_limits<double>::epsilon();

TEST(Misregistration, AppliesMagnifyThenRotateThenShift) {
  Misregistration m;
  m.magnification_x = 2.0;
  m.rotation_deg = 90.0;
  m.shift_x_m = 1.0;
  // (1, 0) -> magnify (2, 0) -> rotate (0, 2) -> shift (1, 2). The other orders give (1, 1) or (0, 4).
  const Eigen::Vector2d q = m.apply({1.0, 0.0});
  EXPECT_NEAR(q.x(), 1.0, 10 * kEps);
  EXPECT_NEAR(q.y(), 2.0, 10 * kEps);
}

TEST(Misregistration, InvertUndoesApply) {
  Misregistration m{0.3, -0.2, 17.0, 1.02, 0.97};
  const Eigen::Vector2d p(3.1, -7.4);
  EXPECT_LT((m.invert(m.apply(p)) - p).norm(), 100 * kEps * p.norm());
  EXPECT_FALSE(m.is_identity());
  EXPECT_TRUE(Misregistration{}.is_identity());
}

TEST(Misregistration, ValidateRejectsNonPositiveMagnification) {
  Misregistration m;
  m.magnification_y = 0.0;
  Problems p;
  m.validate(p, "m4_misregistration");
  ASSERT_EQ(p.size(), 1u);
  EXPECT_EQ(p.items()[0].path, "m4_misregistration.magnification_y");
}

}  // namespace
}  // namespace srtc::geometry
