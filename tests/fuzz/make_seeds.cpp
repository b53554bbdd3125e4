// srtc_fuzz_seeds OUT: writes the binary seed corpora of the fuzz targets with the srtc writers
// themselves (small valid files of every kind a reader accepts), so that no binary file is
// committed and the seeds follow the current file formats:
//   OUT/fits/  image.fits (float64 2-D), image32.fits (float32), cm.fits (+ cm_m2c.fits: a FITS
//              CM with its VALIDSUB / REFSIG extensions), table.fits (binary table)
//   OUT/cube/  cube.fits (float64, 3 frames), cube32.fits (float32)
//   OUT/hdf5/  calibration.h5 (calibration with extras), cm.h5 (an HDF5 CM)
// tools/ci_extra.sh runs it before fuzzing; tests/fuzz/corpus/<target> holds the text seeds.
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "fuzz_common.hpp"
#include "srtc/core/error.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/provenance.hpp"

int main(int argc, char** argv) {
  namespace fs = std::filesystem;
  using namespace srtc;
  if (argc != 2) {
    std::fprintf(stderr, "usage: srtc_fuzz_seeds OUT\n");
    return 2;
  }
  const fs::path out = argv[1];
  try {
    for (const char* d : {"fits", "cube", "hdf5"}) fs::create_directories(out / d);
    const cm::Calibration cal = fuzz::tiny_calibration();
    const io::Provenance prov = io::make_provenance(cal.config_hash, {{"alpha", "0.1"}});
    io::FitsHeader header = io::provenance_header(prov);
    header.set("BUNIT", "m", "unit of the pixels");

    Eigen::MatrixXd image(3, 4);
    image << 0, 1, 1, 0, 1, 1, 1, 1, 0, 1, 1, 0;
    io::write_fits_image((out / "fits/image.fits").string(), image, header);
    io::write_fits_image((out / "fits/image32.fits").string(), Eigen::MatrixXf(image.cast<float>()), header);
    io::write_cm((out / "fits/cm.fits").string(), fuzz::tiny_cm(), cal.m2c, prov, fuzz::tiny_cm_contents());
    io::write_fits_table((out / "fits/table.fits").string(), "METRICS",
                         {{"strehl", "", Eigen::Vector3d(0.9, 0.8, 0.85)}, {"rms", "m", Eigen::Vector3d(1e-8, 2e-8, 3e-8)}},
                         header);

    std::vector<Eigen::ArrayXXd> frames;
    for (int k = 0; k < 3; ++k) frames.push_back(Eigen::ArrayXXd::Constant(4, 4, 1e-8 * k) + Eigen::ArrayXXd(image.topRows(1).replicate(4, 1).array()) * 1e-9);
    io::write_fits_cube((out / "cube/cube.fits").string(), frames, header);
    io::write_fits_cube((out / "cube/cube32.fits").string(), frames, header, io::FitsPixel::kFloat32);

    io::write_calibration((out / "hdf5").string(), cal, prov, fuzz::tiny_extras());
    io::write_cm((out / "hdf5/cm.h5").string(), fuzz::tiny_cm(), cal.m2c, prov, fuzz::tiny_cm_contents());
  } catch (const srtc::Error& e) {
    std::fprintf(stderr, "srtc_fuzz_seeds: %s\n", e.what());
    return 1;
  }
  return 0;
}
