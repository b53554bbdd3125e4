// `srtc sweep SWEEP.yaml --out DIR`: `srtc validate` over a grid of configuration values (issue 15,
// item 2; sweep files: srtc/io/sweep.hpp). Every stage runs as its own `srtc <stage>` process, as in
// `srtc pipeline`, with its output in a log file beside its results:
//   DIR/cache/cal-<calibration hash>/         `srtc calibrate`, once per distinct calibration hash
//   DIR/cache/cm-<calibration hash>-<h>.h5    `srtc cm` at angle 0, once per distinct (calibration,
//                                             m4_misregistration + fitting sections: h)
//   DIR/cases/<id>/config.yaml, validation/   the case's configuration and its `srtc validate` sheet
//   DIR/cases/<id>/result.json                the case's row (written atomically, last)
//   DIR/sweep.csv, sweep.json, sweep.png      the table and the figure (rank 0)
// A case whose result.json exists for the same configuration hash is skipped (resume; a case whose
// row is "error" runs again). A failed
// stage makes its case a row with status "error" (the stage and exit code in detail). Under an MPI
// launcher (srtc/parallel/ranks.hpp) calibrations, then CMs, then cases are spread over the ranks
// (item i on rank i mod N), with a barrier between the phases; the stage processes run without
// the launcher's environment, as serial srtc.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include "cli_common.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/io/atomic_file.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/json.hpp"
#include "srtc/io/sweep.hpp"
#include "srtc/parallel/ranks.hpp"

namespace {
namespace fs = std::filesystem;
using namespace srtc;

struct SweepArgs {
  std::string sweep_path;
  std::string out_dir = "sweep";
};

/// Runs `srtc args` as a serial stage process, its stdout and stderr appended to log.
int run_stage(const std::vector<std::string>& args, const std::string& log) {
  cli::StageIo io;
  io.log_path = log;
  io.serial = true;
  return cli::run_self(args, io, "sweep");
}

struct Paths {
  fs::path root;
  fs::path cal(const std::string& h) const { return root / "cache" / ("cal-" + h); }
  fs::path cm(const std::string& k) const { return root / "cache" / ("cm-" + k + ".h5"); }
  fs::path cas(const std::string& id) const { return root / "cases" / id; }
};

/// Runs one case (config written, validate into its folder); never throws for a failed stage.
io::CaseResult run_case(const io::SweepCase& c, const Paths& p) {
  Timer t;
  io::CaseResult r = io::case_row(c);
  const fs::path dir = p.cas(c.id);
  try {
    io::create_directories(dir.string());
    const std::string cfg = (dir / "config.yaml").string();
    io::write_text_file(cfg, io::to_yaml(c.config));
    const fs::path cal = p.cal(r.calibration_hash), cm = p.cm(io::cm_cache_key(c.config));
    if (!fs::exists(cal / io::kCalibrationFile)) {
      r.status = "error";
      r.detail = "no calibration (its stage failed: " + (cal.string() + ".log") + ")";
    } else if (!fs::exists(cm)) {
      r.status = "error";
      r.detail = "no CM (its stage failed: " + cm.string() + ".log)";
    } else {
      const fs::path val = dir / "validation";
      char angle[32];
      std::snprintf(angle, sizeof angle, "%.12g", c.config.validation.rotation_deg);
      io::ValidateExit run;
      run.log_path = (dir / "validate.log").string();
      run.summary_json_path = (val / "summary.json").string();
      run.failed_thresholds_code = cli::kExitValidationFailed;
      run.exit_code = run_stage({"validate", cfg, "--cm", cm.string(), "--calibration", cal.string(), "--rotation-deg",
                                 angle, "--out", val.string()},
                                run.log_path);
      io::set_case_outcome(r, run, c.config.validation.thresholds.max_warmup_residual_ratio);
    }
  } catch (const std::exception& e) {
    r.status = "error";
    r.detail = e.what();
  }
  r.wall_time_s = t.elapsed_s();
  return r;
}

std::string eta_text(double s) {
  char b[32];
  if (s < 120) std::snprintf(b, sizeof b, "%.0f s", s);
  else if (s < 7200) std::snprintf(b, sizeof b, "%.1f min", s / 60);
  else std::snprintf(b, sizeof b, "%.1f h", s / 3600);
  return b;
}

int run_sweep(const SweepArgs& args, const cli::GlobalOptions& global) {
  parallel::Ranks& ranks = parallel::Ranks::world();
  cli::require_input("SWEEP", args.sweep_path);
  const io::SweepSpec spec = io::load_sweep(args.sweep_path);
  const std::vector<io::SweepCase> cases = io::enumerate_cases(spec);
  const Paths p{fs::path(args.out_dir)};
  io::create_directories((p.root / "cache").string());
  io::create_directories((p.root / "cases").string());
  const std::string who = ranks.distributed() ? " (" + ranks.describe() + ")" : std::string();
  Timer total;

  // Phase 1 and 2: every distinct calibration, then every distinct CM, each made once.
  std::vector<const io::SweepCase*> cal_of, cm_of;
  {
    std::map<std::string, int> seen_cal, seen_cm;
    for (const auto& c : cases) {
      if (seen_cal.emplace(io::calibration_hash(c.config), 0).second) cal_of.push_back(&c);
      if (seen_cm.emplace(io::cm_cache_key(c.config), 0).second) cm_of.push_back(&c);
    }
  }
  if (ranks.root())
    std::fprintf(stderr, "srtc sweep: %zu cases, %zu calibrations, %zu CMs, %s\n", cases.size(), cal_of.size(),
                 cm_of.size(), ranks.describe().c_str());
  const auto stage_config = [&](const io::SweepCase& c, const std::string& tag) {
    const fs::path f = p.root / "cache" / ("config-" + tag + ".yaml");
    io::write_text_file(f.string(), io::to_yaml(c.config));
    return f.string();
  };
  for (int i : ranks.share(static_cast<int>(cal_of.size()))) {
    const io::SweepCase& c = *cal_of[i];
    const std::string h = io::calibration_hash(c.config);
    const fs::path cal = p.cal(h);
    if (fs::exists(cal / io::kCalibrationFile)) continue;
    Timer t;
    const int rc = run_stage({"calibrate", stage_config(c, "cal-" + h), "--out", cal.string()}, cal.string() + ".log");
    std::fprintf(stderr, "srtc sweep%s: calibration %s %s in %.1f s\n", who.c_str(), h.c_str(),
                 rc == 0 ? "done" : ("FAILED (exit " + std::to_string(rc) + ")").c_str(), t.elapsed_s());
  }
  ranks.barrier();
  for (int i : ranks.share(static_cast<int>(cm_of.size()))) {
    const io::SweepCase& c = *cm_of[i];
    const std::string k = io::cm_cache_key(c.config), h = io::calibration_hash(c.config);
    const fs::path cm = p.cm(k);
    if (fs::exists(cm) || !fs::exists(p.cal(h) / io::kCalibrationFile)) continue;
    Timer t;
    const int rc = run_stage({"cm", stage_config(c, "cm-" + k), "--calibration", p.cal(h).string(), "--rotation-deg", "0",
                              "--out", cm.string()},
                             cm.string() + ".log");
    std::fprintf(stderr, "srtc sweep%s: CM %s %s in %.1f s\n", who.c_str(), k.c_str(),
                 rc == 0 ? "done" : ("FAILED (exit " + std::to_string(rc) + ")").c_str(), t.elapsed_s());
  }
  ranks.barrier();

  // Phase 3: the cases of this rank; those already done (same configuration hash) are skipped.
  const std::vector<int> mine = ranks.share(static_cast<int>(cases.size()));
  int done = 0, skipped = 0, ran = 0;
  double t_run = 0.0;
  for (int i : mine) {
    const io::SweepCase& c = cases[i];
    const std::string result_path = (p.cas(c.id) / "result.json").string();
    const auto previous = io::read_case_result(result_path);
    if (previous && previous->config_hash == io::config_hash(c.config) && previous->status != "error") {
      ++skipped;
      ++done;
      continue;
    }
    const io::CaseResult r = run_case(c, p);
    io::write_case_result(result_path, r);
    t_run += r.wall_time_s;
    ++ran;
    ++done;
    const double eta = t_run / ran * static_cast<double>(mine.size() - done);
    std::fprintf(stderr, "srtc sweep%s: %d/%zu %s %s%s%s in %.1f s, ETA %s\n", who.c_str(), done, mine.size(),
                 c.id.c_str(), r.status.c_str(), r.detail.empty() ? "" : ": ", r.detail.c_str(), r.wall_time_s,
                 eta_text(eta).c_str());
  }
  if (skipped > 0)
    std::fprintf(stderr, "srtc sweep%s: %d cases already done (resumed)\n", who.c_str(), skipped);
  ranks.barrier();
  if (!ranks.root()) return cli::kExitOk;

  // Rank 0: the table and the figure, from every case's result file.
  std::vector<io::CaseResult> rows;
  std::map<std::string, int> counts;
  for (const auto& c : cases) {
    auto r = io::read_case_result((p.cas(c.id) / "result.json").string());
    if (!r) {
      r = io::case_row(c);  // status "missing"
      r->detail = "no result file (a rank failed?)";
    }
    ++counts[r->status];
    rows.push_back(*r);
  }
  const std::string csv = (p.root / "sweep.csv").string(), json = (p.root / "sweep.json").string(),
                    png = (p.root / "sweep.png").string();
  io::write_text_file(csv, io::sweep_table_csv(spec, rows));
  io::write_text_file(json, io::sweep_table_json(spec, rows));
  io::write_sweep_figure(png, spec, rows);
  const auto count = [&](const std::string& k) { return counts.count(k) ? counts.at(k) : 0; };
  const int n_errors = count("error") + count("missing");
  if (global.json) {
    io::Json st = io::Json::object();
    for (const auto& [k, v] : counts) st[k] = v;
    std::cout << srtc::io::json_text(io::Json{{"ok", n_errors == 0}, {"cases", static_cast<int>(cases.size())}, {"status", st}, {"ranks", ranks.size()}, {"table_csv", csv}, {"table_json", json}, {"figure", png}, {"wall_time_s", total.elapsed_s()}}, 2)
              << "\n";
  } else {
    std::cout << "srtc sweep: " << cases.size() << " cases in " << total.elapsed_s() << " s (";
    bool first = true;
    for (const auto& [k, v] : counts) std::cout << (first ? "" : ", ") << v << " " << k, first = false;
    std::cout << "); table " << csv << ", " << json << "; figure " << png << "\n";
  }
  return cli::kExitOk;
}

srtc::cli::Registrar reg([](CLI::App& app, srtc::cli::GlobalOptions& global) {
  auto args = std::make_shared<SweepArgs>();
  auto* cmd = app.add_subcommand("sweep", "Run srtc validate over a grid of configuration values (resumable; spreads over ranks under mpirun)");
  cmd->add_option("sweep", args->sweep_path, "Sweep file (YAML: base, set, vary, repetitions)")->required();
  cmd->add_option("--out", args->out_dir, "Output folder: cache/, cases/<id>/, sweep.csv, sweep.json, sweep.png");
  cmd->callback([args, &global] { srtc::cli::run_guarded(global, [&] { return run_sweep(*args, global); }); });
});

}  // namespace
