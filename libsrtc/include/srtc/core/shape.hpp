#pragma once
// The one size check behind srtc's dimension errors. Every message reads
//   WHAT: expected R x C[NOTE], got r x c[ (HINT)]
// (expected_got's form), e.g. "calibration v2p: expected 1600 x 357 (N_pix x n_vdm of s2v), got
// 1600 x 356"; vectors: "WHAT: expected N[NOTE], got n". E is the error type: DimensionMismatch
// for arguments of a function, IoError for the contents of a file.
#include <string>

#include "srtc/core/error.hpp"

namespace srtc {

/// "R x C": the spelling of a matrix shape in messages.
inline std::string shape_text(long long rows, long long cols) { return std::to_string(rows) + " x " + std::to_string(cols); }

/// Throws E(expected_got(what, shape_text(expected_rows, expected_cols) + expected_note,
/// shape_text(rows, cols), hint)) unless rows == expected_rows and cols == expected_cols.
template <class E = DimensionMismatch>
void check_shape(const std::string& what, long long rows, long long cols, long long expected_rows, long long expected_cols,
                 const std::string& expected_note = "", const std::string& hint = "") {
  if (rows != expected_rows || cols != expected_cols)
    throw E(expected_got(what, shape_text(expected_rows, expected_cols) + expected_note, shape_text(rows, cols), hint));
}

/// The same for a length: "WHAT: expected N[NOTE], got n[ (HINT)]".
template <class E = DimensionMismatch>
void check_size(const std::string& what, long long size, long long expected, const std::string& expected_note = "",
                const std::string& hint = "") {
  if (size != expected) throw E(expected_got(what, std::to_string(expected) + expected_note, std::to_string(size), hint));
}

}  // namespace srtc
