// The result contract of srtc/core/status.hpp: a report nobody filled says "not run" and is not
// ok; success and ill-conditioning are ok, the failures are not; every status has its text.
#include "srtc/core/status.hpp"

#include <gtest/gtest.h>

#include <set>
#include <string>

namespace srtc {
namespace {

TEST(Report, ADefaultReportIsNotRunAndNotOk) {
  const Report r;
  EXPECT_EQ(r.status, Status::kNotRun);
  EXPECT_FALSE(r.ok());
  EXPECT_EQ(to_string(r.status), "not_run");
  // A derived report (the stages' own figures) inherits the default.
  struct StageFigures : Report {
    double rcond = 0.0;
  };
  EXPECT_FALSE(StageFigures{}.ok());
}

TEST(Report, OnlySuccessAndIllConditioningAreOk) {
  Report r;
  for (const Status s : {Status::kSuccess, Status::kIllConditioned}) {
    r.status = s;
    EXPECT_TRUE(r.ok()) << to_string(s);
  }
  for (const Status s : {Status::kNotRun, Status::kNumericalIssue, Status::kNoConvergence, Status::kInvalidInput}) {
    r.status = s;
    EXPECT_FALSE(r.ok()) << to_string(s);
  }
}

TEST(Status, EveryStatusHasItsOwnText) {
  std::set<std::string> texts;
  for (const Status s : {Status::kNotRun, Status::kSuccess, Status::kIllConditioned, Status::kNumericalIssue,
                         Status::kNoConvergence, Status::kInvalidInput}) {
    const std::string t(to_string(s));
    EXPECT_NE(t, "unknown");
    texts.insert(t);
  }
  EXPECT_EQ(texts.size(), 6u);
}

}  // namespace
}  // namespace srtc
