#include "srtc/io/config.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <set>
#include <tuple>
#include <string>
#include <vector>

#include "io/config_visitors.hpp"
#include "srtc/atmos/profile.hpp"
#include "srtc/core/error.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/sim/true_system.hpp"

namespace srtc::io {
namespace {

/// The ConfigError message of parse_config, or "" when it parses.
std::string error_of(const std::string& yaml) {
  try {
    parse_config(yaml, "test.yaml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

int count_lines_with(const std::string& text, const std::string& needle) {
  int n = 0;
  std::size_t pos = 0;
  while ((pos = text.find(needle, pos)) != std::string::npos) ++n, pos += needle.size();
  return n;
}

TEST(Config, EmptyDocumentIsTheDefaults) {
  const Config c = parse_config("", "empty");
  EXPECT_EQ(canonical_text(c), canonical_text(Config{}));
  EXPECT_EQ(parse_config("# only a comment\n").wfs.grid.n_subapertures, Config{}.wfs.grid.n_subapertures);
}

TEST(Config, ReadsNestedAndInlineKeys) {
  const Config c = parse_config(
      "name: lite\n"
      "wfs:\n  n_subapertures: 40\n  wavelength_m: 1.65e-6\n"
      "pupil:\n  spider_widths_m: [0.5, 0.51, 0.52, 0.53, 0.54, 0.55]\n  missing_segments: [3, 7]\n"
      "  bowl_correction: false\n");
  EXPECT_EQ(c.name, "lite");
  EXPECT_EQ(c.wfs.grid.n_subapertures, 40);  // grid keys sit directly under wfs:
  EXPECT_EQ(c.wfs.wavelength_m, 1.65e-6);
  EXPECT_EQ(c.pupil.spider_widths_m.size(), 6u);
  EXPECT_EQ(c.pupil.spider_widths_m[5], 0.55);
  EXPECT_EQ(c.pupil.missing_segments, (std::vector<int>{3, 7}));
  EXPECT_FALSE(c.pupil.bowl_correction);
  // Untouched keys keep their defaults.
  EXPECT_EQ(c.m4.actuators_per_petal, Config{}.m4.actuators_per_petal);
}

TEST(Config, EveryProblemIsReportedInOneError) {
  const std::string yaml =
      "wfs:\n"
      "  n_subapertures: \"abc\"\n"       // wrong type
      "  grid_span_m: -1\n"               // range
      "  n_subaperture: 40\n"             // unknown key (typo)
      "pupil:\n"
      "  spider_angles_deg: [30, x, 150]\n"  // wrong element type
      "  gap_m: [1, 2]\n"                 // list for a number
      "vdm: 3\n"                          // section that is not a mapping
      "m4:\n  pitch_m: 0\n"               // range
      "turbulence_zoo: {}\n";             // unknown section
  const std::string msg = error_of(yaml);
  ASSERT_FALSE(msg.empty());
  EXPECT_NE(msg.find("wfs.n_subapertures: \"abc\" (must be an integer)"), std::string::npos) << msg;
  EXPECT_NE(msg.find("wfs.grid_span_m: -1 (must be > 0)"), std::string::npos) << msg;
  EXPECT_NE(msg.find("wfs.n_subaperture: \"40\" (unknown key; did you mean wfs.n_subapertures?)"), std::string::npos) << msg;
  EXPECT_NE(msg.find("pupil.spider_angles_deg[1]: \"x\" (must be a number)"), std::string::npos) << msg;
  EXPECT_NE(msg.find("pupil.gap_m: [1, 2] (must be a number)"), std::string::npos) << msg;
  EXPECT_NE(msg.find("vdm: \"3\" (must be a mapping of keys)"), std::string::npos) << msg;
  EXPECT_NE(msg.find("m4.pitch_m: 0 (must be in [0.001, 100] m)"), std::string::npos) << msg;
  EXPECT_NE(msg.find("turbulence_zoo: {} (unknown key)"), std::string::npos) << msg;
  EXPECT_NE(msg.find("test.yaml: 8 problems"), std::string::npos) << msg;
  // The field with the wrong type keeps its (valid) default: no extra range line for it.
  EXPECT_EQ(count_lines_with(msg, "wfs.n_subapertures:"), 1) << msg;
}

TEST(Config, RangeProblemsCarryTheRule) {
  const std::string msg = error_of("wfs:\n  n_subapertures: -3\n");
  EXPECT_NE(msg.find("wfs.n_subapertures: -3 (must be >= 2)"), std::string::npos) << msg;
}

TEST(Config, StrictScalarTypes) {
  // Quoted numbers are strings, "yes" is not a bool, 2.5 is not an integer, 3e9 overflows int.
  EXPECT_NE(error_of("wfs:\n  n_subapertures: \"40\"\n").find("must be an integer"), std::string::npos);
  EXPECT_NE(error_of("wfs:\n  n_subapertures: 2.5\n").find("must be an integer"), std::string::npos);
  EXPECT_NE(error_of("wfs:\n  n_subapertures: 3000000000\n").find("must be an integer"), std::string::npos);
  EXPECT_NE(error_of("pupil:\n  bowl_correction: yes\n").find("must be true or false"), std::string::npos);
  EXPECT_NE(error_of("wfs:\n  wavelength_m: ~\n").find("must be a number"), std::string::npos);
  EXPECT_NE(error_of("name: [a]\n").find("must be a string"), std::string::npos);
  // Integers are numbers; a single value stands for a one-element list.
  EXPECT_EQ(parse_config("validation:\n  n_frames: 2\n  warmup_frames: 1\n").validation.n_frames, 2);
  EXPECT_EQ(parse_config("m4:\n  pitch_m: 2\n").m4.pitch_m, 2.0);
  EXPECT_EQ(parse_config("pupil:\n  spider_widths_m: 0.5\n").pupil.spider_widths_m, std::vector<double>{0.5});
}

TEST(Config, DuplicateKeysAndBadNames) {
  EXPECT_NE(error_of("wfs:\n  n_subapertures: 40\n  n_subapertures: 50\n").find("wfs.n_subapertures: \"50\" (duplicate key)"),
            std::string::npos);
  EXPECT_NE(error_of("name: \"a/b\"\n").find("name: \"a/b\""), std::string::npos);
  EXPECT_NE(error_of("name: \"\"\n").find("name: \"\""), std::string::npos);
}

TEST(Config, SyntaxErrorNamesTheLine) {
  const std::string msg = error_of("wfs:\n  n_subapertures: [40\n");
  EXPECT_NE(msg.find("test.yaml: invalid YAML at line"), std::string::npos) << msg;
  EXPECT_NE(error_of("- 1\n- 2\n").find("must be a mapping of sections"), std::string::npos);
  EXPECT_NE(error_of("a: 1\n---\nb: 2\n").find("one YAML document"), std::string::npos);
  EXPECT_NE(error_of("a: 1\n---\nb: 2\n---\nc: 3\n").find("3 documents"), std::string::npos);
}

// yaml-cpp 0.7's LoadAll never returns on a ',' outside a flow collection (it reports an empty
// document at the same place for ever, growing without bound): found by the config fuzzer. Each
// of these must be refused at once, naming the position of the comma.
TEST(Config, StrayCommaIsRefusedNotAHang) {
  const std::string fuzz_finding = ", 0.5, 0.5,\n  iderdh_itws_: null\n\x8a\x9e\x93\x98" "dation: {}\n";
  for (const auto& [text, where] : std::vector<std::pair<std::string, std::string>>{
           {",", "line 1, column 1"},
           {fuzz_finding, "line 1, column 1"},
           {"\"x\",\n", "line 1, column 4"},
           {"  , a\n", "line 1, column 3"}}) {
    const std::string msg = error_of(text);
    EXPECT_NE(msg.find("test.yaml: invalid YAML at " + where), std::string::npos) << msg;
    EXPECT_NE(msg.find("outside a flow collection"), std::string::npos) << msg;
  }
  // Commas inside flow collections and inside plain scalars stay valid.
  EXPECT_EQ(parse_config("pupil:\n  spider_widths_m: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5]\n").pupil.spider_widths_m.size(), 6u);
  EXPECT_EQ(parse_config("m4:\n  positions_fits: a,b.fits\n").m4.positions_fits, "a,b.fits");
}

TEST(Config, MissingFileIsAnIoError) {
  EXPECT_THROW(load_config("/nonexistent/srtc.yaml"), IoError);
}

TEST(Config, ResolvedYamlRoundTripsExactly) {
  Config c;
  c.name = "round-trip_1.0";
  c.wfs.wavelength_m = 1e-6 / 3.0;  // needs all 17 digits
  c.pupil.gap_m = 4e-3;
  c.pupil.rotation_deg = -0.0;
  c.pupil.spider_widths_m = {0.1, 0.2, std::nextafter(0.3, 1.0), 0.4, 0.5, 0.6};
  c.pupil.missing_segments = {};
  c.m4.pitch_m = 2.0 / 3.0;  // 17 digits
  c.m4.positions_fits = "a \"b\"\\c\n.fits";  // quotes, backslash, newline
  const Config back = parse_config(to_yaml(c), "resolved");
  EXPECT_EQ(canonical_text(back), canonical_text(c));
  EXPECT_EQ(back.name, c.name);
  EXPECT_EQ(back.wfs.wavelength_m, c.wfs.wavelength_m);
  EXPECT_EQ(back.pupil.spider_widths_m[2], c.pupil.spider_widths_m[2]);
  EXPECT_EQ(back.m4.positions_fits, c.m4.positions_fits);
  // Every field appears in the resolved text with its default (one line per field).
  const std::string yaml = to_yaml(Config{});
  EXPECT_NE(yaml.find("  n_subapertures: 90"), std::string::npos);
  EXPECT_NE(yaml.find("  pitch_m: 0.5"), std::string::npos);
}

TEST(Config, JsonHasEverySectionAndValue) {
  const std::string json = to_json(Config{});
  EXPECT_NE(json.find("\"wfs\": {"), std::string::npos);
  EXPECT_NE(json.find("\"n_subapertures\": 90"), std::string::npos);
  EXPECT_EQ(parse_json(json, "to_json").at("pupil").at("spider_angles_deg"),
            Json::array({30.0, 90.0, 150.0, 210.0, 270.0, 330.0}))
      << json;
  EXPECT_EQ(count_lines_with(json, "{"), count_lines_with(json, "}"));
  const auto entries = detail::flatten_options(Config{});
  int sections = 0;
  for (const auto& e : entries) sections += e.is_section;
  EXPECT_EQ(count_lines_with(json, "{"), sections + 1);  // one object per section, plus the root
}

TEST(Config, HashIgnoresOrderCommentsAndName) {
  const Config a = parse_config("wfs:\n  n_subapertures: 40\n  wavelength_m: 2.2e-6\nm4:\n  pitch_m: 1.125\n");
  const Config b = parse_config(
      "# the same system written differently\nm4: {pitch_m: 1.1250}   # comment\n"
      "name: another\nwfs:\n  wavelength_m: 0.0000022\n  n_subapertures: +40\n");
  EXPECT_EQ(config_hash(a), config_hash(b));
  EXPECT_EQ(config_hash(a).size(), 16u);
  Config c = a;
  c.m4.pitch_m = std::nextafter(1.125, 2.0);  // one ulp
  EXPECT_NE(config_hash(a), config_hash(c));
  c = a;
  c.pupil.missing_segments = {1};
  EXPECT_NE(config_hash(a), config_hash(c));
}

TEST(Config, SectionHashFollowsOnlyItsSections) {
  const Config a;
  Config b = a;
  b.m4.coupling = 0.3;  // M4 does not affect the VDM interaction matrix
  EXPECT_EQ(section_hash(a, {"pupil", "wfs", "vdm"}), section_hash(b, {"pupil", "wfs", "vdm"}));
  EXPECT_NE(config_hash(a), config_hash(b));
  b = a;
  b.vdm.push_amplitude_m = 20e-9;
  EXPECT_NE(section_hash(a, {"pupil", "wfs", "vdm"}), section_hash(b, {"pupil", "wfs", "vdm"}));
  EXPECT_NE(section_hash(a, {"pupil"}), section_hash(a, {"pupil", "wfs"}));
  EXPECT_THROW(section_hash(a, {"pupil", "nope"}), InvalidArgument);
}

TEST(Config, ReferenceListsEveryField) {
  const std::string md = config_reference_markdown();
  int fields = 0;
  for (const auto& e : detail::flatten_options(Config{})) {
    if (e.is_section) continue;
    ++fields;
    EXPECT_NE(md.find("| `" + e.path + "` |"), std::string::npos) << e.path;
  }
  EXPECT_EQ(count_lines_with(md, "\n| `"), fields);
  EXPECT_NE(md.find("| `wfs.n_subapertures` | integer | `90` |"), std::string::npos);
}

TEST(Config, ExamplesLoad) {
  const Config full = load_config(std::string(SRTC_SOURCE_DIR) + "/examples/metis.yaml");
  const Config lite = load_config(std::string(SRTC_SOURCE_DIR) + "/examples/metis-lite.yaml");
  // examples/metis.yaml is the baseline: all defaults except the per-angle petal correction of
  // its envelope calibration, which it enables (off by default: libsrtc/doc/simulation.md, "The petal channel").
  EXPECT_EQ(full.fitting.petal_correction, fitting::PetalModes::kPiston);
  Config baseline;
  baseline.fitting.petal_correction = fitting::PetalModes::kPiston;
  EXPECT_EQ(config_hash(full), config_hash(baseline)) << "examples/metis.yaml is the baseline (all other defaults)";
  EXPECT_EQ(lite.fitting.petal_correction, fitting::PetalModes::kNone);
  EXPECT_EQ(lite.wfs.grid.n_subapertures, 40);
  EXPECT_EQ(lite.calibration.pupil, calibration::CalibrationPupil::kTable);  // the main job uses an angle table
  EXPECT_EQ(lite.calibration.table_step_deg, 1.0);
  EXPECT_EQ(lite.m4.pitch_m, 1.125);
  // M4 proportionally coarser: 892 (40/90)^2 actuators per petal, rounded.
  EXPECT_EQ(lite.m4.actuators_per_petal, static_cast<int>(std::lround(892.0 * (40.0 / 90.0) * (40.0 / 90.0))));
  // The same ELT pupil but for the spiders' width, scaled with the subapertures (below).
  Config lite_pupil = lite;
  lite_pupil.pupil.spider_widths_m = full.pupil.spider_widths_m;
  EXPECT_EQ(section_hash(lite_pupil, {"pupil"}), section_hash(full, {"pupil"}));
}

// The super hero examples (libsrtc/doc/simulation.md, "Super hero"): the calibration of their base
// example (only the validation, controller and CCS sections differ), every error of the study's
// table on, and 3 flowers of 21 segments clear of the spiders missing in the true pupil only.
TEST(Config, SuperHeroExamplesShareTheirBaseCalibrationAndSetEveryError) {
  const std::string dir = std::string(SRTC_SOURCE_DIR) + "/examples/";
  for (const auto& [hero_file, base_file, subaperture_m] :
       {std::tuple<const char*, const char*, double>{"metis-superhero.yaml", "metis.yaml", 40.0 / 90.0},
        {"metis-superhero-lite.yaml", "metis-lite.yaml", 1.0}}) {
    SCOPED_TRACE(hero_file);
    const Config hero = load_config(dir + hero_file), base = load_config(dir + base_file);
    EXPECT_EQ(calibration_hash(hero), calibration_hash(base));
    EXPECT_EQ(section_hash(hero, {"m4_misregistration"}), section_hash(base, {"m4_misregistration"}));
    const sim::SimOptions& v = hero.validation;
    EXPECT_LT(hero.controller.leakage, 1.0);
    EXPECT_TRUE(hero.ccs.enabled);
    EXPECT_FALSE(v.vibration_frequency_hz.empty());
    EXPECT_EQ(v.ncpa_water_vapour_rms_nm, 130.0);
    EXPECT_GT(v.true_m4_coupling, 0.0);
    EXPECT_GT(v.true_m4_gain_error_rms, 0.0);
    EXPECT_GT(v.true_m4_shape_error_rms, 0.0);
    EXPECT_FALSE(v.use_config_misregistration);
    EXPECT_EQ(v.m4_misregistration.rotation_deg, 0.2);
    EXPECT_NEAR(v.m4_misregistration.shift_x_m, 0.2 * subaperture_m, 1e-3 * subaperture_m);
    EXPECT_EQ(v.modulation_error_lambda_over_d, 0.2);
    EXPECT_EQ(v.pupil_face_shift_px, 0.14);
    EXPECT_EQ(v.initial_petal_pattern, "single");
    EXPECT_EQ(v.initial_petal_amplitude_nm, 250.0);
    // 3 flowers = 21 segments, none under a spider: the true pupil loses their whole polygons.
    const geometry::ElPupil cal(hero.pupil);
    const geometry::ElPupil truth(sim::true_pupil_options(hero.pupil, v.true_missing_segments, v.true_missing_flowers));
    ASSERT_EQ(v.true_missing_flowers.size(), 3u);
    EXPECT_EQ(cal.n_segments() - truth.n_segments(), 21);
    std::set<int> removed;
    for (const auto& sg : cal.segments()) removed.insert(sg.index);
    for (const auto& sg : truth.segments()) removed.erase(sg.index);
    double polygons = 0;
    for (int idx : removed) {
      const auto& c = cal.all_segments()[static_cast<std::size_t>(idx)].corners_m;
      double a = 0;
      for (int k = 0; k < 6; ++k) a += c(0, k) * c(1, (k + 1) % 6) - c(0, (k + 1) % 6) * c(1, k);
      polygons += 0.5 * std::abs(a);
    }
    EXPECT_NEAR(cal.area_m2() - truth.area_m2(), polygons, 1e-9 * cal.area_m2());
  }
}

// metis-lite must be METIS scaled, not METIS made harder: the PWFS and the M4 fit work in the
// regime set by subaperture / r0 and M4 pitch / r0 (at the WFS wavelength). With METIS's r0 on
// 1 m subapertures and a 1.125 m M4 pitch, metis-lite had 2.25 x METIS's d / r0 (0.9 rad rms of
// residual at 2.2 um instead of ~0.4): the PWFS then reads the petal steps with 30-60 % of its
// flat-wavefront gain plus a bias from the rest of the residual, and the loop lost the petals at
// every angle with every CM (libsrtc/doc/simulation.md, "The petal channel"). Scaling r0 by the
// pitch ratio keeps both ratios (the sample systems of the tests do the same).
TEST(Config, MetisLiteKeepsTheRegimeOfMetis) {
  const Config full = load_config(std::string(SRTC_SOURCE_DIR) + "/examples/metis.yaml");
  const Config lite = load_config(std::string(SRTC_SOURCE_DIR) + "/examples/metis-lite.yaml");
  const auto r0 = [](const Config& c) {
    return c.atmosphere.r0_m > 0 ? c.atmosphere.r0_m : atmos::eso_r0_m(c.atmosphere.profile);
  };
  const auto sub = [](const Config& c) { return c.wfs.grid.grid_span_m / c.wfs.grid.n_subapertures; };
  EXPECT_NEAR((sub(lite) / r0(lite)) / (sub(full) / r0(full)), 1.0, 0.02) << "subaperture / r0";
  EXPECT_NEAR((lite.m4.pitch_m / r0(lite)) / (full.m4.pitch_m / r0(full)), 1.0, 0.02) << "M4 pitch / r0";
  // A spider wider than a subaperture, as in METIS (0.54 m over 0.444 m): with 1 m subapertures
  // and the real 0.54 m spiders a spider 3 deg off the pixel rows lay inside one row of
  // subapertures, a petal-sensing geometry METIS never has, and the loop lost the petals at 27
  // and 33 deg (libsrtc/doc/simulation.md, "The petal channel").
  const auto spider = [](const Config& c) { return c.pupil.spider_widths_m.front(); };
  EXPECT_NEAR((spider(lite) / sub(lite)) / (spider(full) / sub(full)), 1.0, 0.02) << "spider width / subaperture";
  EXPECT_GT(spider(lite), sub(lite));
  EXPECT_EQ(lite.wfs.wavelength_m, full.wfs.wavelength_m);
  EXPECT_EQ(lite.atmosphere.zenith_deg, full.atmosphere.zenith_deg);
}

// The visitors are generic: a test-only struct with an enum, string lists and a nested section.
enum class Colour { kRed, kGreen };
constexpr EnumName<Colour> kColourNames[] = {{Colour::kRed, "red"}, {Colour::kGreen, "green"}};
std::string_view to_string(Colour c) { return enum_to_string(c, kColourNames); }
bool parse(std::string_view s, Colour& c) { return enum_parse(s, c, kColourNames); }
std::vector<std::string_view> enum_names(Colour) { return enum_names_of(kColourNames); }

struct Inner {
  std::vector<std::string> labels = {"a", "b"};
  unsigned count = 3;
  template <class V>
  void visit_fields(V& v) {
    v.field("labels", labels, "Labels.");
    v.field("count", count, "Count.");
  }
};
struct Outer {
  Colour colour = Colour::kRed;
  std::vector<Colour> palette = {Colour::kGreen};
  float gain = 0.5f;
  Inner inner;
  template <class V>
  void visit_fields(V& v) {
    v.field("colour", colour, "Colour.");
    v.field("palette", palette, "Palette.");
    v.field("gain", gain, "Gain.");
    v.section("inner", inner, "Nested.");
  }
};

TEST(ConfigVisitors, EnumsListsAndNestedSections) {
  Outer o;
  Problems problems;
  detail::read_options(YAML::Load("colour: green\npalette: [red, green]\ninner: {labels: [x], count: 7}\n"), o, problems);
  EXPECT_TRUE(problems.empty()) << problems.to_string();
  EXPECT_EQ(o.colour, Colour::kGreen);
  EXPECT_EQ(o.palette, (std::vector<Colour>{Colour::kRed, Colour::kGreen}));
  EXPECT_EQ(o.inner.labels, std::vector<std::string>{"x"});
  EXPECT_EQ(o.inner.count, 7u);

  Outer bad;
  Problems p2;
  detail::read_options(YAML::Load("colour: blue\npalette: [red, 1]\ninner: {count: -1, extra: 0}\n"), bad, p2);
  const std::string text = p2.to_string();
  EXPECT_EQ(p2.size(), 4u) << text;
  EXPECT_NE(text.find("colour: \"blue\" (must be one of: red, green)"), std::string::npos) << text;
  EXPECT_NE(text.find("palette[1]: \"1\" (must be one of: red, green)"), std::string::npos) << text;
  EXPECT_NE(text.find("inner.count: \"-1\" (must be an integer)"), std::string::npos) << text;
  EXPECT_NE(text.find("inner.extra: \"0\" (unknown key)"), std::string::npos) << text;

  const auto entries = detail::flatten_options(o);
  ASSERT_EQ(entries.size(), 6u);  // 3 fields, the section, 2 nested fields
  EXPECT_EQ(entries[0].yaml, "green");
  EXPECT_EQ(entries[0].type, "one of: red, green");
  EXPECT_EQ(entries[1].yaml, "[red, green]");
  EXPECT_EQ(entries[2].yaml, "0.5");
  EXPECT_EQ(entries[4].path, "inner.labels");
  EXPECT_EQ(entries[4].yaml, "[\"x\"]");
}

TEST(ConfigVisitors, DoublesPrintRoundTrip) {
  for (const double d : {0.1, 1.0 / 3.0, 2.2e-6, 1e-300, 5e-324, 1e300, 40.0, -7.25}) {
    const std::string text = detail::yaml_scalar(d);
    double back = 0;
    ASSERT_TRUE(detail::parse_floating(text, back)) << text;
    EXPECT_EQ(back, d) << text;
    EXPECT_NE(text.find_first_of(".e"), std::string::npos) << text;  // reads back as a number
  }
  EXPECT_EQ(detail::yaml_scalar(std::numeric_limits<double>::infinity()), ".inf");
  double inf = 0;
  EXPECT_TRUE(detail::parse_floating("-.inf", inf));
  EXPECT_EQ(inf, -std::numeric_limits<double>::infinity());
}


// ---- issue 11: finite values, physical ranges, CR-only files, null lists (regression tests) ----

/// YAML text setting the key at a dotted path ("validation.thresholds.min_strehl") to value.
std::string yaml_at(const std::string& path, const std::string& value) {
  std::string out, indent;
  std::size_t start = 0;
  for (std::size_t dot; (dot = path.find('.', start)) != std::string::npos; start = dot + 1) {
    out += indent + path.substr(start, dot - start) + ":\n";
    indent += "  ";
  }
  return out + indent + path.substr(start) + ": " + value + "\n";
}

TEST(ConfigReliability, EveryNumberKeyRefusesNanInfAndSubnormals) {
  int keys = 0;
  for (const auto& e : detail::flatten_options(Config{})) {
    const bool list = e.type == "list of number";
    if (e.type != "number" && !list) continue;
    ++keys;
    for (const std::string v : {".nan", ".inf", "-.inf", "1e-310"}) {
      const std::string text = error_of(yaml_at(e.path, list ? "[" + v + "]" : v));
      const std::string where = e.path + (list ? "[0]" : "") + ": ";
      EXPECT_NE(text.find(where), std::string::npos) << e.path << " = " << v << ": " << text;
      EXPECT_NE(text.find(v == "1e-310" ? "subnormal" : "must be a finite number"), std::string::npos)
          << e.path << " = " << v << ": " << text;
      EXPECT_EQ(count_lines_with(text, e.path), 1) << e.path << " = " << v << ": one line per mistake\n" << text;
    }
  }
  EXPECT_GE(keys, 70);  // every number key of the configuration was tried (73 at the time of issue 11)
}

TEST(ConfigReliability, LayoutKeysHavePhysicalRanges) {
  // srtc geometry never returned for these (issue 11, item 6): refused when loading.
  for (const std::string v : {"1e308", "1e-300", "0.0001", "1000"}) {
    const std::string text = error_of("m4:\n  pitch_m: " + v + "\n");
    EXPECT_NE(text.find("m4.pitch_m: "), std::string::npos) << v << ": " << text;
  }
  EXPECT_NE(error_of("m4:\n  inner_radius_m: 1e308\n").find("m4.inner_radius_m: 1e+308 (must be <= 1000 x pitch_m"),
            std::string::npos)
      << error_of("m4:\n  inner_radius_m: 1e308\n");
  EXPECT_NE(error_of("m4:\n  actuators_per_petal: 2000000000\n").find("m4.actuators_per_petal: "), std::string::npos);
  EXPECT_NE(error_of("m4:\n  n_petals: 100000\n").find("m4.n_petals: "), std::string::npos);
  EXPECT_NE(error_of("wfs:\n  n_subapertures: 100000\n").find("wfs.n_subapertures: "), std::string::npos);
  EXPECT_NE(error_of("wfs:\n  wavelength_m: 1e-30\n").find("wfs.wavelength_m: 1e-30 (must be in"), std::string::npos);
  EXPECT_NE(error_of("wfs:\n  frame_rate_hz: 1e300\n").find("wfs.frame_rate_hz: "), std::string::npos);
  EXPECT_NE(error_of("wfs:\n  noise:\n    throughput: 0\n").find("wfs.noise.throughput: 0 (must be in (0, 1])"),
            std::string::npos);
  EXPECT_NE(error_of("wfs:\n  n_threads: 1000000\n").find("wfs.n_threads: "), std::string::npos);
  EXPECT_NE(error_of("calibration:\n  n_threads: 1000000\n").find("calibration.n_threads: "), std::string::npos);
  EXPECT_NE(error_of("validation:\n  n_frames: 2000000000\n").find("validation.n_frames: "), std::string::npos);
  // Segment indices within the ring (798 segments by default).
  const std::string seg = error_of("pupil:\n  missing_segments: [3, 798]\n  missing_flowers: [-1]\n");
  EXPECT_NE(seg.find("pupil.missing_segments[1]: 798 (must be in [0, 797])"), std::string::npos) << seg;
  EXPECT_EQ(seg.find("missing_segments[0]"), std::string::npos) << seg;
  EXPECT_NE(seg.find("pupil.missing_flowers[0]: -1 (must be in [0, 797])"), std::string::npos) << seg;
  // The defaults and the shipped examples stay valid (Config.ExamplesLoad loads every example).
  EXPECT_EQ(error_of(""), "");
  EXPECT_EQ(error_of("pupil:\n  missing_segments: [797]\nm4:\n  pitch_m: 0.001\n  inner_radius_m: 1.0\n"), "");
}

TEST(ConfigReliability, CrOnlyLineEndingsReadAsLines) {
  // A classic-Mac file starting with a comment was one comment line: the default full METIS.
  const Config cr = parse_config("# my system\rname: lite\rm4:\r  pitch_m: 0.7\r", "cr.yaml");
  EXPECT_EQ(cr.name, "lite");
  EXPECT_EQ(cr.m4.pitch_m, 0.7);
  const Config crlf = parse_config("# my system\r\nname: lite\r\nm4:\r\n  pitch_m: 0.7\r\n", "crlf.yaml");
  EXPECT_EQ(canonical_text(crlf), canonical_text(cr));
  EXPECT_EQ(crlf.name, "lite");
  // Line numbers of errors count CR breaks.
  const std::string text = error_of("# c\rwfs:\r  n_subapertures: [\r");
  EXPECT_NE(text.find("line"), std::string::npos) << text;
}

TEST(ConfigReliability, NullIsNotAList) {
  for (const std::string v : {"", "~", "null"}) {
    const std::string text = error_of("pupil:\n  missing_segments: " + v + "\n");
    EXPECT_NE(text.find("pupil.missing_segments: null (must be a list of integer values (write [] for an empty list))"),
              std::string::npos)
        << "'" << v << "': " << text;
  }
  EXPECT_TRUE(parse_config("pupil:\n  missing_segments: []\n").pupil.missing_segments.empty());
  EXPECT_NE(error_of("pupil:\n  spider_widths_m: [0.5, ~]\n").find("pupil.spider_widths_m[1]: null"), std::string::npos);
}

}  // namespace
}  // namespace srtc::io
