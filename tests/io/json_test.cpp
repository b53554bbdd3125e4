#include "srtc/io/json.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <limits>
#include <vector>

#include "srtc/core/error.hpp"

namespace srtc::io {
namespace {

// io::Json is nlohmann's ordered_json: these tests pin what srtc's documents rely on (key order,
// one-line and pretty text, number round trip, NaN as null, escaping, strict reading).

TEST(Json, ObjectsKeepInsertionOrder) {
  Json doc = Json::object();
  doc["name"] = "metis";
  doc["n"] = 5352;
  doc["ok"] = true;
  doc["none"] = Json();
  doc["shape"] = Json::array({7, 5});
  doc["inner"] = Json{{"x", 0.5}};
  doc["list"] = Json(std::vector<int>{1, 2});
  EXPECT_EQ(json_text(doc), R"({"name":"metis","n":5352,"ok":true,"none":null,"shape":[7,5],"inner":{"x":0.5},"list":[1,2]})");
  EXPECT_EQ(json_text(Json::object()), "{}");
  EXPECT_EQ(json_text(Json::array()), "[]");
  const std::string pretty = json_text(doc, 2);
  EXPECT_NE(pretty.find("\n  \"inner\": {\n    \"x\": 0.5\n  },"), std::string::npos) << pretty;
  doc["n"] = 1;  // replacing keeps the position
  EXPECT_EQ(json_text(doc).find("\"n\":1"), json_text(doc).find("\"n\""));
  EXPECT_FALSE(doc.contains("zzz"));
}

TEST(Json, StringsAreEscaped) {
  EXPECT_EQ(json_quote("a\"b\\c\nd\te\x01"), "\"a\\\"b\\\\c\\nd\\te\\u0001\"");
  EXPECT_EQ(json_quote("µm"), "\"µm\"");  // UTF-8 passes through
  // Invalid UTF-8 (a Latin-1 path) does not throw: the byte becomes U+FFFD.
  EXPECT_EQ(json_text(Json("caf\xe9")), "\"caf\xef\xbf\xbd\"");
}

TEST(Json, NumbersRoundTrip) {
  for (const double d : {0.1, 1.0 / 3.0, 6.02214076e23, 5e-324, -2.5, 1e21, 40.0}) {
    const std::string text = json_text(Json(d));
    EXPECT_EQ(std::strtod(text.c_str(), nullptr), d) << text;
    EXPECT_EQ(parse_json(text, "test").get<double>(), d) << text;
  }
  EXPECT_EQ(json_text(Json(std::numeric_limits<double>::quiet_NaN())), "null");  // JSON has no NaN
  EXPECT_EQ(json_text(Json(-std::numeric_limits<double>::infinity())), "null");
  EXPECT_EQ(json_text(Json(static_cast<long long>(1) << 53)), "9007199254740992");
  // format_double (hashes, messages): shortest text, no forced ".0".
  EXPECT_EQ(format_double(40.0), "40");
  EXPECT_EQ(format_double(1e-7), "1e-07");
  EXPECT_EQ(format_double(std::numeric_limits<double>::quiet_NaN()), "nan");
}

TEST(Json, ParseIsStrictAndNamesTheSource) {
  EXPECT_EQ(parse_json(" {\"a\": [1, -2.5e-3, true, null, \"x\\n\"]}\n", "t").at("a").size(), 5u);
  for (const char* bad : {"{\"a\": nan}", "{\"a\": 1}\n{\"b\": 2}", "{\"a\": 1,}", "// c\n{}", ""}) {
    try {
      parse_json(bad, "summary.json");
      ADD_FAILURE() << "accepted: " << bad;
    } catch (const IoError& e) {
      EXPECT_NE(std::string(e.what()).find("summary.json"), std::string::npos) << e.what();
    }
  }
}

}  // namespace
}  // namespace srtc::io
