#pragma once
// The srtc configuration: one YAML file, one section per module's options struct. Every field
// has a documented default equal to the METIS baseline (DESIGN.md section 2). Loading reports
// every unknown key, wrong type and out-of-range value in one ConfigError and writes nothing.
//
// To add a section: add a member here and a line in Config::visit_fields; the options struct
// needs visit_fields() and validate() (see core/fields.hpp, core/problems.hpp).
#include <initializer_list>
#include <string>
#include <string_view>

#include "srtc/atmos/atmosphere.hpp"
#include "srtc/basis/kl_basis.hpp"
#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/control/ccs.hpp"
#include "srtc/control/controller.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/dm/m4.hpp"
#include "srtc/fitting/fitting.hpp"
#include "srtc/dm/virtual_dm.hpp"
#include "srtc/geometry/misregistration.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/reconstruction/mmse_reconstructor.hpp"
#include "srtc/sim/closed_loop.hpp"
#include "srtc/wfs/pyramid_options.hpp"

namespace srtc::io {

struct Config {
  std::string name = "metis";  ///< Name of the system, used in output folder names.
  geometry::PupilOptions pupil;
  wfs::PyramidOptions wfs;
  dm::VdmOptions vdm;
  dm::M4Options m4;
  geometry::Misregistration m4_misregistration;
  reconstruction::MmseOptions reconstruction;
  basis::KlOptions basis;
  calibration::ImOptions calibration;
  fitting::FittingOptions fitting;
  sim::SimOptions validation;
  atmos::AtmosphereOptions atmosphere;
  control::ControllerOptions controller;
  control::CcsOptions ccs;

  template <class V>
  void visit_fields(V& v) {
    v.field("name", name, "Name of the system (used in output folder names).");
    v.section("pupil", pupil, "ELT pupil geometry.");
    v.section("wfs", wfs, "Pyramid wavefront sensor.");
    v.section("vdm", vdm, "Virtual Fried DM used for reconstruction.");
    v.section("m4", m4, "ELT M4 adaptive mirror.");
    v.section("m4_misregistration", m4_misregistration, "M4 mis-registration relative to the PWFS grid.");
    v.section("reconstruction", reconstruction, "MMSE reconstructor on the virtual DM (step i).");
    v.section("basis", basis, "Force-aware KL modal basis of M4.");
    v.section("calibration", calibration, "Synthetic interaction matrix of the virtual DM.");
    v.section("fitting", fitting, "Regularised fit of the VDM wavefront onto the M4 modes (step ii).");
    v.section("validation", validation, "Closed-loop validation of a CM (srtc validate).");
    v.section("atmosphere", atmosphere, "Turbulence of the validation loop (ESO-258292 profiles, frozen flow).");
    v.section("controller", controller, "Modal PI controller of the validation loop (gains, leakage, delay).");
    v.section("ccs", ccs, "CCS saturation management of M4 (gap, speed, force limits).");
  }
  /// Checks every section; adds one Problem per violated rule.
  void validate(Problems& problems) const;
};

/// Parses YAML text; throws ConfigError listing every problem (unknown keys, types, ranges).
Config parse_config(const std::string& yaml_text, const std::string& source_name = "<string>");
/// Reads a YAML file (IoError if unreadable, ConfigError if invalid).
Config load_config(const std::string& path);
/// The fully resolved configuration (every field, defaults included) as YAML.
std::string to_yaml(const Config& config);
/// The configuration as JSON.
std::string to_json(const Config& config);
/// Stable hash (16 hex digits) of the normalised configuration: independent of key order,
/// comments and formatting, and of fields that do not change any computed matrix ("name").
std::string config_hash(const Config& config);
/// Hash (16 hex digits) of the named top-level sections only, in the order given, for caches
/// keyed by what affects a stage: section_hash(c, {"pupil", "wfs", "vdm"}) for the IM.
/// Throws InvalidArgument for a name that is not a section of Config.
std::string section_hash(const Config& config, std::initializer_list<std::string_view> sections);
/// The canonical text hashed by config_hash: one "key.path = value" line per field, in the
/// order of visit_fields, doubles in shortest round-trip form, "name" excluded.
std::string canonical_text(const Config& config);
/// Markdown table of every key, its type, default and documentation (for the README).
std::string config_reference_markdown();
/// A commented YAML template for a new system (`srtc config --template`): every section and key
/// with its default, one comment line per key (description with units, type). Loaded unchanged
/// it is the default configuration (same config_hash as Config{}).
std::string config_template_yaml();

}  // namespace srtc::io
