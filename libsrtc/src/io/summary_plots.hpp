#pragma once
// Private: the plots of the validation summary sheet (through io/plot.hpp) and the fragment
// numbering shared by summary.txt, summary.json and the plots.
#include <string>
#include <vector>

#include "srtc/sim/validation.hpp"

namespace srtc::io {

/// One fragment of the metrics as the sheet shows it.
struct SheetFragment {
  int index = 0;     ///< Index into metrics.fragments (AOSAT's raster order, 0-based).
  int petal = 0;     ///< Petal label (petals.fits; fragment_petal), 0 when unknown.
  std::string name;  ///< "petal P" (or "fragment k", 1-based, when the petal is unknown).
};
/// The fragments in sheet order: by petal label (as petals.fits and petal_piston_nm_t), then by
/// index; without petal labels (srtc analyze) in the metrics' order, named "fragment k".
std::vector<SheetFragment> sheet_fragments(const sim::ValidationResult& result);

/// Writes the plots of the summary sheet into dir (psf.png, residual_map.png,
/// residual_mean_map.png, strehl.png, tiptilt.png, petal_piston.png, modal_variance.png,
/// tvc.png, zernike.png, fragments.png, sheet.png, sheet.pdf); plots without data are skipped.
/// `title` heads the one-page sheet (configuration, CM); with verdict false (srtc analyze: no
/// thresholds) the sheet states no verdict. Returns the paths written.
std::vector<std::string> write_summary_plots(const std::string& dir, const sim::ValidationResult& result,
                                             const std::string& title = "srtc validation", bool verdict = true);

}  // namespace srtc::io
