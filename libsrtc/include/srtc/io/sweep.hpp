#pragma once
// Parameter sweeps of `srtc validate` (`srtc sweep SWEEP.yaml --out DIR`, issue 15 item 2).
//
// A sweep file names a base configuration (a path, relative to the sweep file, or an inline
// mapping), fixed overrides (`set`), one or two varied keys and a number of repetitions:
//
//   base: ../metis-lite.yaml
//   set: {validation.use_config_misregistration: false}
//   vary:
//     - {key: validation.m4_misregistration.rotation_deg, values: [0, 0.25, 0.5], unit: deg}
//     - {key: atmosphere.r0_m, range: "0.1:0.2:0.05"}     # START:STOP:STEP, STOP included
//   repetitions: 2          # run k: atmosphere.seed + k, validation.noise_seed + k
//
// Linked keys: an axis may carry `with: {KEY: [v0, v1, ...], ...}`, lists of the axis's length,
// whose i-th values are set together with the axis's i-th value (the magnitude sweep: the frame
// rate and the gains the study used at each magnitude). They are not axes of their own (no extra
// cases); the table has a column for each, after the axis columns:
//
//   vary:
//     - {key: wfs.noise.magnitude, values: [4.5, 13], unit: mag,
//        with: {wfs.frame_rate_hz: [1000, 200], controller.ho_gain_i: [0.45, 0.3]}}
//
// Cases are the product vary[0] x vary[1] x repetitions, in that order (the last varies fastest):
// case i has id "case-%04d". Every key path must be a key of the configuration (a ConfigError
// names the sweep field, the key and the closest key). The KPPs of a case are read from the
// summary.json of its `srtc validate` run (read_case_kpps); the table (CSV, JSON) has one row per
// case with its varied values, seed, status and every KPP.
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "srtc/core/problems.hpp"
#include "srtc/io/config.hpp"

namespace srtc::io {

/// One varied configuration key: its values (given, or START:STOP:STEP expanded with STOP
/// included to 1e-9 of a step).
struct SweepAxis {
  std::string key;                 ///< Configuration key path, e.g. "validation.rotation_deg".
  std::vector<std::string> values; ///< YAML text of each value (numbers as written).
  std::string unit;                ///< Unit of the axis label (may be empty).
  /// Linked keys (`with:`): key -> one value (YAML text) per axis value, in file order.
  std::vector<std::pair<std::string, std::vector<std::string>>> linked;
};

struct SweepSpec {
  Config base;                                        ///< The base configuration (overrides of `set` applied).
  std::vector<std::pair<std::string, std::string>> set;  ///< Fixed overrides (key, YAML text), in file order.
  std::vector<SweepAxis> vary;                        ///< One or two axes.
  int repetitions = 1;                                ///< Seeds per point (>= 1).
  std::string source;                                 ///< The sweep file (for messages).
  /// Adds one Problem per violated rule (1 or 2 axes, each with >= 1 value, distinct keys that are
  /// configuration keys, linked lists of the axis's length whose keys are configuration keys set
  /// once in the sweep, repetitions >= 1).
  void validate(Problems& problems) const;
};

/// Parses a sweep file's text; base paths are relative to base_dir. ConfigError listing every
/// problem (unknown fields, bad ranges, unknown configuration keys) or IoError (base file).
SweepSpec parse_sweep(const std::string& yaml_text, const std::string& base_dir, const std::string& source_name);
/// Reads and parses a sweep file (base paths relative to its folder).
SweepSpec load_sweep(const std::string& path);

/// START:STOP:STEP -> START, START + STEP, ... <= STOP (+ 1e-9 STEP); InvalidArgument naming what
/// and the text when it is not three finite numbers with STEP > 0 and STOP >= START, or gives more
/// than 10000 values.
std::vector<double> expand_range(const std::string& text, const std::string& what);

/// Every configuration key path ("wfs.n_subapertures", "validation.m4_misregistration.rotation_deg").
std::vector<std::string> config_keys(const Config& config);
/// config with key set to the YAML value text (a number, a string, a [list]); ConfigError naming
/// the key when it is not a configuration key or the value breaks its rules.
Config with_override(const Config& config, const std::string& key, const std::string& value_yaml);
/// The same for several keys at once (the rules are checked once, on the result: n_frames and
/// warmup_frames may change together).
Config with_overrides(const Config& config, const std::vector<std::pair<std::string, std::string>>& overrides);

struct SweepCase {
  int index = 0;
  std::string id;                    ///< "case-0007"
  std::vector<std::string> values;   ///< One per axis (YAML text).
  /// The linked keys' values of the case (key, YAML text), axis by axis in file order.
  std::vector<std::pair<std::string, std::string>> linked;
  int repetition = 0;                ///< k of atmosphere.seed + k.
  int atmosphere_seed = 0, noise_seed = 0;
  Config config;                     ///< The base with the case's values and seeds.
};
/// Every case of the sweep, in order (see the header comment).
std::vector<SweepCase> enumerate_cases(const SweepSpec& spec);

/// Status of a case: "passed" (validate exit 0), "failed_thresholds" (exit 6: a valid row whose
/// CM failed its gates), "diverged" (a non-finite or runaway residual), "error" (any stage failed;
/// detail says which and its exit code).
struct CaseResult {
  std::string id;
  std::vector<std::string> values;
  int repetition = 0, atmosphere_seed = 0, noise_seed = 0;
  std::string status, detail;
  std::string config_hash, calibration_hash;
  double wall_time_s = 0.0;
  std::map<std::string, double> kpps;  ///< Name -> value (see kpp_names()).
};

/// The KPP columns of the table, in order: strehl_peak, strehl_wavefront, tt_jitter_psf_mas,
/// tt_jitter_wf_mas, wavefront_rms_nm, max_petal_piston_rms_nm, tvc_icor_<n>ld (ideal
/// coronagraph 5 sigma TVC, mean over azimuth, at n = 2, 4, 8 lambda/D of the science
/// wavelength, linear interpolation), ccs_frames, ccs_cut_frames, ccs_scaled_frames,
/// ccs_dropped_frames, ccs_max_force_n, warmup_max_residual_ratio.
const std::vector<std::string>& kpp_names();
/// Unit of a KPP column ("" when none), for the figure's axes.
std::string kpp_unit(const std::string& name);
/// The KPPs of a summary.json of `srtc validate` (IoError when unreadable); a missing field is
/// left out of the map (an empty cell in the table).
std::map<std::string, double> read_case_kpps(const std::string& summary_json_path);

/// The row of case c before its outcome: id, values, repetition, seeds and the hashes of its
/// configuration and calibration; status "missing" (no outcome yet, detail says so).
CaseResult case_row(const SweepCase& c);

/// Key of the CM cache of a case: io::calibration_hash(config) + "-" + the hash of its
/// m4_misregistration and fitting sections (what `srtc cm` at angle 0 depends on beyond the calibration).
std::string cm_cache_key(const Config& config);

/// How a case's `srtc validate` process ended, for set_case_outcome.
struct ValidateExit {
  int exit_code = 0;                 ///< The process's exit code (128 + signal when killed).
  int failed_thresholds_code = 6;    ///< The code of a sheet whose CM failed its gates (cli::kExitValidationFailed).
  std::string summary_json_path;     ///< Its summary.json.
  std::string log_path;              ///< Its log (named in an error's detail).
};

/// Sets row.status, detail and kpps from how its validation ended: with exit 0 or
/// failed_thresholds_code and a summary.json, the KPPs (read_case_kpps) and "passed" /
/// "failed_thresholds", or "diverged" when the Strehl or wavefront rms is missing (non-finite
/// metrics) or, for a failed sheet, warmup_max_residual_ratio exceeds max_warmup_residual_ratio
/// (> 0: validation.thresholds); any other exit, or no summary: "error" naming the exit and the log.
void set_case_outcome(CaseResult& row, const ValidateExit& run, double max_warmup_residual_ratio);

/// One case's result file (JSON, written atomically) and its reader (nullopt when missing or
/// unreadable: the case runs again).
void write_case_result(const std::string& path, const CaseResult& result);
std::optional<CaseResult> read_case_result(const std::string& path);

/// The table: CSV (header: case, <axis keys>, <linked keys>, repetition, atmosphere_seed, noise_seed, status,
/// <KPPs>, wall_time_s, detail) and JSON ({"axes": [...], "cases": [...]}).
std::string sweep_table_csv(const SweepSpec& spec, const std::vector<CaseResult>& rows);
std::string sweep_table_json(const SweepSpec& spec, const std::vector<CaseResult>& rows);
/// The figure: Strehl, TT jitter, worst petal piston rms and TVC against the first axis (one curve
/// per value of the second axis; each point the mean over the repetitions), axes with units. One PNG.
void write_sweep_figure(const std::string& path, const SweepSpec& spec, const std::vector<CaseResult>& rows);

}  // namespace srtc::io
