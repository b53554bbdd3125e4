// `srtc cm CONFIG --calibration DIR --rotation-deg R [mis-registration] --out FILE`: the CM for a
// pupil angle (or a table of angles start:stop:step) from a stored calibration, without
// recomputing anything that does not depend on the angle. FILE.fits or FILE.h5 by extension; in
// batch form one file per angle, "{angle}" in FILE replaced by the angle (else "_rot<angle>"
// before the extension). A calibration whose configuration hash differs from CONFIG's is refused
// (ConfigError, exit code 3); a missing or corrupt calibration is an IoError (exit code 5).
// The CMs are made by the library (pipeline::CmFactory); this file maps the flags, names the
// files and checks the batch.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <optional>
#include <set>
#include <filesystem>
#include <iostream>
#include <map>
#include <sstream>

#include "cli_common.hpp"
#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/core/error.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/json.hpp"
#include "srtc/pipeline/cm_factory.hpp"
#include "srtc/wfs/pyramid_options.hpp"

namespace {
using namespace srtc;
namespace fs = std::filesystem;

/// Angles of a batch are start + k step while <= stop + this fraction of a step (round-off).
constexpr double kStepTolerance = 1e-9;

struct CmArgs {
  std::string config_path, calibration_dir, out, rotation;
  long max_files = cli::kDefaultMaxFiles;
  std::optional<double> shift_x_m, shift_y_m, magnification, magnification_x, magnification_y, rotation_misreg_deg;
  bool zonal = false;
  bool nearest_first = false;  ///< Angle tables: write the nearest entry's CM first (fallback).
  std::string fitting_mode;
  std::string misregistration_file;  ///< A YAML file whose m4_misregistration section is used (`srtc misreg --out`).
  bool force_foreign = false;  ///< Use a calibration of another configuration (recorded in the CM).
};

/// Batches of up to this many angles are built and then checked with their sizes (check_batch);
/// a larger one over --max-files is refused before it is built.
constexpr double kMaxBuiltAngles = 1e6;

/// The angles of --rotation-deg: one angle, or START:STOP:STEP. A batch is counted before it is
/// built: more than kMaxBuiltAngles angles and more than max_angles (--max-files) is refused at
/// once, so 0:360:1e-300 costs nothing.
std::vector<double> parse_angles(const std::string& text, long max_angles) {
  auto number = [&](const std::string& s) {
    try {
      size_t used = 0;
      const double v = std::stod(s, &used);
      if (used != s.size()) throw std::invalid_argument(s);
      return v;
    } catch (const std::exception&) {
      throw InvalidArgument("--rotation-deg: expected a number or start:stop:step, got '" + text + "'");
    }
  };
  std::vector<std::string> parts;
  std::stringstream ss(text);
  for (std::string p; std::getline(ss, p, ':');) parts.push_back(p);
  if (parts.size() == 1) return {number(parts[0])};
  if (parts.size() != 3) throw InvalidArgument("--rotation-deg: expected start:stop:step, got '" + text + "'");
  const double a = number(parts[0]), b = number(parts[1]), s = number(parts[2]);
  if (!(s > 0) || b < a || !std::isfinite(a) || !std::isfinite(b) || !std::isfinite(s))
    throw InvalidArgument("--rotation-deg " + text + ": need finite angles, step > 0 and stop >= start");
  const double count = std::floor((b - a) / s + kStepTolerance) + 1;  // finite: a, b, s finite and s > 0
  if (!(count <= static_cast<double>(max_angles)) && !(count <= kMaxBuiltAngles))
    throw InvalidArgument(expected_got("--rotation-deg " + text, "at most " + std::to_string(max_angles) + " angles (the --max-files limit)",
                                       value_text(count) + " angles", "use a coarser step or a shorter range, or raise --max-files"));
  std::vector<double> out;
  for (long k = 0; a + k * s <= b + kStepTolerance * s; ++k) out.push_back(a + k * s);
  return out;
}

/// Decimals of the angle in the names of a batch: 2 (0.25 -> "0.25") unless the step needs more;
/// at most kMaxAngleDecimals.
constexpr int kMinAngleDecimals = 2, kMaxAngleDecimals = 9;

std::string angle_tag(double deg, int decimals = kMinAngleDecimals) {
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(decimals);
  os << deg;
  return os.str();
}

/// The fewest decimals (>= 2) that give every angle of the batch its own name: 0:1:0.001 needs 3
/// (with 2, 1001 CMs went to 101 names and 900 were overwritten). A batch whose angles no
/// kMaxAngleDecimals-decimal name tells apart is refused.
int angle_decimals(const std::vector<double>& angles, const std::string& text) {
  for (int d = kMinAngleDecimals; d <= kMaxAngleDecimals; ++d) {
    std::set<std::string> names;
    bool distinct = true;
    for (const double a : angles)
      if (!names.insert(angle_tag(a, d)).second) {
        distinct = false;
        break;
      }
    if (distinct) return d;
  }
  throw InvalidArgument(expected_got("--rotation-deg " + text, "angles that " + std::to_string(kMaxAngleDecimals) +
                                         "-decimal file names tell apart",
                                     "a step too fine for distinct CM file names", "use a coarser step"));
}

std::string output_path(const std::string& pattern, double deg, bool batch, int decimals) {
  const auto pos = pattern.find("{angle}");
  if (pos != std::string::npos) return std::string(pattern).replace(pos, 7, angle_tag(deg, decimals));
  if (!batch) return pattern;
  const fs::path p(pattern);
  return (p.parent_path() / (p.stem().string() + "_rot" + angle_tag(deg, decimals) + p.extension().string())).string();
}

int run_cm(const CmArgs& args, cli::GlobalOptions& global) {
  const io::Config config = io::load_config(args.config_path);
  const long files_per_angle = (fs::path(args.out).extension() == ".fits" ? 2 : 1) * (args.nearest_first ? 2 : 1);
  const std::vector<double> angles = parse_angles(args.rotation, std::max(1L, args.max_files / files_per_angle));
  const int decimals = angle_decimals(angles, args.rotation);
  const std::string ext = fs::path(args.out).extension().string();
  if (ext != ".fits" && ext != ".h5")
    throw InvalidArgument("--out " + args.out + ": expected a .fits or .h5 file name");
  // Batch size: files and bytes checked once the calibration gives the sizes, before any write.
  const long files_per_cm = (ext == ".fits" ? 2 : 1) * (args.nearest_first ? 2 : 1);  // FITS: CM + _m2c
  const long n_files = static_cast<long>(angles.size()) * files_per_cm;
  const std::string batch_what = "--rotation-deg " + args.rotation + " (" + std::to_string(angles.size()) + " angles)";

  geometry::Misregistration misreg = config.m4_misregistration;
  if (!args.misregistration_file.empty()) misreg = io::load_config(args.misregistration_file).m4_misregistration;
  if (args.shift_x_m) misreg.shift_x_m = *args.shift_x_m;
  if (args.shift_y_m) misreg.shift_y_m = *args.shift_y_m;
  if (args.magnification) misreg.magnification_x = misreg.magnification_y = *args.magnification;
  if (args.magnification_x) misreg.magnification_x = *args.magnification_x;
  if (args.magnification_y) misreg.magnification_y = *args.magnification_y;
  if (args.rotation_misreg_deg) misreg.rotation_deg = *args.rotation_misreg_deg;
  Problems problems;
  misreg.validate(problems, "mis-registration");
  problems.throw_if_any("mis-registration options");
  fitting::FittingOptions fo = config.fitting;
  if (!args.fitting_mode.empty() && !fitting::parse(args.fitting_mode, fo.misregistration_mode))
    throw InvalidArgument("--fitting-mode: expected fast or exact, got '" + args.fitting_mode + "'");

  pipeline::StoredCalibration stored = pipeline::read_stored_calibration(args.calibration_dir, fo);
  const cm::Calibration& cal = *stored.calibration;  // kept alive by the factory below
  std::vector<std::string> foreign;
  cli::check_input_provenance("--calibration " + args.calibration_dir, io::calibration_hash(config), cal.config_hash,
                              args.force_foreign, &foreign);
  {
    // float32 matrices: the CM (modes or actuators x signals) and m2c, plus headers/attributes.
    constexpr std::uintmax_t kBytesPerValue = 4, kOverheadPerFile = 64 * 1024;
    const std::uintmax_t rows = args.zonal ? cal.n_act() : cal.n_modes();
    const std::uintmax_t values = rows * cal.n_signals() + std::uintmax_t(cal.n_act()) * cal.n_modes();
    cli::check_batch(batch_what, n_files, values * kBytesPerValue / (ext == ".fits" ? 2 : 1) + kOverheadPerFile,
                     args.max_files, args.out);
  }

  pipeline::CmFactory factory(config, fs::path(args.config_path).parent_path().string(), std::move(stored), fo);
  const bool table = factory.is_table();
  if (args.nearest_first && !table) throw InvalidArgument("--nearest-first: the calibration is not an angle table");

  io::Json json = io::Json::array();  // --json: one object per CM written
  std::vector<std::pair<double, bool>> jobs;  // (angle, nearest-entry fallback)
  for (double deg : angles) {
    if (args.nearest_first) jobs.emplace_back(deg, true);
    jobs.emplace_back(deg, false);
  }
  for (const auto& [deg, nearest_only] : jobs) {
    pipeline::CmFactory::Result made =
        factory.make(deg, misreg, args.zonal ? cm::CmKind::kZonal : cm::CmKind::kModal, nearest_only);
    const cm::CommandMatrix& cm = made.cm;
    const cm::TableUse& use = made.table_use;
    std::string path = output_path(args.out, deg, angles.size() > 1, decimals);
    if (nearest_only) {
      const fs::path p(path);
      path = (p.parent_path() / (p.stem().string() + "_nearest" + p.extension().string())).string();
    }
    // Written atomically into the folder of --out, created (only now, after every check) when missing.
    if (const fs::path parent = fs::path(path).parent_path(); !parent.empty()) fs::create_directories(parent);
    // The file alone goes from a detector frame to commands (mask, reference at this angle,
    // signal description); config_hash is the full hash (the output folder's), the calibration's
    // goes to calibration_hash (cm.config_hash).
    const io::CmFileContents contents = factory.file_contents(made);
    std::map<std::string, std::string> options = factory.provenance_options(cm);
    if (!foreign.empty()) options["foreign_calibration"] = foreign.front();
    io::write_cm(path, cm, cal.m2c, io::make_provenance(io::config_hash(config), options), contents);
    const cm::UpdateTiming& tm = made.timing;
    if (global.json) {
      io::Json o = io::Json::object();
      o["file"] = path;
      o["rotation_deg"] = deg;
      o["kind"] = std::string(cm::to_string(cm.kind));
      o["n_modes"] = cm.n_modes;
      o["rows"] = cm.rows();
      if (table) {
        o["table_lo_deg"] = use.lo_deg;
        o["table_hi_deg"] = use.hi_deg;
        o["table_weight"] = use.weight;
        o["table_mirrored"] = use.mirrored;
        o["nearest_entry_only"] = nearest_only;
        o["time_table_s"] = made.time_table_s;
        o["time_table_load_s"] = made.time_table_load_s;
        o["time_table_interpolation_s"] = made.time_table_interpolation_s;
        o["time_table_normal_s"] = made.time_table_normal_s;
        o["time_table_cholesky_s"] = made.time_table_cholesky_s;
        o["time_solve_s"] = tm.solve_s;
      }
      o["petal_correction"] =
          factory.petal_correction() ? std::string(fitting::to_string(fo.petal_correction)) : std::string("none");
      o["time_petal_s"] = tm.petal_s;
      o["n_signals"] = cm.n_signals();
      o["fitting_mode"] = std::string(fitting::to_string(cm.fitting_mode));
      o["time_projector_s"] = tm.projector_s;
      o["time_sparse_s"] = tm.sparse_s;
      o["time_gemm_s"] = tm.gemm_s;
      o["time_total_s"] = tm.total_s;
      json.push_back(std::move(o));
    } else {
      std::cout << path << ": " << cm::to_string(cm.kind) << " CM " << cm.rows() << " x " << cm.n_signals()
                << " at " << deg << " deg (" << fitting::to_string(cm.fitting_mode) << " fit) in " << tm.total_s << " s (projector "
                << tm.projector_s << (table ? ", F = Q P " : ", P s2v ") << tm.sparse_s
                << (table ? ", F A^-1 " + std::to_string(tm.solve_s) : std::string()) << ", gemm " << tm.gemm_s
                << (factory.petal_correction() ? ", petal correction " + std::to_string(tm.petal_s) : std::string()) << ")";
      if (table)
        std::cout << "; table MMSE factored in " << made.time_table_s << " s from entries " << use.lo_deg << "/" << use.hi_deg
                  << " deg, weight " << use.weight << (use.mirrored ? ", mirrored" : "")
                  << (nearest_only ? " (nearest entry: fallback)" : "");
      std::cout << "\n";
    }
  }
  if (global.json) std::cout << io::json_text(json) << "\n";
  return cli::kExitOk;
}

cli::Registrar reg([](CLI::App& app, cli::GlobalOptions& global) {
  auto args = std::make_shared<CmArgs>();
  auto* cmd = app.add_subcommand("cm", "Command matrix for a pupil angle (or a table of angles) from a calibration");
  cmd->add_option("config", args->config_path, "Configuration (YAML) the calibration was made from")->required();
  cmd->add_option("--calibration", args->calibration_dir, "Calibration directory of `srtc calibrate`")->required();
  cmd->add_option("--out", args->out, "Output FILE.fits or FILE.h5 (batch: {angle} or _rot<angle> in the name)")
      ->required();
  cmd->add_option("--rotation-deg", args->rotation,
                  "Pupil rotation [deg] the CM is for, within [-360, 360] (required: there is no safe default angle), "
                  "or START:STOP:STEP for a batch")
      ->required();
  cmd->add_option("--max-files", args->max_files,
                  "Most files one run may write (a FITS CM is 2 files: the CM and its _m2c); a larger batch is refused "
                  "before anything is written, as is one larger than the free disk space")
      ->check(srtc::cli::positive_number());
  cmd->add_option("--misregistration", args->misregistration_file,
                  "YAML file whose m4_misregistration section replaces the configuration's (`srtc misreg --out`); "
                  "the flags below override it");
  cmd->add_option("--shift-x-m", args->shift_x_m, "M4 shift along x [m] (default: the configuration's m4_misregistration)");
  cmd->add_option("--shift-y-m", args->shift_y_m, "M4 shift along y [m] (default: the configuration's)");
  cmd->add_option("--magnification", args->magnification, "M4 magnification, both axes (default: the configuration's)");
  cmd->add_option("--magnification-x", args->magnification_x, "M4 magnification along x (default: the configuration's)");
  cmd->add_option("--magnification-y", args->magnification_y, "M4 magnification along y (default: the configuration's)");
  cmd->add_option("--rotation-misreg-deg", args->rotation_misreg_deg,
                  "M4 mis-registration rotation [deg] (default: the configuration's)");
  cmd->add_flag("--zonal", args->zonal, "Write the zonal CM s2c = m2c s2m instead of s2m");
  cmd->add_flag("--force-foreign", args->force_foreign,
                "Use a calibration made for another configuration (refused by default, exit 3); recorded in the CM's "
                "provenance as option foreign_calibration");
  cmd->add_flag("--nearest-first", args->nearest_first,
                "Angle tables: first write the CM of the nearest entry (FILE_nearest.EXT, no interpolation) as a fallback");
  cmd->add_option("--fitting-mode", args->fitting_mode,
                  "fast (reuse G) or exact (recompute G for the mis-registration) (default: the configuration's fitting.misregistration_mode)");
  cmd->callback([args, &global] { cli::run_guarded(global, [&] { return run_cm(*args, global); }); });
});

}  // namespace
