// srtc/io/sweep.hpp: sweep files, case enumeration, the KPPs of a summary.json, the table.
#include "srtc/io/sweep.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "io/temp_dir.hpp"
#include "srtc/core/error.hpp"
#include "srtc/io/atomic_file.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/json.hpp"

namespace srtc::io {
namespace {

const char* kTwoAxes = R"(base:
  name: tiny
  wfs: {n_subapertures: 16}
set: {validation.use_config_misregistration: false, validation.n_frames: 30, validation.warmup_frames: 5}
vary:
  - {key: validation.m4_misregistration.rotation_deg, range: "0:0.5:0.25", unit: deg}
  - {key: atmosphere.r0_m, values: [0.1, 0.2]}
repetitions: 2
)";

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

TEST(Sweep, RangeIncludesItsStopAndRefusesBadRanges) {
  const auto v = expand_range("0:0.5:0.25", "r");
  ASSERT_EQ(v.size(), 3u);
  EXPECT_DOUBLE_EQ(v[2], 0.5);
  EXPECT_EQ(expand_range("0:1:0.1", "r").size(), 11u) << "0.1 steps reach 1 despite round-off";
  EXPECT_EQ(expand_range("2:2:1", "r").size(), 1u);
  EXPECT_THROW(expand_range("0:1", "r"), InvalidArgument);
  EXPECT_THROW(expand_range("0:1:0", "r"), InvalidArgument);
  EXPECT_THROW(expand_range("1:0:0.1", "r"), InvalidArgument);
  EXPECT_THROW(expand_range("0:1:nan", "r"), InvalidArgument);
  EXPECT_THROW(expand_range("0:1e9:1", "r"), InvalidArgument);
}

TEST(Sweep, CasesAreTheProductOfTheAxesAndTheSeeds) {
  const SweepSpec spec = parse_sweep(kTwoAxes, ".", "two.yaml");
  ASSERT_EQ(spec.vary.size(), 2u);
  EXPECT_FALSE(spec.base.validation.use_config_misregistration);
  EXPECT_EQ(spec.base.validation.n_frames, 30);
  const auto cases = enumerate_cases(spec);
  ASSERT_EQ(cases.size(), 3u * 2u * 2u);
  const Config base = spec.base;
  std::set<std::string> hashes;
  for (std::size_t i = 0; i < cases.size(); ++i) {
    const SweepCase& c = cases[i];
    EXPECT_EQ(c.index, static_cast<int>(i));
    const std::size_t a = i / 4, b = (i / 2) % 2, k = i % 2;  // the last varies fastest
    EXPECT_DOUBLE_EQ(c.config.validation.m4_misregistration.rotation_deg, 0.25 * a) << c.id;
    EXPECT_DOUBLE_EQ(c.config.atmosphere.r0_m, b == 0 ? 0.1 : 0.2) << c.id;
    EXPECT_EQ(c.repetition, static_cast<int>(k));
    EXPECT_EQ(c.config.atmosphere.seed, base.atmosphere.seed + static_cast<int>(k));
    EXPECT_EQ(c.config.validation.noise_seed, base.validation.noise_seed + static_cast<int>(k));
    EXPECT_EQ(c.config.wfs.grid.n_subapertures, 16);
    hashes.insert(config_hash(c.config));
  }
  EXPECT_EQ(hashes.size(), cases.size()) << "every case is another configuration";
  EXPECT_EQ(cases[5].id, "case-0005");
}

TEST(Sweep, AnOverrideChangesExactlyItsKey) {
  const Config base;
  const Config c = with_override(base, "validation.m4_misregistration.rotation_deg", "0.375");
  const auto a = lines_of(canonical_text(base)), b = lines_of(canonical_text(c));
  ASSERT_EQ(a.size(), b.size());
  int changed = 0;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (a[i] != b[i]) {
      ++changed;
      EXPECT_EQ(b[i].rfind("validation.m4_misregistration.rotation_deg = ", 0), 0u) << b[i];
    }
  EXPECT_EQ(changed, 1);
  EXPECT_EQ(with_override(base, "validation.ncpa_zernike_nm", "[0, 0, 0, 30]").validation.ncpa_zernike_nm.size(), 4u);
  // A value that breaks its rule is the configuration's own error.
  EXPECT_THROW(with_override(base, "wfs.n_subapertures", "-3"), ConfigError);
}

TEST(Sweep, TrueSystemKeysCanBeVaried) {
  // The true-system keys (sim/true_system.hpp), scalars and lists, as a sweep sets them: each
  // case gets its value, and a value against the key's rule is refused naming it.
  const SweepSpec spec = parse_sweep(
      "base: {name: x}\n"
      "vary:\n"
      "  - {key: validation.true_missing_flowers, values: [[], [29], [29, 295, 561]]}\n"
      "  - {key: validation.pupil_face_shift_px, values: [0, 0.14], unit: px}\n"
      "set: {validation.modulation_error_lambda_over_d: 0.2, validation.true_m4_gain_error_rms: 0.05,\n"
      "      validation.pupil_face_shifts_px: [0, 0, 0.1, 0, 0, 0, 0, 0], validation.true_missing_segments: [3]}\n",
      ".", "s.yaml");
  const std::vector<SweepCase> cases = enumerate_cases(spec);
  ASSERT_EQ(cases.size(), 6u);
  EXPECT_TRUE(cases[0].config.validation.true_missing_flowers.empty());
  EXPECT_EQ(cases[5].config.validation.true_missing_flowers, (std::vector<int>{29, 295, 561}));
  EXPECT_EQ(cases[0].config.validation.pupil_face_shift_px, 0.0);
  EXPECT_EQ(cases[5].config.validation.pupil_face_shift_px, 0.14);
  for (const auto& c : cases) {
    EXPECT_EQ(c.config.validation.modulation_error_lambda_over_d, 0.2);
    EXPECT_EQ(c.config.validation.true_m4_gain_error_rms, 0.05);
    EXPECT_EQ(c.config.validation.pupil_face_shifts_px.size(), 8u);
    EXPECT_EQ(c.config.validation.true_missing_segments, std::vector<int>{3});
  }
  const Config base;
  for (const auto& [key, value] : std::vector<std::pair<std::string, std::string>>{
           {"validation.pupil_face_shifts_px", "[1, 2, 3]"},
           {"validation.true_m4_shape_error_rms", "0.5"},
           {"validation.true_missing_flowers", "[-1]"}}) {
    try {
      (void)with_override(base, key, value);
      ADD_FAILURE() << key << " = " << value << " accepted";
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(key), std::string::npos) << e.what();
    }
  }
}

TEST(Sweep, UnknownKeysAndFieldsAreNamed) {
  try {
    parse_sweep("base: {name: x}\nvary:\n  - {key: validation.rotaton_deg, values: [0]}\n", ".", "s.yaml");
    FAIL() << "no error";
  } catch (const ConfigError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("vary[0].key"), std::string::npos) << m;
    EXPECT_NE(m.find("did you mean validation.rotation_deg"), std::string::npos) << m;
  }
  EXPECT_THROW(parse_sweep("base: {name: x}\nvary: [{key: name, values: [a]}]\nrepetiton: 2\n", ".", "s"), ConfigError);
  EXPECT_THROW(parse_sweep("base: {name: x}\nvary: []\n", ".", "s"), ConfigError);
  EXPECT_THROW(parse_sweep("base: {name: x}\nvary: [{key: atmosphere.seed, values: [1, 2]}]\nrepetitions: 2\n", ".", "s"),
               ConfigError);
  EXPECT_THROW(parse_sweep("base: {name: x}\nset: {wfs.n_subaperture: 8}\nvary: [{key: name, values: [a]}]\n", ".", "s"),
               ConfigError);
  EXPECT_THROW(parse_sweep("vary: [{key: name, values: [a]}]\n", ".", "s"), ConfigError) << "base is required";
}

TEST(Sweep, BaseFileIsRelativeToTheSweepFile) {
  testing::TempDir dir;
  write_text_file(dir.file("base.yaml"), "name: fromfile\nwfs:\n  n_subapertures: 16\n");
  write_text_file(dir.file("s.yaml"), "base: base.yaml\nvary: [{key: validation.rotation_deg, values: [0, 1]}]\n");
  const SweepSpec spec = load_sweep(dir.file("s.yaml"));
  EXPECT_EQ(spec.base.name, "fromfile");
  EXPECT_EQ(enumerate_cases(spec).size(), 2u);
}

TEST(Sweep, KppsOfASummaryIncludingTheTvcInterpolation) {
  testing::TempDir dir;
  // TVC linear in separation: the interpolated value at n lambda/D is the line's value there.
  const double lambda = 3.7e-6, diameter = 38.5, ld = lambda / diameter * 206264.80624709636;
  std::vector<double> sep, icor;
  for (int i = 0; i <= 100; ++i) {
    sep.push_back(0.1 * ld * i);
    icor.push_back(1e-3 - 5e-5 * (0.1 * i));
  }
  Json s = Json::object();
  s["strehl_peak"] = 0.8;
  s["tt_jitter_psf_mas"] = 1.5;
  s["max_petal_piston_rms_nm"] = 7.0;
  s["science_wavelength_m"] = lambda;
  s["lambda_over_d_diameter_m"] = diameter;
  s["tvc"] = Json{{"separation_arcsec", Json(sep)}, {"icor", Json{{"mean", Json(icor)}}}};
  s["ccs"] = Json{{"frames", 15}, {"cut_frames", 7}, {"max_force_n", 1.25}};
  write_text_file(dir.file("summary.json"), json_text(s, 2));
  const auto k = read_case_kpps(dir.file("summary.json"));
  EXPECT_DOUBLE_EQ(k.at("strehl_peak"), 0.8);
  EXPECT_DOUBLE_EQ(k.at("ccs_cut_frames"), 7);
  EXPECT_DOUBLE_EQ(k.at("ccs_max_force_n"), 1.25);
  for (int n : {2, 4, 8}) EXPECT_NEAR(k.at("tvc_icor_" + std::to_string(n) + "ld"), 1e-3 - 5e-5 * n, 1e-12) << n;
  EXPECT_EQ(k.count("strehl_wavefront"), 0u) << "absent: left out";
  EXPECT_THROW(read_case_kpps(dir.file("missing.json")), IoError);
}

TEST(Sweep, ACaseOutcomeFollowsTheExitCodeAndTheSummary) {
  testing::TempDir dir;
  const SweepSpec spec = parse_sweep(kTwoAxes, ".", "two.yaml");
  const std::vector<SweepCase> cases = enumerate_cases(spec);
  const CaseResult row = case_row(cases[3]);
  EXPECT_EQ(row.id, cases[3].id);
  EXPECT_EQ(row.values, cases[3].values);
  EXPECT_EQ(row.noise_seed, cases[3].noise_seed);
  EXPECT_EQ(row.config_hash, config_hash(cases[3].config));
  EXPECT_EQ(row.status, "missing");
  // The CM cache key: the calibration's hash, then what the CM adds (the M4 misregistration).
  Config shifted = cases[0].config;
  EXPECT_EQ(cm_cache_key(shifted).rfind(calibration_hash(shifted) + "-", 0), 0u);
  shifted.m4_misregistration.shift_x_m += 0.01;
  EXPECT_EQ(calibration_hash(shifted), calibration_hash(cases[0].config));
  EXPECT_NE(cm_cache_key(shifted), cm_cache_key(cases[0].config));

  Json s = Json::object();
  s["strehl_peak"] = 0.8;
  s["wavefront_rms_nm"] = 90.0;
  s["warmup_max_residual_ratio"] = 3.0;
  write_text_file(dir.file("summary.json"), json_text(s, 2));
  ValidateExit run;
  run.summary_json_path = dir.file("summary.json");
  run.log_path = "validate.log";
  const auto outcome = [&](int rc, double max_ratio) {
    CaseResult r = row;
    run.exit_code = rc;
    set_case_outcome(r, run, max_ratio);
    return r;
  };
  EXPECT_EQ(outcome(0, 2.0).status, "passed");  // a passing sheet is never "diverged" by the ratio
  EXPECT_EQ(outcome(0, 2.0).kpps.at("strehl_peak"), 0.8);
  EXPECT_EQ(outcome(6, 5.0).status, "failed_thresholds");
  EXPECT_EQ(outcome(6, 2.0).status, "diverged");  // failed, with the warm-up residual beyond the turbulence
  EXPECT_EQ(outcome(6, 0.0).status, "failed_thresholds");  // no ratio threshold
  const CaseResult crashed = outcome(3, 2.0);
  EXPECT_EQ(crashed.status, "error");
  EXPECT_NE(crashed.detail.find("validate.log"), std::string::npos) << crashed.detail;
  // Non-finite metrics (absent from summary.json): diverged.
  s.erase("wavefront_rms_nm");
  write_text_file(dir.file("summary.json"), json_text(s, 2));
  EXPECT_EQ(outcome(0, 2.0).status, "diverged");
  // No summary: an error whatever the exit.
  run.summary_json_path = dir.file("none.json");
  EXPECT_EQ(outcome(0, 2.0).status, "error");
}

TEST(Sweep, ResultFilesRoundTripAndTheTableHasOneRowPerCase) {
  testing::TempDir dir;
  const SweepSpec spec = parse_sweep(kTwoAxes, ".", "two.yaml");
  CaseResult a;
  a.id = "case-0000";
  a.values = {"0", "0.1"};
  a.status = "passed";
  a.config_hash = "abc";
  a.kpps = {{"strehl_peak", 0.91}, {"tvc_icor_4ld", 2.5e-4}};
  write_case_result(dir.file("r.json"), a);
  const auto b = read_case_result(dir.file("r.json"));
  ASSERT_TRUE(b.has_value());
  EXPECT_EQ(b->values, a.values);
  EXPECT_EQ(b->status, "passed");
  EXPECT_EQ(b->kpps, a.kpps);
  EXPECT_FALSE(read_case_result(dir.file("none.json")).has_value());
  write_text_file(dir.file("bad.json"), "{\"id\": ");
  EXPECT_FALSE(read_case_result(dir.file("bad.json")).has_value()) << "a damaged file: the case runs again";
  CaseResult e = a;
  e.id = "case-0001";
  e.status = "error";
  e.detail = "validate exited 5, see x";
  e.kpps.clear();
  const auto csv = lines_of(sweep_table_csv(spec, {a, e}));
  ASSERT_EQ(csv.size(), 3u);
  EXPECT_EQ(csv[0].rfind("case,validation.m4_misregistration.rotation_deg,atmosphere.r0_m,repetition", 0), 0u) << csv[0];
  EXPECT_NE(csv[1].find(",passed,0.91,"), std::string::npos) << csv[1];
  EXPECT_NE(csv[2].find(",error,,"), std::string::npos) << csv[2];
  EXPECT_NE(csv[2].find("\"validate exited 5, see x\""), std::string::npos) << "a comma is quoted";
  const std::string json = sweep_table_json(spec, {a, e});
  EXPECT_NE(json.find("\"strehl_peak\": 0.91"), std::string::npos) << json;
  EXPECT_NE(json.find("\"strehl_peak\": null"), std::string::npos) << json;
  write_sweep_figure(dir.file("sweep.png"), spec, {a, e});
  EXPECT_TRUE(path_exists(dir.file("sweep.png")));
}

TEST(Sweep, LinkedKeysAreSetWithTheirAxisValue) {
  // The magnitude schedule: the frame rate and the HO integral gain follow the magnitude, case by
  // case, without cases of their own; the second axis (two seeds' worth of r0) still multiplies.
  const char* text = R"(base: {name: tiny, wfs: {n_subapertures: 16}}
vary:
  - {key: wfs.noise.magnitude, values: [4.5, 11, 13], unit: mag,
     with: {wfs.frame_rate_hz: [1000, 500, 200], controller.ho_gain_i: [0.45, 0.4, 0.3]}}
  - {key: atmosphere.r0_m, values: [0.1, 0.2]}
)";
  const SweepSpec spec = parse_sweep(text, ".", "mag.yaml");
  ASSERT_EQ(spec.vary[0].linked.size(), 2u);
  const auto cases = enumerate_cases(spec);
  ASSERT_EQ(cases.size(), 3u * 2u);
  const double mags[] = {4.5, 11, 13}, rates[] = {1000, 500, 200}, gains[] = {0.45, 0.4, 0.3};
  for (std::size_t i = 0; i < cases.size(); ++i) {
    const Config& c = cases[i].config;
    const std::size_t m = i / 2;
    EXPECT_DOUBLE_EQ(c.wfs.noise.magnitude, mags[m]) << cases[i].id;
    EXPECT_DOUBLE_EQ(c.wfs.frame_rate_hz, rates[m]) << cases[i].id;
    EXPECT_DOUBLE_EQ(c.controller.ho_gain_i, gains[m]) << cases[i].id;
    EXPECT_DOUBLE_EQ(c.atmosphere.r0_m, i % 2 == 0 ? 0.1 : 0.2) << cases[i].id;
    EXPECT_DOUBLE_EQ(c.controller.tt_gain_i, spec.base.controller.tt_gain_i) << "an unlinked key keeps its value";
    ASSERT_EQ(cases[i].linked.size(), 2u);
    EXPECT_EQ(cases[i].linked[0].first, "wfs.frame_rate_hz");
  }
  // The table carries the linked values of each row.
  CaseResult r;
  r.id = cases[4].id;
  r.values = cases[4].values;
  r.status = "passed";
  const auto csv = lines_of(sweep_table_csv(spec, {r}));
  ASSERT_EQ(csv.size(), 2u);
  EXPECT_EQ(csv[0].rfind("case,wfs.noise.magnitude,atmosphere.r0_m,wfs.frame_rate_hz,controller.ho_gain_i,repetition", 0), 0u)
      << csv[0];
  EXPECT_EQ(csv[1].rfind("case-0004,13,0.1,200,0.3,", 0), 0u) << csv[1];
  EXPECT_NE(sweep_table_json(spec, {r}).find("\"wfs.frame_rate_hz\": 200"), std::string::npos);
}

TEST(Sweep, WrongLinkedKeysAreNamed) {
  const auto message = [](const std::string& vary) {
    try {
      parse_sweep("base: {name: x}\nvary:\n  - " + vary + "\n", ".", "s.yaml");
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  std::string m = message("{key: wfs.noise.magnitude, values: [4, 13], with: {wfs.frame_rate_hz: [1000, 500, 200]}}");
  EXPECT_NE(m.find("vary[0].with.wfs.frame_rate_hz"), std::string::npos) << m;
  EXPECT_NE(m.find("one value per value of wfs.noise.magnitude (2)"), std::string::npos) << m;
  m = message("{key: wfs.noise.magnitude, values: [4, 13], with: {wfs.frame_rate: [1000, 200]}}");
  EXPECT_NE(m.find("vary[0].with.wfs.frame_rate"), std::string::npos) << m;
  EXPECT_NE(m.find("did you mean wfs.frame_rate_hz"), std::string::npos) << m;
  m = message("{key: wfs.noise.magnitude, values: [4, 13], with: {wfs.noise.magnitude: [1, 2]}}");
  EXPECT_NE(m.find("is set more than once"), std::string::npos) << m;
  m = message("{key: wfs.noise.magnitude, values: [4, 13], with: {wfs.frame_rate_hz: 200}}");
  EXPECT_NE(m.find("must be a list"), std::string::npos) << m;
  m = message("{key: wfs.noise.magnitude, values: [4, 13], with: [1, 2]}");
  EXPECT_NE(m.find("vary[0].with"), std::string::npos) << m;
}

TEST(Sweep, EveryExampleSweepParses) {
  int n = 0;
  for (const auto& e : std::filesystem::directory_iterator(std::string(SRTC_SOURCE_DIR) + "/examples/sweeps")) {
    if (e.path().extension() != ".yaml") continue;
    const SweepSpec spec = load_sweep(e.path().string());
    EXPECT_FALSE(enumerate_cases(spec).empty()) << e.path();
    ++n;
  }
  EXPECT_GE(n, 2);
}

}  // namespace
}  // namespace srtc::io
