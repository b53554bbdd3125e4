// srtc/io/sweep.hpp: sweep files, case enumeration, KPPs of a summary.json, the results table.
#include "srtc/io/sweep.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <sstream>

#include "srtc/core/error.hpp"
#include "srtc/core/suggest.hpp"
#include "srtc/core/units.hpp"
#include "srtc/io/atomic_file.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/json.hpp"
#include "srtc/io/plot.hpp"

namespace srtc::io {
namespace {

/// Most cases one sweep may have (a typo in a range should not start a million runs).
constexpr std::size_t kMaxCases = 100000;
/// Separations of the TVC columns [lambda/D of the science wavelength].
constexpr int kTvcSeparationsLd[] = {2, 4, 8};

std::string dump(const YAML::Node& n) {
  YAML::Emitter e;
  e.SetSeqFormat(YAML::Flow);
  e.SetMapFormat(YAML::Flow);
  e << n;
  return e.c_str();
}

std::string number_text(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.12g", v);
  return b;
}

bool is_number(const std::string& text, double* value = nullptr) {
  try {
    std::size_t used = 0;
    const double v = std::stod(text, &used);
    if (used != text.size() || !std::isfinite(v)) return false;
    if (value) *value = v;
    return true;
  } catch (const std::exception&) {
    return false;
  }
}

void check_key(const std::vector<std::string>& keys, const std::string& field, const std::string& key,
               Problems& problems) {
  if (std::find(keys.begin(), keys.end(), key) != keys.end()) return;
  const auto near = closest_match(key, keys);
  problems.add(field, key, "is not a configuration key" + (near ? " (did you mean " + *near + "?)" : std::string()));
}

/// A number of a summary.json node; nullopt when absent (nullptr), null or not a finite number.
std::optional<double> number_of(const Json* n) {
  if (!n || !n->is_number()) return std::nullopt;
  const double v = n->get<double>();
  if (!std::isfinite(v)) return std::nullopt;
  return v;
}
/// Member key of an object node (nullptr when n is null, not an object or has no such key).
const Json* member(const Json* n, const char* key) {
  if (!n || !n->is_object()) return nullptr;
  const auto it = n->find(key);
  return it != n->end() ? &*it : nullptr;
}

std::string csv_cell(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

/// The linked values of a row: for each axis (in order) and each of its linked keys, the value at
/// the index of the row's axis value ("" when the row's value is not one of the axis's).
std::vector<std::string> linked_values_of(const SweepSpec& spec, const std::vector<std::string>& values) {
  std::vector<std::string> out;
  for (std::size_t a = 0; a < spec.vary.size(); ++a) {
    const SweepAxis& axis = spec.vary[a];
    std::size_t i = axis.values.size();
    if (a < values.size()) i = static_cast<std::size_t>(std::find(axis.values.begin(), axis.values.end(), values[a]) - axis.values.begin());
    for (const auto& [key, list] : axis.linked) out.push_back(i < list.size() ? list[i] : std::string());
  }
  return out;
}

}  // namespace

std::vector<double> expand_range(const std::string& text, const std::string& what) {
  std::vector<double> p;
  std::stringstream in(text);
  for (std::string part; std::getline(in, part, ':');) {
    double v = 0.0;
    if (!is_number(part, &v)) p.push_back(std::numeric_limits<double>::quiet_NaN());
    else p.push_back(v);
  }
  if (p.size() != 3 || !std::all_of(p.begin(), p.end(), [](double v) { return std::isfinite(v); }))
    throw InvalidArgument(what + " = \"" + text + "\": must be START:STOP:STEP (three finite numbers)");
  if (p[2] <= 0.0) throw InvalidArgument(what + " = \"" + text + "\": STEP must be > 0");
  if (p[1] < p[0]) throw InvalidArgument(what + " = \"" + text + "\": STOP must be >= START");
  const double n = std::floor((p[1] - p[0]) / p[2] + 1e-9);
  if (n + 1 > 10000) throw InvalidArgument(what + " = \"" + text + "\": more than 10000 values");
  std::vector<double> out;
  for (int i = 0; i <= static_cast<int>(n); ++i) out.push_back(p[0] + i * p[2]);
  return out;
}

std::vector<std::string> config_keys(const Config& config) {
  std::vector<std::string> keys = {"name"};
  std::istringstream in(canonical_text(config));
  for (std::string line; std::getline(in, line);) {
    const auto eq = line.find(" = ");
    if (eq != std::string::npos) keys.push_back(line.substr(0, eq));
  }
  return keys;
}

Config with_overrides(const Config& config, const std::vector<std::pair<std::string, std::string>>& overrides) {
  if (overrides.empty()) return config;
  {
    const std::vector<std::string> keys = config_keys(config);
    Problems problems;
    for (const auto& [key, value] : overrides) check_key(keys, "override", key, problems);
    problems.throw_if_any("sweep override");
  }
  YAML::Node root = YAML::Load(to_yaml(config));
  std::string what;
  for (const auto& [key, value] : overrides) {
    YAML::Node cur = root;
    std::stringstream in(key);
    for (std::string part; std::getline(in, part, '.');) {
      YAML::Node next = cur[part];
      cur.reset(next);
    }
    cur = YAML::Load(value);
    what += (what.empty() ? "" : ", ") + key + " = " + value;
  }
  return parse_config(dump(root), "the configuration with " + what);
}

Config with_override(const Config& config, const std::string& key, const std::string& value_yaml) {
  return with_overrides(config, {{key, value_yaml}});
}

void SweepSpec::validate(Problems& problems) const {
  if (vary.empty() || vary.size() > 2)
    problems.add("vary", std::to_string(vary.size()) + " axes", "must have one or two entries");
  const std::vector<std::string> keys = config_keys(base);
  for (std::size_t a = 0; a < vary.size(); ++a) {
    const std::string f = "vary[" + std::to_string(a) + "]";
    check_key(keys, f + ".key", vary[a].key, problems);
    if (vary[a].values.empty()) problems.add(f + ".values", "[]", "must have at least one value");
    for (std::size_t b = 0; b < a; ++b)
      if (vary[b].key == vary[a].key) problems.add(f + ".key", vary[a].key, "is varied twice");
    for (const auto& [key, list] : vary[a].linked) {
      const std::string lf = f + ".with." + key;
      check_key(keys, lf, key, problems);
      if (list.size() != vary[a].values.size())
        problems.add(lf, std::to_string(list.size()) + " values",
                     "must have one value per value of " + vary[a].key + " (" + std::to_string(vary[a].values.size()) + ")");
      // A key set twice in one case would make the case depend on the order of the overrides.
      int uses = 0;
      for (const auto& axis : vary) {
        uses += axis.key == key;
        for (const auto& other : axis.linked) uses += other.first == key;
      }
      if (uses > 1) problems.add(lf, key, "is set more than once in the sweep (an axis key or another with: key)");
      if (repetitions > 1 && (key == "atmosphere.seed" || key == "validation.noise_seed"))
        problems.add("repetitions", std::to_string(repetitions), "cannot be used when " + key + " is linked");
    }
  }
  if (repetitions < 1) problems.add("repetitions", std::to_string(repetitions), "must be >= 1");
  for (const auto& axis : vary)
    if (repetitions > 1 && (axis.key == "atmosphere.seed" || axis.key == "validation.noise_seed"))
      problems.add("repetitions", std::to_string(repetitions), "cannot be used when " + axis.key + " is varied");
}

SweepSpec parse_sweep(const std::string& yaml_text, const std::string& base_dir, const std::string& source_name) {
  SweepSpec spec;
  spec.source = source_name;
  Problems problems;
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(source_name + ": not valid YAML: " + e.what());
  }
  if (!root.IsMap()) throw ConfigError(source_name + ": must be a mapping (base:, set:, vary:, repetitions:)");
  for (const auto& kv : root) {
    const std::string k = kv.first.as<std::string>();
    if (k != "base" && k != "set" && k != "vary" && k != "repetitions") {
      const auto near = closest_match(k, {"base", "set", "vary", "repetitions"});
      problems.add(k, dump(kv.second), "is not a sweep field" + (near ? " (did you mean " + *near + "?)" : std::string()));
    }
  }
  const YAML::Node base = root["base"];
  if (!base) {
    problems.add("base", "", "is required: a configuration file (relative to the sweep file) or a mapping");
  } else if (base.IsScalar()) {
    const std::filesystem::path p = std::filesystem::path(base_dir) / base.Scalar();
    spec.base = load_config(std::filesystem::path(base.Scalar()).is_absolute() ? base.Scalar() : p.string());
  } else if (base.IsMap()) {
    YAML::Emitter e;
    e << base;
    spec.base = parse_config(e.c_str(), source_name + " (base)");
  } else {
    problems.add("base", dump(base), "must be a file name or a mapping");
  }
  if (const YAML::Node set = root["set"]) {
    if (!set.IsMap()) problems.add("set", dump(set), "must be a mapping of configuration keys to values");
    else
      for (const auto& kv : set) spec.set.emplace_back(kv.first.as<std::string>(), dump(kv.second));
  }
  if (const YAML::Node reps = root["repetitions"]) {
    if (!reps.IsScalar() || !is_number(reps.Scalar()) || std::stod(reps.Scalar()) != std::floor(std::stod(reps.Scalar())))
      problems.add("repetitions", dump(reps), "must be an integer >= 1");
    else
      spec.repetitions = static_cast<int>(std::stod(reps.Scalar()));
  }
  const YAML::Node vary = root["vary"];
  if (vary && !vary.IsSequence()) problems.add("vary", dump(vary), "must be a list of {key, values | range, unit}");
  if (vary && vary.IsSequence())
    for (std::size_t a = 0; a < vary.size(); ++a) {
      const std::string f = "vary[" + std::to_string(a) + "]";
      const YAML::Node v = vary[a];
      if (!v.IsMap()) {
        problems.add(f, dump(v), "must be a mapping {key, values | range, unit}");
        continue;
      }
      SweepAxis axis;
      for (const auto& kv : v) {
        const std::string k = kv.first.as<std::string>();
        if (k != "key" && k != "values" && k != "range" && k != "unit" && k != "with")
          problems.add(f + "." + k, dump(kv.second), "is not an axis field (key, values, range, unit, with)");
      }
      if (v["key"] && v["key"].IsScalar()) axis.key = v["key"].Scalar();
      else problems.add(f + ".key", "", "is required: a configuration key path");
      if (v["unit"] && v["unit"].IsScalar()) axis.unit = v["unit"].Scalar();
      if (v["values"] && v["range"]) problems.add(f, "values and range", "give one of them");
      if (const YAML::Node vals = v["values"]) {
        if (!vals.IsSequence()) problems.add(f + ".values", dump(vals), "must be a list");
        else
          for (const auto& x : vals) axis.values.push_back(dump(x));
      } else if (const YAML::Node r = v["range"]) {
        try {
          for (double x : expand_range(r.as<std::string>(), source_name + ": " + f + ".range"))
            axis.values.push_back(number_text(x));
        } catch (const InvalidArgument& e) {
          problems.add(f + ".range", dump(r), e.what());
        }
      } else {
        problems.add(f, dump(v), "needs values: [...] or range: START:STOP:STEP");
      }
      if (const YAML::Node with = v["with"]) {
        if (!with.IsMap()) {
          problems.add(f + ".with", dump(with), "must be a mapping {configuration key: [one value per axis value]}");
        } else {
          for (const auto& kv : with) {
            const std::string lk = kv.first.as<std::string>();
            std::vector<std::string> list;
            if (!kv.second.IsSequence()) problems.add(f + ".with." + lk, dump(kv.second), "must be a list (one value per axis value)");
            else
              for (const auto& x : kv.second) list.push_back(dump(x));
            axis.linked.emplace_back(lk, std::move(list));
          }
        }
      }
      spec.vary.push_back(axis);
    }
  problems.throw_if_any(source_name);
  spec.base = with_overrides(spec.base, spec.set);
  spec.validate(problems);
  problems.throw_if_any(source_name);
  std::size_t n = spec.repetitions;
  for (const auto& a : spec.vary) n *= a.values.size();
  if (n > kMaxCases) throw ConfigError(source_name + ": " + std::to_string(n) + " cases, more than " + std::to_string(kMaxCases));
  return spec;
}

SweepSpec load_sweep(const std::string& path) {
  const std::string text = read_text_file(path);
  const std::string dir = std::filesystem::path(path).parent_path().string();
  return parse_sweep(text, dir.empty() ? "." : dir, path);
}

std::vector<SweepCase> enumerate_cases(const SweepSpec& spec) {
  std::vector<SweepCase> out;
  const std::size_t n0 = spec.vary.size() > 0 ? spec.vary[0].values.size() : 1;
  const std::size_t n1 = spec.vary.size() > 1 ? spec.vary[1].values.size() : 1;
  for (std::size_t i = 0; i < n0; ++i)
    for (std::size_t j = 0; j < n1; ++j) {
      Config point = spec.base;
      std::vector<std::string> values;
      if (spec.vary.size() > 0) values.push_back(spec.vary[0].values[i]);
      if (spec.vary.size() > 1) values.push_back(spec.vary[1].values[j]);
      std::vector<std::pair<std::string, std::string>> overrides, linked;
      for (std::size_t a = 0; a < values.size(); ++a) {
        overrides.emplace_back(spec.vary[a].key, values[a]);
        const std::size_t idx = a == 0 ? i : j;
        for (const auto& [key, list] : spec.vary[a].linked) linked.emplace_back(key, list.at(idx));
      }
      overrides.insert(overrides.end(), linked.begin(), linked.end());
      point = with_overrides(point, overrides);
      for (int k = 0; k < spec.repetitions; ++k) {
        SweepCase c;
        c.index = static_cast<int>(out.size());
        char id[32];
        std::snprintf(id, sizeof id, "case-%04d", c.index);
        c.id = id;
        c.values = values;
        c.linked = linked;
        c.repetition = k;
        c.config = point;
        c.config.atmosphere.seed = point.atmosphere.seed + k;
        c.config.validation.noise_seed = point.validation.noise_seed + k;
        c.atmosphere_seed = static_cast<int>(c.config.atmosphere.seed);
        c.noise_seed = static_cast<int>(c.config.validation.noise_seed);
        out.push_back(std::move(c));
      }
    }
  return out;
}

const std::vector<std::string>& kpp_names() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n = {"strehl_peak", "strehl_wavefront", "tt_jitter_psf_mas", "tt_jitter_wf_mas",
                                  "wavefront_rms_nm", "max_petal_piston_rms_nm", "driven_petal_initial_nm",
                                  "driven_petal_final_nm"};
    for (int s : kTvcSeparationsLd) n.push_back("tvc_icor_" + std::to_string(s) + "ld");
    for (const char* c : {"ccs_frames", "ccs_cut_frames", "ccs_scaled_frames", "ccs_dropped_frames", "ccs_max_force_n",
                          "warmup_max_residual_ratio"})
      n.push_back(c);
    return n;
  }();
  return names;
}

std::string kpp_unit(const std::string& name) {
  if (name.size() > 4 && name.compare(name.size() - 4, 4, "_mas") == 0) return "mas";
  if (name.size() > 3 && name.compare(name.size() - 3, 3, "_nm") == 0) return "nm";
  if (name.size() > 2 && name.compare(name.size() - 2, 2, "_n") == 0) return "N";
  if (name.rfind("ccs_", 0) == 0) return "frames";
  return "";
}

CaseResult case_row(const SweepCase& c) {
  CaseResult r;
  r.id = c.id;
  r.values = c.values;
  r.repetition = c.repetition;
  r.atmosphere_seed = c.atmosphere_seed;
  r.noise_seed = c.noise_seed;
  r.config_hash = config_hash(c.config);
  r.calibration_hash = calibration_hash(c.config);
  r.status = "missing";
  r.detail = "no outcome yet";
  return r;
}

std::string cm_cache_key(const Config& config) {
  return calibration_hash(config) + "-" + section_hash(config, {"m4_misregistration", "fitting"});
}

void set_case_outcome(CaseResult& row, const ValidateExit& run, double max_warmup_residual_ratio) {
  const int rc = run.exit_code;
  row.detail.clear();
  if ((rc != 0 && rc != run.failed_thresholds_code) || !std::filesystem::exists(run.summary_json_path)) {
    row.status = "error";
    row.detail = "validate exited " + std::to_string(rc) + " (see " + run.log_path + ")";
    return;
  }
  row.kpps = read_case_kpps(run.summary_json_path);
  const auto has = [&](const char* k) { return row.kpps.count(k) > 0; };
  const auto ratio = row.kpps.find("warmup_max_residual_ratio");
  const bool runaway = rc != 0 && ratio != row.kpps.end() && max_warmup_residual_ratio > 0 &&
                       ratio->second > max_warmup_residual_ratio;
  if (!has("strehl_peak") || !has("wavefront_rms_nm") || runaway) {
    row.status = "diverged";
    row.detail = "the residual exceeded the turbulence in the warm-up, or non-finite metrics (validate exit " +
                 std::to_string(rc) + ")";
  } else {
    row.status = rc == 0 ? "passed" : "failed_thresholds";
  }
}

std::map<std::string, double> read_case_kpps(const std::string& summary_json_path) {
  const Json doc = parse_json(read_text_file(summary_json_path), summary_json_path);
  const Json* s = &doc;
  std::map<std::string, double> k;
  const auto put = [&](const std::string& name, const Json* n) {
    if (const auto v = number_of(n)) k[name] = *v;
  };
  for (const char* f : {"strehl_peak", "strehl_wavefront", "tt_jitter_psf_mas", "tt_jitter_wf_mas", "wavefront_rms_nm",
                        "max_petal_piston_rms_nm", "warmup_max_residual_ratio", "driven_petal_initial_nm",
                        "driven_petal_final_nm"})
    put(f, member(s, f));
  if (const Json* c = member(s, "ccs")) {
    put("ccs_frames", member(c, "frames"));
    put("ccs_cut_frames", member(c, "cut_frames"));
    put("ccs_scaled_frames", member(c, "scaled_frames"));
    put("ccs_dropped_frames", member(c, "dropped_frames"));
    put("ccs_max_force_n", member(c, "max_force_n"));
  }
  // TVC (ideal coronagraph, mean over azimuth) at a few separations in lambda/D: lambda/D [arcsec]
  // = science_wavelength_m / lambda_over_d_diameter_m * units::kRadToArcsec; linear interpolation.
  const auto lambda = number_of(member(s, "science_wavelength_m")), diameter = number_of(member(s, "lambda_over_d_diameter_m"));
  const Json* tvc = member(s, "tvc");
  const Json* sep_node = member(tvc, "separation_arcsec");
  const Json* val_node = member(member(tvc, "icor"), "mean");
  if (lambda && diameter && *diameter > 0 && sep_node && sep_node->is_array() && val_node && val_node->is_array()) {
    const Json &sep = *sep_node, &val = *val_node;
    const double ld_arcsec = *lambda / *diameter * units::kRadToArcsec;
    for (int n : kTvcSeparationsLd) {
      const double x = n * ld_arcsec;
      for (std::size_t i = 0; i + 1 < std::min(sep.size(), val.size()); ++i) {
        const auto x0 = number_of(&sep[i]), x1 = number_of(&sep[i + 1]), y0 = number_of(&val[i]), y1 = number_of(&val[i + 1]);
        if (!x0 || !x1 || !y0 || !y1 || *x1 <= *x0) continue;
        if (x >= *x0 && x <= *x1) {
          k["tvc_icor_" + std::to_string(n) + "ld"] = *y0 + (*y1 - *y0) * (x - *x0) / (*x1 - *x0);
          break;
        }
      }
    }
  }
  return k;
}

void write_case_result(const std::string& path, const CaseResult& r) {
  Json j = Json::object();
  j["id"] = r.id;
  j["values"] = Json(r.values);
  j["repetition"] = r.repetition;
  j["atmosphere_seed"] = r.atmosphere_seed;
  j["noise_seed"] = r.noise_seed;
  j["status"] = r.status;
  j["detail"] = r.detail;
  j["config_hash"] = r.config_hash;
  j["calibration_hash"] = r.calibration_hash;
  j["wall_time_s"] = r.wall_time_s;
  Json k = Json::object();
  for (const auto& [name, v] : r.kpps) k[name] = v;
  j["kpps"] = k;
  write_text_file(path, json_text(j, 2) + "\n");
}

std::optional<CaseResult> read_case_result(const std::string& path) {
  if (!path_exists(path)) return std::nullopt;
  try {
    const Json j = Json::parse(read_text_file(path));
    CaseResult r;
    r.id = j.at("id").get<std::string>();
    for (const auto& v : j.at("values")) r.values.push_back(v.get<std::string>());
    r.repetition = j.at("repetition").get<int>();
    r.atmosphere_seed = j.at("atmosphere_seed").get<int>();
    r.noise_seed = j.at("noise_seed").get<int>();
    r.status = j.at("status").get<std::string>();
    r.detail = j.at("detail").get<std::string>();
    r.config_hash = j.at("config_hash").get<std::string>();
    r.calibration_hash = j.at("calibration_hash").get<std::string>();
    r.wall_time_s = j.at("wall_time_s").get<double>();
    for (const auto& [key, value] : j.at("kpps").items())
      if (const auto v = number_of(&value)) r.kpps[key] = *v;
    return r;
  } catch (const std::exception&) {
    return std::nullopt;
  }
}

std::string sweep_table_csv(const SweepSpec& spec, const std::vector<CaseResult>& rows) {
  std::string out = "case";
  for (const auto& a : spec.vary) out.append(",").append(csv_cell(a.key));
  for (const auto& a : spec.vary)
    for (const auto& l : a.linked) out.append(",").append(csv_cell(l.first));
  out += ",repetition,atmosphere_seed,noise_seed,status";
  for (const auto& k : kpp_names()) out += "," + k;
  out += ",wall_time_s,detail\n";
  for (const auto& r : rows) {
    out += r.id;
    for (const auto& v : r.values) out.append(",").append(csv_cell(v));
    for (const auto& v : linked_values_of(spec, r.values)) out.append(",").append(csv_cell(v));
    for (int n : {r.repetition, r.atmosphere_seed, r.noise_seed}) out.append(",").append(std::to_string(n));
    out.append(",").append(r.status);
    for (const auto& k : kpp_names()) {
      const auto it = r.kpps.find(k);
      out += ",";
      if (it != r.kpps.end()) out += number_text(it->second);
    }
    out += "," + number_text(r.wall_time_s) + "," + csv_cell(r.detail) + "\n";
  }
  return out;
}

std::string sweep_table_json(const SweepSpec& spec, const std::vector<CaseResult>& rows) {
  Json axes = Json::array();
  for (const auto& a : spec.vary)
  {
    Json axis{{"key", a.key}, {"unit", a.unit}, {"values", Json(a.values)}};
    if (!a.linked.empty()) {
      Json with = Json::object();
      for (const auto& [key, list] : a.linked) with[key] = Json(list);
      axis["with"] = with;
    }
    axes.push_back(axis);
  }
  Json cases = Json::array();
  for (const auto& r : rows) {
    Json c = Json::object();
    c["case"] = r.id;
    for (std::size_t a = 0; a < spec.vary.size() && a < r.values.size(); ++a) {
      double v = 0.0;
      if (is_number(r.values[a], &v)) c[spec.vary[a].key] = v;
      else c[spec.vary[a].key] = r.values[a];
    }
    {
      const std::vector<std::string> lv = linked_values_of(spec, r.values);
      std::size_t n = 0;
      for (const auto& a : spec.vary)
        for (const auto& l : a.linked) {
          double v = 0.0;
          const std::string& t = lv[n++];
          if (is_number(t, &v)) c[l.first] = v;
          else c[l.first] = t;
        }
    }
    c["repetition"] = r.repetition;
    c["atmosphere_seed"] = r.atmosphere_seed;
    c["noise_seed"] = r.noise_seed;
    c["status"] = r.status;
    for (const auto& k : kpp_names()) {
      const auto it = r.kpps.find(k);
      c[k] = it != r.kpps.end() ? Json(it->second) : Json();
    }
    c["wall_time_s"] = r.wall_time_s;
    c["config_hash"] = r.config_hash;
    c["calibration_hash"] = r.calibration_hash;
    c["detail"] = r.detail;
    cases.push_back(c);
  }
  return json_text(Json{{"sweep", spec.source}, {"repetitions", spec.repetitions}, {"axes", axes}, {"cases", cases}}, 2) + "\n";
}

void write_sweep_figure(const std::string& path, const SweepSpec& spec, const std::vector<CaseResult>& rows) {
  if (spec.vary.empty()) throw InvalidArgument("write_sweep_figure: the sweep has no axis");
  const SweepAxis& a0 = spec.vary[0];
  const std::string xlabel = a0.key + (a0.unit.empty() ? std::string() : " [" + a0.unit + "]");
  // x of a value: the number, or its index when it is not one.
  const auto x_of = [&](const std::string& v) {
    double x = 0.0;
    if (is_number(v, &x)) return x;
    const auto it = std::find(a0.values.begin(), a0.values.end(), v);
    return static_cast<double>(it - a0.values.begin());
  };
  const std::vector<std::string> groups = spec.vary.size() > 1 ? spec.vary[1].values : std::vector<std::string>{""};
  const auto series = [&](const std::string& kpp, const std::string& label_prefix) {
    std::vector<PlotSeries> out;
    for (const auto& g : groups) {
      PlotSeries s;
      s.markers = true;
      s.label = label_prefix + (spec.vary.size() > 1 ? spec.vary[1].key + " = " + g : std::string());
      // One point per value of the first axis: the mean over the repetitions that have the KPP.
      for (const auto& v : a0.values) {
        double sum = 0.0;
        int n = 0;
        for (const auto& r : rows) {
          if (r.values.empty() || r.values[0] != v) continue;
          if (spec.vary.size() > 1 && (r.values.size() < 2 || r.values[1] != g)) continue;
          const auto it = r.kpps.find(kpp);
          if (it == r.kpps.end()) continue;
          sum += it->second;
          ++n;
        }
        if (n == 0) continue;
        s.x.push_back(x_of(v));
        s.y.push_back(sum / n);
      }
      out.push_back(std::move(s));
    }
    return out;
  };
  LinePanel strehl{series("strehl_peak", ""), {}, "Strehl (long exposure, science wavelength)", xlabel, "Strehl"};
  LinePanel tt{series("tt_jitter_psf_mas", "PSF "), {}, "Tip-tilt jitter", xlabel, "jitter [mas]"};
  for (auto& s : series("tt_jitter_wf_mas", "wavefront ")) tt.series.push_back(std::move(s));
  LinePanel petal{series("max_petal_piston_rms_nm", ""), {}, "Worst petal piston rms", xlabel, "piston rms [nm]"};
  // A sweep with an initial petal error (validation.initial_petal_*): the study's "final vs
  // initial petal piston" in the same panel (the driven petal against the others).
  const bool initial_petal = std::any_of(rows.begin(), rows.end(), [](const CaseResult& r) {
    const auto it = r.kpps.find("driven_petal_initial_nm");
    return it != r.kpps.end() && it->second != 0.0;
  });
  if (initial_petal) {
    petal.title = "Petal piston: worst rms, driven petal initial and final";
    petal.ylabel = "piston [nm]";
    for (auto& s : petal.series) s.label = "worst rms " + s.label;
    for (auto& s : series("driven_petal_initial_nm", "initial ")) petal.series.push_back(std::move(s));
    for (auto& s : series("driven_petal_final_nm", "final ")) petal.series.push_back(std::move(s));
  }
  LinePanel tvc{{}, {}, "TVC 5#gs, ideal coronagraph", xlabel, "contrast [I / I#dpeak#u]"};
  tvc.log_y = true;
  for (int n : kTvcSeparationsLd)
    for (auto& s : series("tvc_icor_" + std::to_string(n) + "ld", std::to_string(n) + " #gl/D "))
      tvc.series.push_back(std::move(s));
  const auto drop_empty = [](LinePanel& p) {
    p.series.erase(std::remove_if(p.series.begin(), p.series.end(), [](const PlotSeries& s) { return s.x.empty(); }),
                   p.series.end());
    if (p.series.empty()) p.series.push_back({"no data", {0.0}, {p.log_y ? 1.0 : 0.0}, true});
  };
  for (LinePanel* p : {&strehl, &tt, &petal, &tvc}) drop_empty(*p);
  write_page(path, {strehl, tt, petal, tvc}, 2, 2, "srtc sweep " + std::filesystem::path(spec.source).filename().string());
}

}  // namespace srtc::io
