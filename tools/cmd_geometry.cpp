// `srtc geometry CONFIG [--json] [--out DIR]`: the ELT pupil, PWFS grid, virtual DM and M4 of a
// configuration, as a report (text or JSON) and, with --out, maps as FITS (and PNG when the io
// module provides srtc/io/plot.hpp). README text: libsrtc/doc/readme/geometry.md.
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <memory>
#include <optional>
#include <sstream>

#include "cli_common.hpp"
#include "srtc/core/error.hpp"
#include "srtc/dm/m4.hpp"
#include "srtc/dm/virtual_dm.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/atomic_file.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/json.hpp"
#include "srtc/io/m4_files.hpp"
#include "srtc/io/plot.hpp"
#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace srtc::cli {
namespace {

struct GeometryArgs {
  std::string config_path;
  std::string out_dir;
};

/// Pixels per M4 pitch in the actuator map written with --out.
constexpr int kM4MapPixelsPerPitch = 4;
/// What a geometry map shows: its title, the quantity of its values (the colour bar's label) and
/// their FITS BUNIT ('1' a dimensionless fraction; empty: labels, no BUNIT).
struct MapMeaning {
  std::string title, colour_label, bunit;
};

// One map as FITS and PNG. The map is map(iy, ix) on a grid of square pixels of pixel_m centred on
// the optical axis (pixel centres at (i - (n - 1) / 2) pixel_m, as geometry::SquareGrid), so both
// files carry metric axes: the FITS header a linear world coordinate per axis (CTYPEi 'X'/'Y',
// CUNITi 'm', CRPIXi the centre of the grid, CRVALi 0, CDELTi the pixel) beside PIXSIZE, and the
// PNG axes in metres with a colour bar naming the quantity.
void write_map(const std::filesystem::path& dir, const std::string& name, const Eigen::MatrixXd& map, io::FitsHeader header,
               double pixel_m, const MapMeaning& meaning) {
  header.set("PIXSIZE", pixel_m, "pixel size [m in the pupil]");
  header.set("MAPNAME", name, "srtc geometry map");
  const char* axis[2] = {"X", "Y"};
  const Eigen::Index n[2] = {map.cols(), map.rows()};
  for (int i = 0; i < 2; ++i) {
    const std::string k = std::to_string(i + 1);
    header.set("CTYPE" + k, std::string(axis[i]), std::string(axis[i]) + " in the pupil (M1) frame");
    header.set("CUNIT" + k, std::string("m"), "unit of CRVAL and CDELT");
    header.set("CRPIX" + k, 0.5 * double(n[i] + 1), "reference pixel: the optical axis (1-based)");
    header.set("CRVAL" + k, 0.0, "coordinate at CRPIX [m]");
    header.set("CDELT" + k, pixel_m, "pixel size [m]");
  }
  if (!meaning.bunit.empty()) header.set("BUNIT", meaning.bunit, "unit of the values");
  header.set("MAPQUANT", meaning.colour_label, "quantity of the values");
  io::write_fits_image((dir / (name + ".fits")).string(), map, header);
  io::MapPanel panel;
  panel.map = map.array();
  panel.title = meaning.title;
  panel.xlabel = "x [m]";
  panel.ylabel = "y [m]";
  panel.colour_label = meaning.colour_label;
  panel.x_max = 0.5 * double(map.cols()) * pixel_m;
  panel.x_min = -panel.x_max;
  panel.y_max = 0.5 * double(map.rows()) * pixel_m;
  panel.y_min = -panel.y_max;
  io::write_plot((dir / (name + ".png")).string(), panel);
}

int run_geometry(const GeometryArgs& args, const GlobalOptions& global) {
  const io::Config cfg = io::load_config(args.config_path);
  const std::string hash = io::config_hash(cfg);
  const geometry::ElPupil pupil(cfg.pupil);
  const geometry::WfsGrid wfs(cfg.wfs.grid);
  const geometry::SquareGrid grid = wfs.pupil_grid();
  const geometry::Map pupil_map = pupil.sample(grid);
  // The valid subapertures and VDM actuators are those the interaction matrix uses: the PWFS
  // model's thresholded pupil images and the VDM overlap, both on the calibration pupil
  // (calibration.pupil: the envelope by default). The plain illumination count on the actual
  // pupil is reported beside them.
  const geometry::Map cal_pupil = calibration::calibration_pupil(cfg.pupil, wfs, cfg.calibration);
  const wfs::PyramidWfs pwfs(cal_pupil, cfg.wfs);
  const auto valid = pwfs.valid_subapertures();
  const int n_valid_illumination = static_cast<int>(wfs.valid_subapertures(pupil_map).count());
  const dm::VirtualDm vdm(wfs, cal_pupil, cfg.vdm);
  const dm::M4 m4 = io::load_m4(cfg.m4, std::filesystem::path(args.config_path).parent_path().string());
  const int n_valid_sub = pwfs.n_valid_subapertures();
  const int n_signals = pwfs.n_signals();
  const double r_out_m4 = m4.positions_m().rowwise().norm().maxCoeff();
  const double sampled_area = pupil_map.sum() * grid.pixel_m * grid.pixel_m;

  if (!args.out_dir.empty()) {
    const std::filesystem::path dir(args.out_dir);
    std::filesystem::create_directories(dir);
    const io::FitsHeader prov = io::provenance_header(io::make_provenance(hash));
    io::CommitGroup maps;  // all maps or none: a failed write leaves every previous map
    write_map(dir, "pupil", pupil_map.matrix(), prov, grid.pixel_m,
              {"ELT pupil transmission", "transmission", "1"});
    write_map(dir, "pupil_envelope", pupil.sample_envelope(grid).matrix(), prov, grid.pixel_m,
              {"Pupil envelope (calibration pupil without gaps and spiders)", "transmission", "1"});
    write_map(dir, "petals", pupil.petal_labels(grid).cast<double>().matrix(), prov, grid.pixel_m,
              {"Petal labels", "petal (0 outside, 1-6)", ""});
    write_map(dir, "valid_subapertures", valid.cast<double>().matrix(), prov, wfs.subaperture_m(),
              {"Valid subapertures", "1 valid, 0 not", ""});
    // VDM: 2 = valid, 1 = rejected by the overlap threshold, on the (n+1)^2 actuator grid.
    Eigen::MatrixXd vmap = Eigen::MatrixXd::Ones(vdm.n_side(), vdm.n_side());
    for (int j = 0; j < vdm.n_valid(); ++j) vmap(vdm.grid_position(j).y(), vdm.grid_position(j).x()) = 2.0;
    write_map(dir, "vdm_actuators", vmap, prov, wfs.subaperture_m(),
              {"VDM actuators", "2 valid, 1 rejected", ""});
    write_map(dir, "m4_actuators", dm::actuator_disc_map(m4, kM4MapPixelsPerPitch).map, prov, m4.pitch_m() / kM4MapPixelsPerPitch,
              {"M4 actuators", "1 + petal (0: none)", ""});
    Eigen::MatrixXd pos(m4.n_actuators(), 2);
    pos = m4.positions_m();
    io::FitsHeader ph = prov;
    ph.set("BUNIT", "m", "actuator x, y on M1 (M4 frame)");
    io::write_fits_image((dir / "m4_positions.fits").string(), pos, ph);
    maps.commit();
  }

  if (global.json) {
    io::Json j = io::Json::object();
    j["config"] = args.config_path;
    j["config_hash"] = hash;
    io::Json p = io::Json::object();
    p["n_segments"] = pupil.n_segments();
    p["n_petals"] = pupil.n_petals();
    p["area_m2"] = pupil.area_m2();
    p["sampled_area_m2"] = sampled_area;
    p["petal_areas_m2"] = io::Json(pupil.petal_areas_m2());
    p["outer_diameter_m"] = pupil.outer_diameter_m();
    p["central_obstruction_m"] = pupil.central_obstruction_diameter_m();
    p["nominal_diameter_m"] = cfg.pupil.nominal_diameter_m;
    p["segment_pitch_m"] = cfg.pupil.segment_pitch_m;
    p["rotation_deg"] = cfg.pupil.rotation_deg;
    io::Json w = io::Json::object();
    w["n_subapertures"] = wfs.n_subapertures();
    w["grid_span_m"] = cfg.wfs.grid.grid_span_m;
    w["subaperture_m"] = wfs.subaperture_m();
    w["valid_subaperture_threshold"] = cfg.wfs.grid.valid_subaperture_threshold;
    w["n_valid_subapertures"] = n_valid_sub;
    w["n_slopes"] = 2 * n_valid_sub;
    w["n_signals"] = n_signals;
    w["n_valid_subapertures_illumination"] = n_valid_illumination;
    w["calibration_pupil"] = std::string(to_string(cfg.calibration.pupil));
    w["fft_size"] = pwfs.layout().n_fft;
    w["n_modulation_points"] = pwfs.n_modulation_points();
    w["pupil_grid_pixels"] = grid.n;
    w["pupil_pixel_m"] = grid.pixel_m;
    io::Json v = io::Json::object();
    v["n_actuators"] = vdm.n_valid();
    v["n_actuators_total"] = vdm.n_actuators_total();
    v["valid_threshold"] = cfg.vdm.valid_threshold;
    io::Json m = io::Json::object();
    m["n_actuators"] = m4.n_actuators();
    m["n_petals"] = m4.n_petals();
    m["pitch_m"] = m4.pitch_m();
    m["outer_actuator_radius_m"] = r_out_m4;
    m["coupling"] = cfg.m4.coupling;
    m["plate_rigidity_n_m"] = m4.plate_rigidity_n_m();
    m["stiffness_nnz"] = static_cast<long long>(m4.stiffness_n_per_m().nonZeros());
    m["layout"] = m4.generated_layout() ? "generated" : "data";
    j["pupil"] = std::move(p);
    j["wfs"] = std::move(w);
    j["vdm"] = std::move(v);
    j["m4"] = std::move(m);
    if (!args.out_dir.empty()) j["out_dir"] = args.out_dir;
    std::cout << srtc::io::json_text(j, 2) << "\n";
  } else {
    std::ostringstream os;
    os << std::fixed << std::setprecision(3);
    os << "Configuration " << args.config_path << " (hash " << hash << ")\n"
       << "ELT pupil: " << pupil.n_segments() << " segments in " << pupil.n_petals() << " petals, area " << pupil.area_m2()
       << " m^2 (sampled " << sampled_area << "), outer diameter " << pupil.outer_diameter_m()
       << " m, central obstruction " << pupil.central_obstruction_diameter_m() << " m\n"
       << "PWFS: " << wfs.n_subapertures() << " x " << wfs.n_subapertures() << " subapertures of " << wfs.subaperture_m()
       << " m over " << cfg.wfs.grid.grid_span_m << " m; " << n_valid_sub << " valid in the PWFS model on the "
       << to_string(cfg.calibration.pupil) << " pupil (" << n_valid_illumination << " with illumination >= "
       << cfg.wfs.grid.valid_subaperture_threshold << " on the actual pupil), " << n_signals << " signals; pupil grid " << grid.n << " x "
       << grid.n << " px of " << grid.pixel_m << " m\n"
       << "Virtual DM: " << vdm.n_valid() << " valid of " << vdm.n_actuators_total() << " actuators (overlap >= "
       << cfg.vdm.valid_threshold << ")\n"
       << "M4: " << m4.n_actuators() << " actuators in " << m4.n_petals() << " petals, pitch " << m4.pitch_m()
       << " m, outer actuator radius " << r_out_m4 << " m, D_p " << m4.plate_rigidity_n_m() << " N m ("
       << (m4.generated_layout() ? "generated layout" : "layout from data") << ")\n";
    if (!args.out_dir.empty()) os << "Maps written to " << args.out_dir << "\n";
    std::cout << os.str();
  }
  return kExitOk;
}

Registrar reg([](CLI::App& app, GlobalOptions& global) {
  auto args = std::make_shared<GeometryArgs>();
  auto* cmd = app.add_subcommand("geometry", "Report the pupil, PWFS grid, virtual DM and M4 of a configuration");
  cmd->add_option("config", args->config_path, "Configuration file (YAML)")->required();
  cmd->add_option("--out", args->out_dir, "Write the pupil, valid-subaperture, VDM and M4 actuator maps (FITS) into DIR");
  cmd->callback([args, &global] { run_guarded(global, [&] { return run_geometry(*args, global); }); });
});

}  // namespace
}  // namespace srtc::cli
