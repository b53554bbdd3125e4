#pragma once
// HDF5 files of matrices with provenance (the HDF5 C API stays in src/io/hdf5.cpp).
//
// Storage (DESIGN.md section 1): a matrix of R rows and C columns is stored row-major with
// dimensions (R, C), so h5py/numpy read it as shape (R, C) with a[i, j] == M(i, j). Dense
// datasets are float64 or float32 as written, chunked with a Fletcher-32 checksum (corrupted
// data is detected on read). Sparse matrices are groups in scipy's CSC layout:
//   name/data (float64, nnz), name/indices (int64, nnz, row indices), name/indptr (int64, C + 1)
// with attributes format = "csc" and shape = [R, C]:
//   scipy.sparse.csc_matrix((g["data"], g["indices"], g["indptr"]), shape=g.attrs["shape"]).
// Provenance is stored as root attributes srtc_version, git_revision, created_utc, config_hash
// and one "option.<key>" attribute per option.
//
// Writes are atomic (atomic_file.hpp): the writer fills a temporary "<path>.tmp.<pid>.<n>" and
// commit() renames it onto path. Every HDF5 result of the write side is checked (H5Dwrite,
// H5Dclose, H5Awrite, H5Fflush, H5Fclose): a full disk is an IoError naming the file, the dataset
// and the cause, the temporary is removed and a previous file at path is left byte-identical.
// Every failure is an IoError naming the file and the dataset (missing file, not HDF5,
// truncated or corrupt, missing dataset, wrong type "expected float64, got float32", wrong shape).
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "srtc/io/provenance.hpp"

namespace srtc::io {

/// One entry of an HDF5 file (inspect).
struct Hdf5DatasetInfo {
  std::string name;                 ///< Full path without the leading '/', e.g. "v2s" or "c2p".
  std::string kind;                 ///< "dense", "sparse" (CSC group) or "group".
  std::string type;                 ///< "float64", "float32", "int32", "int64", "string", ...
  std::vector<std::int64_t> shape;  ///< (R, C) as h5py reports it; sparse: the logical shape.
  std::int64_t nnz = -1;            ///< Sparse: stored non-zeros; -1 otherwise.
  std::vector<std::pair<std::string, std::string>> attributes;  ///< Attributes as text.
};

class Hdf5Writer {
 public:
  /// Creates the temporary "<path>.tmp.<pid>.<n>" (the folder of path must exist).
  explicit Hdf5Writer(const std::string& path);
  /// Without commit(): closes and removes the temporary file; path is left untouched.
  ~Hdf5Writer();
  Hdf5Writer(const Hdf5Writer&) = delete;
  Hdf5Writer& operator=(const Hdf5Writer&) = delete;

  /// Dense R x C matrices as (R, C) float64 / float32 datasets.
  void write(const std::string& name, const Eigen::MatrixXd& m);
  void write(const std::string& name, const Eigen::MatrixXf& m);
  /// Vectors as 1-D datasets.
  void write(const std::string& name, const Eigen::VectorXd& v);
  void write(const std::string& name, const Eigen::VectorXf& v);
  void write(const std::string& name, const Eigen::VectorXi& v);
  void write(const std::string& name, const std::vector<int>& v);
  /// Sparse R x C matrix as a CSC group (see the header comment).
  void write(const std::string& name, const Eigen::SparseMatrix<double>& m);

  /// Attributes on the root ("" or "/") or on a dataset/group written before.
  void set_attribute(const std::string& object, const std::string& key, const std::string& value);
  void set_attribute(const std::string& object, const std::string& key, const char* value) {
    set_attribute(object, key, std::string(value));
  }
  void set_attribute(const std::string& object, const std::string& key, double value);
  void set_attribute(const std::string& object, const std::string& key, std::int64_t value);
  /// Provenance as root attributes.
  void set_provenance(const Provenance& provenance);

  /// Closes the file and renames it onto path. No write is allowed afterwards.
  void commit();
  const std::string& path() const noexcept;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

class Hdf5Reader {
 public:
  /// Opens read-only; IoError for a missing file, a file that is not HDF5, or a truncated one.
  explicit Hdf5Reader(const std::string& path);
  ~Hdf5Reader();
  Hdf5Reader(const Hdf5Reader&) = delete;
  Hdf5Reader& operator=(const Hdf5Reader&) = delete;

  const std::string& path() const noexcept;
  /// True when a dataset or group of that name exists.
  bool has(const std::string& name) const;
  /// Every dataset and sparse group, depth first, with shape, type and attributes.
  std::vector<Hdf5DatasetInfo> list_datasets() const;

  /// Dense (R, C) float64 dataset -> R x C (IoError: missing, not float64, not 2-D).
  Eigen::MatrixXd read_matrix(const std::string& name) const;
  /// Dense (R, C) float32 dataset -> R x C.
  Eigen::MatrixXf read_matrix_f32(const std::string& name) const;
  /// 1-D float64 / float32 / integer datasets.
  Eigen::VectorXd read_vector(const std::string& name) const;
  Eigen::VectorXf read_vector_f32(const std::string& name) const;
  Eigen::VectorXi read_vector_int(const std::string& name) const;
  /// CSC group -> sparse matrix (IoError when the group is not a valid CSC matrix).
  Eigen::SparseMatrix<double> read_sparse(const std::string& name) const;

  /// Shape-checked reads: IoError "dataset v2s: expected shape (R, C), got (R', C')".
  Eigen::MatrixXd read_matrix(const std::string& name, Eigen::Index rows, Eigen::Index cols) const;
  Eigen::MatrixXf read_matrix_f32(const std::string& name, Eigen::Index rows, Eigen::Index cols) const;

  bool has_attribute(const std::string& object, const std::string& key) const;
  std::string string_attribute(const std::string& object, const std::string& key) const;
  double double_attribute(const std::string& object, const std::string& key) const;
  std::int64_t int_attribute(const std::string& object, const std::string& key) const;
  /// Every attribute of object ("" = root) as text.
  std::vector<std::pair<std::string, std::string>> attributes(const std::string& object) const;
  /// Provenance from the root attributes (IoError when srtc_version or config_hash is missing).
  Provenance provenance() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// True when the file starts with the HDF5 signature.
bool is_hdf5_file(const std::string& path);

}  // namespace srtc::io
