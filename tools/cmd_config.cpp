// `srtc config CONFIG [--json] [--out FILE]`: validates a configuration and prints it fully
// resolved (every key, defaults included) as YAML, or JSON with --json. A broken file lists every
// problem and exits 3 (kExitConfig); a missing file exits 5 (kExitIo). `srtc config --reference`
// prints the Markdown reference of every key (type, default, description); `srtc config --template`
// a commented YAML template for a new system (every section and key at its default, with units),
// which loads back as the default configuration. With --json, one JSON document on stdout: the
// configuration, or {"reference": text} / {"template": text}.
#include <filesystem>
#include <iostream>

#include "cli_common.hpp"
#include "srtc/core/error.hpp"
#include "srtc/io/atomic_file.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/json.hpp"

namespace {

struct ConfigArgs {
  std::string config_path;
  std::string out;
  bool reference = false;
  bool template_yaml = false;
};

int run_config(const ConfigArgs& args, const srtc::cli::GlobalOptions& global) {
  if (args.reference || args.template_yaml) {
    if (!args.config_path.empty() || !args.out.empty())
      throw srtc::InvalidArgument(std::string(args.reference ? "--reference" : "--template") +
                                  ": takes no CONFIG or --out (redirect stdout to a file)");
    const std::string text = args.reference ? srtc::io::config_reference_markdown() : srtc::io::config_template_yaml();
    if (global.json)
      std::cout << srtc::io::json_text(srtc::io::Json{{args.reference ? "reference" : "template", text}}) << "\n";
    else
      std::cout << text;
    return srtc::cli::kExitOk;
  }
  if (args.config_path.empty())
    throw srtc::InvalidArgument("srtc config: a CONFIG file is required (or --reference, or --template for a new system)");
  // Load and validate first: nothing is written for a broken configuration.
  const srtc::io::Config config = srtc::io::load_config(args.config_path);
  // The file's format follows its extension, stdout's the --json flag.
  if (!args.out.empty()) {
    const bool json_file = std::filesystem::path(args.out).extension() == ".json";
    const auto parent = std::filesystem::path(args.out).parent_path();
    if (!parent.empty()) srtc::io::create_directories(parent.string());
    srtc::io::write_text_file(args.out, json_file ? srtc::io::to_json(config) : srtc::io::to_yaml(config));
    std::cerr << "srtc config: wrote " << args.out << " (config_hash " << srtc::io::config_hash(config) << ")\n";
  }
  if (args.out.empty() || global.json) std::cout << (global.json ? srtc::io::to_json(config) : srtc::io::to_yaml(config));
  return srtc::cli::kExitOk;
}

srtc::cli::Registrar reg([](CLI::App& app, srtc::cli::GlobalOptions& global) {
  auto args = std::make_shared<ConfigArgs>();
  auto* cmd = app.add_subcommand("config", "Validate a configuration and print it fully resolved (YAML, or JSON with --json)");
  cmd->add_option("CONFIG", args->config_path, "YAML configuration file");
  cmd->add_option("--out", args->out, "Also write the resolved configuration to FILE (.json: JSON, else YAML)");
  cmd->add_flag("--reference", args->reference, "Print the Markdown reference of every configuration key");
  cmd->add_flag("--template", args->template_yaml,
                "Print a commented YAML template for a new system (every section and key at its default, with units)");
  cmd->callback([args, &global] { srtc::cli::run_guarded(global, [&] { return run_config(*args, global); }); });
});

}  // namespace
