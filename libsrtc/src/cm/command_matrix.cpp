// Command-matrix kinds and provenance checks (srtc/cm/command_matrix.hpp).
#include "srtc/cm/command_matrix.hpp"

#include "srtc/core/error.hpp"
#include "srtc/core/fields.hpp"

namespace srtc::cm {
namespace {
constexpr EnumName<CmKind> kKindNames[] = {{CmKind::kModal, "modal"}, {CmKind::kZonal, "zonal"}};
}

std::string_view to_string(CmKind kind) { return enum_to_string(kind, kKindNames); }
bool parse(std::string_view text, CmKind& kind) { return enum_parse(text, kind, kKindNames); }
std::vector<std::string_view> enum_names(CmKind) { return enum_names_of(kKindNames); }

void check_provenance(const std::string& what, const std::string& expected_hash, const std::string& got_hash) {
  if (expected_hash != got_hash)
    throw ConfigError(what + " was computed for configuration hash '" + got_hash + "', this configuration has '" +
                      expected_hash + "' (hint: recompute it with `srtc calibrate` for this configuration)");
}

}  // namespace srtc::cm
