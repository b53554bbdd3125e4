// libFuzzer target: the YAML configuration loader (io::parse_config, the text of `srtc config`).
// Expected outcomes: a Config whose resolved form round-trips (to_yaml -> parse_config gives the
// same config_hash), or an srtc::Error (ConfigError listing the problems). Anything else is a
// finding. Seeds: tests/fuzz/corpus/config (the examples and small variants).
#include <cstdio>
#include <cstdlib>
#include <string>

#include "srtc/core/error.hpp"
#include "srtc/io/config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  srtc::io::Config config;
  try {
    config = srtc::io::parse_config(text, "<fuzz>");
  } catch (const srtc::Error&) {
    return 0;  // refused: the expected outcome for most inputs
  }
  // Accepted: the resolved configuration must load again, to the same hash.
  const std::string hash = srtc::io::config_hash(config);
  const std::string yaml = srtc::io::to_yaml(config);
  std::string again;
  try {
    again = srtc::io::config_hash(srtc::io::parse_config(yaml, "<fuzz round trip>"));
  } catch (const srtc::Error& e) {
    std::fprintf(stderr, "accepted configuration does not reload from to_yaml: %s\n", e.what());
    std::abort();
  }
  if (again != hash) {
    std::fprintf(stderr, "config_hash changes on a to_yaml round trip: %s -> %s\n", hash.c_str(), again.c_str());
    std::abort();
  }
  (void)srtc::io::to_json(config);
  return 0;
}
