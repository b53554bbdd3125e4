// `srtc completion bash` (hidden): prints the bash completion script of this very CLI, built from
// its subcommands and options (cli_common.hpp, bash_completion), so it cannot drift from them.
// Enable with `source <(srtc completion bash)`; `cmake --install` puts it where bash-completion
// finds it (share/bash-completion/completions/srtc).
#include <iostream>
#include <memory>

#include "cli_common.hpp"
#include "srtc/io/json.hpp"

namespace {
srtc::cli::Registrar reg([](CLI::App& app, srtc::cli::GlobalOptions& global) {
  auto shell = std::make_shared<std::string>();
  auto* cmd = app.add_subcommand("completion", "Print the shell completion script (bash)");
  cmd->group("");  // hidden from `srtc --help`
  cmd->add_option("shell", *shell, "Shell")->required()->check(CLI::IsMember({"bash"}));
  cmd->callback([shell, &global, &app] {
    srtc::cli::run_guarded(global, [&] {
      const std::string script = srtc::cli::bash_completion(app);
      if (global.json)
        std::cout << srtc::io::json_text(srtc::io::Json{{"shell", *shell}, {"script", script}}) << "\n";
      else
        std::cout << script;
      return srtc::cli::kExitOk;
    });
  });
});
}  // namespace
