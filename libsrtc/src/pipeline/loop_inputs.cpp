#include "srtc/pipeline/loop_inputs.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>

#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/cm/command_matrix.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/units.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/hdf5.hpp"
#include "srtc/io/provenance.hpp"
#include "srtc/io/summary.hpp"
#include "srtc/sim/lwe.hpp"
#include "srtc/sim/scenarios.hpp"

namespace srtc::pipeline {
namespace {
namespace fs = std::filesystem;
/// Nanometres per metre: NCPA maps are in nm (divided, as the maps have always been read).
constexpr double kNmPerM = 1e9;

/// Looks for dataset `name` in the CM file, then in the HDF5 files of the calibration directory.
template <class Read>
bool find_dataset(const std::string& cm_path, const std::string& calibration_dir, const std::string& name, Read read) {
  if (fs::path(cm_path).extension() == ".h5") {
    io::Hdf5Reader r(cm_path);
    if (r.has(name)) return read(r), true;
  }
  if (!calibration_dir.empty() && fs::is_directory(calibration_dir))
    for (const auto& e : fs::directory_iterator(calibration_dir))
      if (e.path().extension() == ".h5") {
        io::Hdf5Reader r(e.path().string());
        if (r.has(name)) return read(r), true;
      }
  return false;
}
}  // namespace

LoopCm load_loop_cm(const std::string& cm_path, const std::string& calibration_dir) {
  LoopCm cm;
  const cm::CommandMatrix c = io::read_cm(cm_path);
  const io::CmFileContents contents = io::read_cm_contents(cm_path, c);
  cm.s2m = c.data;
  cm.rotation_deg = c.rotation_deg;
  cm.calibration_hash = c.config_hash;
  // m2c: the CM's own (float32 in the CM's HDF5 file, or <stem>_m2c.fits beside a FITS CM), else
  // the calibration's (float64 in calibration.h5).
  if (fs::path(cm_path).extension() == ".h5") {
    io::Hdf5Reader r(cm_path);
    if (r.has("m2c")) cm.m2c = r.read_matrix_f32("m2c");
  } else if (fs::path(cm_path).extension() == ".fits" && fs::exists(io::m2c_fits_path(cm_path))) {
    const std::string m2c_path = io::m2c_fits_path(cm_path);
    cm.m2c = io::read_fits_matrix(m2c_path).data.cast<float>();
    // The CM names its m2c by the hash of its data (M2CHASH): another CM's m2c is refused.
    if (!contents.m2c_hash.empty() && io::float32_data_hash(cm.m2c) != contents.m2c_hash)
      throw IoError(expected_got(m2c_path, "the m2c of " + cm_path + " (M2CHASH " + contents.m2c_hash + ")",
                                 "data hash " + io::float32_data_hash(cm.m2c), "the m2c file belongs to another CM"));
  }
  if (cm.m2c.size() == 0)
    find_dataset(cm_path, calibration_dir, "m2c", [&](const io::Hdf5Reader& r) { cm.m2c = r.read_matrix("m2c").cast<float>(); });
  if (cm.m2c.size() == 0)
    throw IoError(expected_got("m2c", "a dataset m2c in the CM's HDF5 file, <stem>_m2c.fits or the calibration directory",
                               "none found", "pass --calibration DIR (the directory of `srtc calibrate`)"));
  if (c.kind == cm::CmKind::kZonal) {
    cm::ModalFromZonal modal = cm::modal_from_zonal(cm_path, c.data, cm.m2c);
    cm.s2m = std::move(modal.s2m);
    cm.zonal_residual = modal.residual;
  }
  if (cm.m2c.cols() != cm.s2m.rows())
    throw IoError(expected_got(cm_path + ": m2c", std::to_string(cm.s2m.rows()) + " columns (the modes of the CM)",
                               std::to_string(cm.m2c.rows()) + " x " + std::to_string(cm.m2c.cols()),
                               "the m2c belongs to another CM"));
  // The valid subapertures: the CM file's own mask (HDF5 dataset or FITS VALIDSUB), else the
  // calibration's.
  if (contents.valid_subapertures) {
    cm.valid_subapertures = contents.valid_subapertures->array() != 0.0;
  } else {
    find_dataset(cm_path, calibration_dir, "valid_subapertures", [&](const io::Hdf5Reader& r) {
      const Eigen::MatrixXd v = r.read_matrix("valid_subapertures");
      cm.valid_subapertures = v.array() != 0.0;
    });
  }
  return cm;
}

void LoopOptions::validate(Problems& problems, std::string_view prefix) const {
  if (rotation_deg && !std::isfinite(*rotation_deg))
    problems.add(std::string(prefix) + ".rotation_deg", value_text(*rotation_deg), "a finite angle [deg]");
}

LoopSetup make_loop_inputs(const io::Config& config, const LoopCm& cm, const LoopOptions& options) {
  {
    Problems p;
    options.validate(p);
    p.throw_if_any("loop options");
  }
  const sim::SimOptions& opts = config.validation;
  LoopSetup setup;
  sim::LoopInputs& in = setup.inputs;
  in.pupil = config.pupil;
  in.wfs = config.wfs;
  in.m4 = config.m4;
  if (opts.true_m4_coupling > 0) in.m4.coupling = opts.true_m4_coupling;
  in.m4_misregistration = opts.use_config_misregistration ? config.m4_misregistration : opts.m4_misregistration;
  if (options.rotation_deg) {
    in.rotation_deg = *options.rotation_deg;
    setup.rotation_source = RotationSource::kOption;
  } else if (cm.rotation_deg) {
    in.rotation_deg = *cm.rotation_deg;
    setup.rotation_source = RotationSource::kCm;
  } else {
    in.rotation_deg = opts.rotation_deg;
    setup.rotation_source = RotationSource::kValidation;
  }
  in.atmosphere = config.atmosphere;
  in.controller = config.controller;
  in.ccs = config.ccs;
  in.s2m = cm.s2m;
  in.m2c = cm.m2c;
  in.valid_subapertures = cm.valid_subapertures;
  const geometry::WfsGrid wfs_grid(config.wfs.grid);
  if (in.valid_subapertures.size() == 0) {
    // Not stored: the valid set of the calibration is a deterministic function of the
    // configuration (the PWFS on the calibration pupil), so recompute it.
    wfs::PyramidOptions wo = config.wfs;
    wo.noise.enabled = false;
    const wfs::PyramidWfs calib(calibration::calibration_pupil(config.pupil, wfs_grid, config.calibration), wo);
    in.valid_subapertures = calib.valid_subapertures();
  }
  if (options.s2m_initial) {
    if (options.s2m_initial->rows() != cm.s2m.rows() || options.s2m_initial->cols() != cm.s2m.cols())
      throw DimensionMismatch(expected_got("initial CM", "the shape of the CM, " + std::to_string(cm.s2m.rows()) + " x " +
                                                             std::to_string(cm.s2m.cols()),
                                           std::to_string(options.s2m_initial->rows()) + " x " +
                                               std::to_string(options.s2m_initial->cols())));
    in.s2m_initial = *options.s2m_initial;
    in.initial_cm_frames = opts.initial_cm_frames;
  }
  in.open_loop_frames = opts.open_loop_frames;
  in.modal_residuals = opts.modal_residuals;
  in.noise_seed = opts.noise_seed;
  if (!opts.ncpa_fits.empty()) {
    const geometry::SquareGrid grid = wfs_grid.pupil_grid();
    const fs::path given(opts.ncpa_fits);
    const std::string path =
        given.is_relative() && !options.config_dir.empty() ? (fs::path(options.config_dir) / given).string() : opts.ncpa_fits;
    const io::FitsImage img = io::read_fits_image(path);
    if (img.data.rows() != grid.n || img.data.cols() != grid.n)
      throw IoError(expected_got(opts.ncpa_fits, std::to_string(grid.n) + " x " + std::to_string(grid.n),
                                 std::to_string(img.data.rows()) + " x " + std::to_string(img.data.cols()),
                                 "the NCPA map must be on the PWFS pupil grid (nm)"));
    in.ncpa_opd_m = img.data.array() / kNmPerM;
  }
  // The scenarios (Zernike and water-vapour NCPA, initial petal error, vibrations, the LWE's and
  // the wind shake's parameters): sim module; then their data files.
  sim::apply_scenarios(opts, in);
  const auto config_relative = [&](const std::string& given) {
    return fs::path(given).is_relative() && !options.config_dir.empty() ? (fs::path(options.config_dir) / given).string()
                                                                         : given;
  };
  if (!opts.lwe_fits.empty()) in.lwe.cube_m = read_lwe_cube(config_relative(opts.lwe_fits), wfs_grid.pupil_grid().n);
  if (!opts.windshake_psd.empty()) in.windshake.psd = read_windshake_psd_csv(config_relative(opts.windshake_psd));
  return setup;
}

std::vector<geometry::Map> read_lwe_cube(const std::string& path, int n) {
  io::FitsCube cube;
  try {
    cube = io::read_fits_cube(path);
  } catch (const IoError& e) {
    throw IoError(std::string("validation.lwe_fits: ") + e.what());
  }
  if (cube.frames.empty() || cube.frames.front().size() == 0)
    throw IoError(expected_got("validation.lwe_fits (" + path + ")", "a cube of at least one frame of OPD [m]",
                               std::to_string(cube.frames.size()) + " frames"));
  std::vector<geometry::Map> out;
  out.reserve(cube.frames.size());
  for (const auto& f : cube.frames) out.push_back(sim::resample_bilinear(f, n));
  return out;
}

sim::WindShakePsd read_windshake_psd_csv(const std::string& path) {
  std::ifstream file(path);
  if (!file) throw IoError(expected_got("validation.windshake_psd", "a readable CSV file", path + " (cannot open)"));
  sim::WindShakePsd psd;
  std::string line;
  int line_no = 0;
  std::size_t columns = 0;
  bool first_data_line = true;
  while (std::getline(file, line)) {
    ++line_no;
    const std::size_t start = line.find_first_not_of(" \t\r");
    if (start == std::string::npos || line[start] == '#') continue;
    std::vector<double> values;
    std::stringstream cells(line);
    std::string cell;
    bool numbers = true;
    while (std::getline(cells, cell, ',')) {
      std::size_t used = 0;
      double v = 0.0;
      try {
        v = std::stod(cell, &used);
      } catch (const std::exception&) {
        numbers = false;
        break;
      }
      if (cell.find_first_not_of(" \t\r", used) != std::string::npos) {
        numbers = false;
        break;
      }
      values.push_back(v);
    }
    if (!numbers && first_data_line) {  // a header line
      first_data_line = false;
      continue;
    }
    first_data_line = false;
    if (!numbers || values.size() < 2 || values.size() > 3 || (columns != 0 && values.size() != columns))
      throw IoError(expected_got("validation.windshake_psd (" + path + ", line " + std::to_string(line_no) + ")",
                                 columns ? std::to_string(columns) + " numbers, as the lines before"
                                         : "frequency_hz, psd_x[, psd_y] (2 or 3 numbers)",
                                 "\"" + line + "\""));
    columns = values.size();
    constexpr double kMas2PerRad2 = units::kRadToMas * units::kRadToMas;
    psd.frequency_hz.push_back(values[0]);
    psd.psd_x_rad2_per_hz.push_back(values[1] / kMas2PerRad2);
    psd.psd_y_rad2_per_hz.push_back(values[columns == 3 ? 2 : 1] / kMas2PerRad2);
  }
  Problems p;
  sim::validate_windshake_psd(p, "validation.windshake_psd", psd);
  p.throw_if_any(path);
  return psd;
}

metrics::MetricsOptions validation_metrics_options(const io::Config& config) {
  (void)config;  // no configuration section of its own yet
  metrics::MetricsOptions o;
  o.aosat = true;
  return o;
}

std::string rotation_source_text(RotationSource source, const ValidationFiles& files) {
  switch (source) {
    case RotationSource::kOption: return files.rotation_option;
    case RotationSource::kCm: return "the CM's angle";
    case RotationSource::kValidation: break;
  }
  return "validation.rotation_deg";
}

io::Json validation_record(const io::Config& config, const LoopCm& cm, const LoopSetup& setup, const ValidationFiles& files) {
  io::Json r = io::Json::object();
  if (!files.config_path.empty()) r["config"] = files.config_path;
  r["config_hash"] = io::config_hash(config);
  if (!files.cm_path.empty()) r["cm"] = files.cm_path;
  r["magnitude"] = config.wfs.noise.magnitude;
  r["noise"] = config.wfs.noise.enabled;
  r["frame_rate_hz"] = config.wfs.frame_rate_hz;
  r["rotation_deg"] = setup.inputs.rotation_deg;
  r["rotation_source"] = rotation_source_text(setup.rotation_source, files);
  r["cm_kind"] = cm.zonal_residual ? "zonal" : "modal";
  if (cm.zonal_residual) r["zonal_span_residual"] = *cm.zonal_residual;
  if (!files.out_dir.empty()) r["out_dir"] = files.out_dir;
  r["calibration_hash"] = io::calibration_hash(config);
  if (!files.foreign_inputs.empty()) r["foreign_inputs"] = files.foreign_inputs;
  return r;
}

io::Json with_loop_sizes(io::Json record, const sim::ClosedLoop& loop) {
  record["n_modes"] = loop.n_modes();
  record["n_signals"] = loop.n_signals();
  record["n_actuators"] = loop.n_actuators();
  return record;
}

io::Json write_residual_dump(const std::string& path, const std::vector<Eigen::ArrayXXd>& cube_nm,
                             const geometry::Map& pupil, const io::Config& config, double rotation_deg,
                             const std::string& config_path, const std::string& cm_path) {
  const geometry::SquareGrid grid = geometry::WfsGrid(config.wfs.grid).pupil_grid();
  // Provenance and what `srtc analyze` needs to read it back: unit, pixel scale, wavelength, rate.
  io::FitsHeader header = io::provenance_header(io::make_provenance(
      io::config_hash(config), {{"config", config_path}, {"cm", cm_path}, {"rotation_deg", io::option_text(rotation_deg)}}));
  io::FitsHeader pupil_header = header;
  header.set("BUNIT", "nm", "science residual wavefront, OPD");
  header.set("PIXSCALE", grid.pixel_m, "[m] pupil pixel (srtc analyze --pixel-scale-m)");
  header.set("WAVELEN", config.validation.science_wavelength_m, "[m] science wavelength of the metrics");
  header.set("FRATE", config.wfs.frame_rate_hz, "[Hz] frame rate (one frame per NAXIS3 plane)");
  header.set("WARMUP", static_cast<std::int64_t>(config.validation.warmup_frames), "warm-up frames simulated before plane 1");
  pupil_header.set("BUNIT", "1", "pupil transmission");
  pupil_header.set("PIXSCALE", grid.pixel_m, "[m] pupil pixel");
  io::write_fits_cube(path, cube_nm, header, io::FitsPixel::kFloat32);
  const std::string pupil_path = std::filesystem::path(path).replace_extension("").string() + "_pupil.fits";
  io::write_fits_image(pupil_path, Eigen::MatrixXd(pupil.matrix()), pupil_header);
  io::Json keys = io::Json::object();
  keys["dump_residuals"] = path;
  keys["dump_pupil"] = pupil_path;
  keys["pixel_scale_m"] = grid.pixel_m;
  return keys;
}

namespace {
io::Json spread_json(const sim::Spread& s) {
  return io::Json{{"min", s.min}, {"max", s.max}, {"mean", s.mean}, {"std", s.std}};
}
}  // namespace

SingleSeedSheet run_single_seed_sheet(const io::Config& config, const sim::LoopInputs& inputs,
                                      const sim::SimOptions& options, const io::Json& record,
                                      const std::string& dump_path, const std::string& dump_config_path,
                                      const std::string& dump_cm_path, const sim::FrameProgress& progress) {
  static constexpr double kNmPerM = 1.0 / units::kNanometre;  // dumped residual cubes are in nm
  sim::ClosedLoop loop(inputs);
  std::vector<Eigen::ArrayXXd> cube;
  std::function<void(const geometry::Map&)> dump;
  if (!dump_path.empty()) {
    cube.reserve(static_cast<std::size_t>(std::max(options.n_frames - options.warmup_frames, 0)));
    dump = [&cube](const geometry::Map& q) { cube.push_back(q * kNmPerM); };
  }
  SingleSeedSheet out{sim::run_validation(loop, options, validation_metrics_options(config), dump, progress), {}};
  out.record = with_loop_sizes(record, loop);
  if (!dump_path.empty())  // the cube (nm) and its pupil, ready for `srtc analyze`
    out.record.update(write_residual_dump(dump_path, cube, loop.pupil(), config, inputs.rotation_deg,
                                          dump_config_path, dump_cm_path));
  return out;
}

MultiSeedSheet run_multi_seed_sheet(const io::Config& config, const sim::LoopInputs& inputs,
                                    const sim::SimOptions& options, const io::Json& record, const std::string& out_dir,
                                    const sim::FrameProgress& progress) {
  auto dir_of = [&](const sim::SeedRun& run) {
    return (std::filesystem::path(out_dir) /
            ("seed_" + std::to_string(run.atmosphere_seed) + "_" + std::to_string(run.noise_seed)))
        .string();
  };
  MultiSeedSheet out;
  out.validation = sim::run_validation_seeds(
      inputs, options, validation_metrics_options(config),
      [&](const sim::SeedRun& run) {
        if (out_dir.empty()) return;
        io::Json r = record;
        r["atmosphere_seed"] = run.atmosphere_seed;
        r["noise_seed"] = run.noise_seed;
        io::write_summary(dir_of(run), run.result, r);
      },
      progress);
  const sim::MultiSeedValidation& mv = out.validation;
  io::Json rows = io::Json::array();
  for (const sim::SeedRun& run : mv.runs) {
    const sim::ValidationResult& r = run.result;
    io::Json o = io::Json::object();
    o["atmosphere_seed"] = run.atmosphere_seed;
    o["noise_seed"] = run.noise_seed;
    o["strehl_peak"] = r.metrics.strehl_peak;
    o["max_petal_piston_rms_nm"] = r.max_petal_piston_rms_nm();
    o["tt_jitter_wf_mas"] = r.metrics.tt_jitter_wf_mas;
    o["wavefront_rms_nm"] = r.metrics.wavefront_rms_nm;
    o["warmup_max_residual_ratio"] = r.warmup_max_residual_ratio;
    o["passed"] = r.passed;
    if (!out_dir.empty()) o["summary_dir"] = dir_of(run);
    rows.push_back(o);
  }
  io::Json sp = io::Json::object();
  sp["strehl_peak"] = spread_json(mv.strehl_peak);
  sp["max_petal_piston_rms_nm"] = spread_json(mv.max_petal_piston_rms_nm);
  sp["tt_jitter_wf_mas"] = spread_json(mv.tt_jitter_wf_mas);
  sp["wavefront_rms_nm"] = spread_json(mv.wavefront_rms_nm);
  const sim::SeedRun& worst = mv.runs[static_cast<std::size_t>(mv.worst)];
  out.record = record;
  out.record["n_seeds"] = options.n_seeds;
  out.record["seeds"] = rows;
  out.record["spread"] = sp;
  out.record["worst_atmosphere_seed"] = worst.atmosphere_seed;
  out.record["worst_noise_seed"] = worst.noise_seed;
  out.sheet = worst.result;
  out.sheet.passed = mv.passed;
  out.sheet.failures = mv.failures;
  if (!out_dir.empty()) io::write_summary(out_dir, out.sheet, out.record);
  return out;
}

}  // namespace srtc::pipeline
