#pragma once
// FITS images and cubes (cfitsio stays in src/io/fits.cpp).
//
// Axis order (DESIGN.md section 1): an R x C matrix is an image with NAXIS1 = C (fastest axis,
// columns) and NAXIS2 = R, so astropy reads it as shape (R, C) with data[i, j] == M(i, j); a map
// map(iy, ix) therefore has NAXIS1 = x. A cube of frames (R x C each) has NAXIS3 = frames.
// Pixels are float64 (BITPIX -64) or float32 (BITPIX -32); reading accepts any BITPIX (BSCALE
// and BZERO applied) and reports the stored BITPIX.
//
// Writes are atomic (atomic_file.hpp: a temporary renamed on success; every cfitsio status is
// checked, the flush and the close included) and every HDU carries DATASUM and CHECKSUM (the FITS
// checksum convention). Reading verifies them: a wrong sum is an IoError naming the file and the
// HDU; an HDU without them (an older srtc, a foreign file) is read as before. Errors are IoError
// naming the file: missing, not FITS, truncated, wrong dimensionality ("expected a 2-D image, got
// NAXIS = 3"), corrupt (checksum).
// Paths are used literally (cfitsio's extended file-name syntax such as "file.fits[1]" is off).
#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <memory>
#include <string>
#include <variant>
#include <vector>

#include "srtc/io/provenance.hpp"

namespace srtc::io {

struct FitsKeyword {
  std::string key;  ///< Up to 8 characters for standard keywords; longer names use HIERARCH.
  std::variant<std::string, double, std::int64_t, bool> value;
  std::string comment;
};

/// Ordered list of header keywords (structural ones such as BITPIX/NAXISn are not included).
struct FitsHeader {
  std::vector<FitsKeyword> keywords;

  /// Appends, or replaces the value of an existing key (case-insensitive, as in FITS).
  FitsHeader& set(const std::string& key, const std::string& value, const std::string& comment = "");
  FitsHeader& set(const std::string& key, const char* value, const std::string& comment = "") {
    return set(key, std::string(value), comment);
  }
  FitsHeader& set(const std::string& key, double value, const std::string& comment = "");
  FitsHeader& set(const std::string& key, int value, const std::string& comment = "") {
    return set(key, static_cast<std::int64_t>(value), comment);
  }
  FitsHeader& set(const std::string& key, std::int64_t value, const std::string& comment = "");
  FitsHeader& set(const std::string& key, bool value, const std::string& comment = "");

  const FitsKeyword* find(const std::string& key) const;
  bool has(const std::string& key) const { return find(key) != nullptr; }
  /// Typed access; IoError when missing or of another type (integers convert to double).
  std::string get_string(const std::string& key) const;
  double get_double(const std::string& key) const;
  std::int64_t get_int(const std::string& key) const;
  bool get_bool(const std::string& key) const;
  std::optional<double> find_double(const std::string& key) const;
  std::optional<std::string> find_string(const std::string& key) const;
};

/// Provenance as keywords SRTCVERS, GITREV, DATE, CFGHASH and HIERARCH SRTC OPT <key> per option.
FitsHeader provenance_header(const Provenance& provenance);
/// Provenance from a header (fields empty where keywords are missing). FITS keywords are upper
/// case, so option keys come back in lower case (srtc option keys are snake_case).
Provenance provenance_from_header(const FitsHeader& header);

enum class FitsPixel { kFloat32, kFloat64 };

struct FitsImage {
  Eigen::MatrixXd data;  ///< NAXIS2 rows x NAXIS1 columns.
  FitsHeader header;
  int bitpix = 0;        ///< Stored BITPIX (-64, -32, 16, ...).
};

struct FitsCube {
  std::vector<Eigen::ArrayXXd> frames;  ///< NAXIS3 frames of NAXIS2 x NAXIS1.
  FitsHeader header;
  int bitpix = 0;
};

/// Writes a float64 image (NAXIS1 = cols, NAXIS2 = rows).
void write_fits_image(const std::string& path, const Eigen::MatrixXd& data, const FitsHeader& header = {});
/// Writes a float32 image.
void write_fits_image(const std::string& path, const Eigen::MatrixXf& data, const FitsHeader& header = {});
/// Reads the primary HDU, which must be a 2-D image.
FitsImage read_fits_image(const std::string& path);
/// read_fits_image for a matrix (a CM, an m2c): the pixels must be floating point, BITPIX -32
/// or -64; an integer BITPIX (8, 16, 32, 64: quantised or scaled values) is an IoError naming the
/// file and the BITPIX.
FitsImage read_fits_matrix(const std::string& path);

/// An image extension (XTENSION = 'IMAGE') written after the primary HDU, named by EXTNAME.
struct FitsImageExtension {
  std::string extname;                   ///< EXTNAME (required, unique in the file).
  Eigen::MatrixXd data;                  ///< NAXIS2 rows x NAXIS1 columns.
  FitsPixel pixel = FitsPixel::kFloat64; ///< Stored BITPIX -64 or -32.
  FitsHeader header;                     ///< Extra keywords of the extension (BUNIT, ...).
};
/// Writes a float32 primary image followed by image extensions, in one atomic write.
void write_fits_image(const std::string& path, const Eigen::MatrixXf& data, const FitsHeader& header,
                      const std::vector<FitsImageExtension>& extensions);
/// Reads the 2-D image extension named extname; IoError naming the file and EXTNAME when it is
/// missing or not a 2-D image.
FitsImage read_fits_extension(const std::string& path, const std::string& extname);

/// One column of a binary table: TTYPE = name, TUNIT = unit, TFORM = 1D (float64 per row).
struct FitsColumn {
  std::string name;
  std::string unit;
  Eigen::VectorXd values;
};
/// Writes an empty primary HDU carrying `header` and one binary-table extension (EXTNAME = extname)
/// with the columns (all of one length) and the same keywords; atomic.
void write_fits_table(const std::string& path, const std::string& extname, const std::vector<FitsColumn>& columns,
                      const FitsHeader& header = {});

/// Writes frames (all of one size) as a cube, NAXIS3 = frames.size().
void write_fits_cube(const std::string& path, const std::vector<Eigen::ArrayXXd>& frames, const FitsHeader& header = {},
                     FitsPixel pixel = FitsPixel::kFloat64);
/// Reads a 3-D primary HDU.
FitsCube read_fits_cube(const std::string& path);

/// Reads a 3-D image HDU (the first with data) frame by frame: one frame in memory at a time
/// (streaming analysis of cubes larger than memory). Throws IoError as read_fits_cube does.
class FitsCubeReader {
 public:
  explicit FitsCubeReader(const std::string& path);
  ~FitsCubeReader();
  FitsCubeReader(FitsCubeReader&&) noexcept;
  FitsCubeReader& operator=(FitsCubeReader&&) noexcept;
  long n_frames() const;  ///< NAXIS3
  long rows() const;      ///< NAXIS2
  long cols() const;      ///< NAXIS1
  /// Frame k (0 <= k < n_frames) into `frame` (resized to rows x cols); InvalidArgument out of range.
  void read(long k, Eigen::ArrayXXd& frame);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// One HDU, for inspect.
struct FitsHduInfo {
  int index = 0;                    ///< 0 = primary.
  std::string type;                 ///< "image", "ascii_table", "binary_table".
  std::string extname;
  int bitpix = 0;
  std::vector<std::int64_t> naxes;  ///< NAXIS1, NAXIS2, ... (FITS order; astropy's shape is reversed).
  FitsHeader header;
};
std::vector<FitsHduInfo> list_fits_hdus(const std::string& path);

/// True when the file starts with "SIMPLE  =".
bool is_fits_file(const std::string& path);

}  // namespace srtc::io
