#include "srtc/io/json.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <limits>

namespace srtc::io {
namespace {

TEST(Json, NestedDocument) {
  Json doc = Json::object();
  doc.set("name", "metis").set("n", 5352).set("ok", true).set("none", Json());
  Json shape = Json::array();
  shape.push(7).push(5);
  doc.set("shape", shape);
  Json inner = Json::object();
  inner.set("x", 0.5);
  doc.set("inner", inner);
  doc.set("list", Json::array_of(std::vector<int>{1, 2}));
  EXPECT_EQ(doc.dump(0), R"({"name":"metis","n":5352,"ok":true,"none":null,"shape":[7,5],"inner":{"x":0.5},"list":[1,2]})");
  EXPECT_EQ(Json::object().dump(), "{}");
  EXPECT_EQ(Json::array().dump(), "[]");
  const std::string pretty = doc.dump(2);
  EXPECT_NE(pretty.find("\n  \"shape\": [7, 5],\n"), std::string::npos) << pretty;
  EXPECT_NE(pretty.find("\n  \"inner\": {\n    \"x\": 0.5\n  },"), std::string::npos) << pretty;
  doc.set("n", 1);  // replacing keeps the position
  EXPECT_EQ(doc.dump(0).find("\"n\":1"), doc.dump(0).find("\"n\""));
  EXPECT_EQ(doc.find("n")->dump(), "1");
  EXPECT_EQ(doc.find("zzz"), nullptr);
}

TEST(Json, StringsAreEscaped) {
  EXPECT_EQ(Json("a\"b\\c\nd\te\x01").dump(), "\"a\\\"b\\\\c\\nd\\te\\u0001\"");
  EXPECT_EQ(Json("µm").dump(), "\"µm\"");  // UTF-8 passes through
}

TEST(Json, NumbersRoundTrip) {
  for (const double d : {0.1, 1.0 / 3.0, 6.02214076e23, 5e-324, -2.5, 1e21}) {
    const std::string text = Json(d).dump();
    EXPECT_EQ(std::strtod(text.c_str(), nullptr), d) << text;
  }
  EXPECT_EQ(Json(std::numeric_limits<double>::quiet_NaN()).dump(), "null");  // JSON has no NaN
  EXPECT_EQ(Json(-std::numeric_limits<double>::infinity()).dump(), "null");
  EXPECT_EQ(Json(static_cast<long long>(1) << 53).dump(), "9007199254740992");
}

TEST(Json, KindChecks) {
  Json a = Json::array();
  EXPECT_ANY_THROW(a.set("k", 1));
  Json o = Json::object();
  EXPECT_ANY_THROW(o.push(1));
}

}  // namespace
}  // namespace srtc::io
