// HDF5 reading and writing with the C API (kept out of the public header).
#include "srtc/io/hdf5.hpp"

#include <hdf5.h>

#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <type_traits>
#include <fstream>
#include <functional>
#include <mutex>

#include "srtc/core/error.hpp"
#include "srtc/io/atomic_file.hpp"
#include "srtc/io/json.hpp"
#include "srtc/linalg/blas.hpp"

namespace srtc::io {
namespace {

/// HDF5 prints its error stack on stderr by default; srtc reports errors itself.
/// H5dont_atexit: a file whose H5Fclose failed (a full disk) stays in HDF5's open list, and the
/// library's exit handler closing it again segfaults (HDF5 1.10: exit 139 after the error was
/// reported); without the handler the process exits with srtc's own exit code.
void silence_hdf5() {
  static std::once_flag once;
  std::call_once(once, [] {
    H5dont_atexit();
    H5open();
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  });
}

/// The innermost messages of the current HDF5 error stack ("truncated file: eof = 1024, ...").
std::string hdf5_error_text() {
  std::vector<std::string> messages;
  H5Ewalk2(
      H5E_DEFAULT, H5E_WALK_DOWNWARD,
      [](unsigned, const H5E_error2_t* err, void* data) -> herr_t {
        if (err->desc && *err->desc) static_cast<std::vector<std::string>*>(data)->push_back(err->desc);
        return 0;
      },
      &messages);
  H5Eclear2(H5E_DEFAULT);
  // The deepest entries name the cause; the outer ones repeat "unable to open file". A failed
  // system call's entry is long ("file write failed: time = ..., errno = 28, error message = 'No
  // space left on device', buf = 0x..."): keep its system message.
  std::string text;
  for (auto it = messages.rbegin(); it != messages.rend() && it - messages.rbegin() < 2; ++it) {
    std::string m = *it;
    const std::string key = "error message = '";
    const std::size_t at = m.find(key);
    if (at != std::string::npos) {
      const std::size_t end = m.find('\'', at + key.size());
      m = m.substr(0, m.find(':')) + ": " + m.substr(at + key.size(), end == std::string::npos ? end : end - at - key.size());
    }
    if (!text.empty()) text += "; ";
    text += m;
  }
  return text.empty() ? "HDF5 library error" : text;
}

/// Owns an HDF5 identifier.
class Hid {
 public:
  Hid() = default;
  Hid(hid_t id, herr_t (*close)(hid_t)) : id_(id), close_(close) {}
  Hid(Hid&& o) noexcept : id_(o.id_), close_(o.close_) { o.id_ = -1; }
  Hid& operator=(Hid&& o) noexcept {
    reset();
    id_ = o.id_;
    close_ = o.close_;
    o.id_ = -1;
    return *this;
  }
  ~Hid() { reset(); }
  void reset() {
    if (id_ >= 0 && close_) close_(id_);
    id_ = -1;
  }
  /// Closes now and returns the result (< 0: HDF5 failed, e.g. writing cached chunks on a full disk).
  herr_t close() {
    const herr_t r = id_ >= 0 && close_ ? close_(id_) : 0;
    id_ = -1;
    return r;
  }
  hid_t get() const { return id_; }
  bool ok() const { return id_ >= 0; }

 private:
  hid_t id_ = -1;
  herr_t (*close_)(hid_t) = nullptr;
};

std::string type_text(hid_t type) {
  const H5T_class_t cls = H5Tget_class(type);
  const std::size_t size = H5Tget_size(type);
  switch (cls) {
    case H5T_FLOAT: return size == 8 ? "float64" : size == 4 ? "float32" : size == 2 ? "float16" : "float" + std::to_string(8 * size);
    case H5T_INTEGER: return std::string(H5Tget_sign(type) == H5T_SGN_NONE ? "uint" : "int") + std::to_string(8 * size);
    case H5T_STRING: return "string";
    case H5T_COMPOUND: return "compound";
    case H5T_ENUM: return "enum";
    default: return "other";
  }
}

std::string shape_text(const std::vector<std::int64_t>& shape) {
  std::string s = "(";
  for (std::size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  if (shape.size() == 1) s += ",";
  return s + ")";
}

/// Chunk of a (rows, cols) dataset: whole rows, about kChunkElements elements.
constexpr hsize_t kChunkElements = hsize_t(1) << 18;  // 2 MiB of float64: small enough to cache, big enough to stream

Hid make_dcpl(const std::vector<hsize_t>& dims) {
  Hid dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose);
  hsize_t total = 1;
  for (const hsize_t d : dims) total *= d;
  if (total == 0) return dcpl;  // empty: contiguous, nothing to checksum
  std::vector<hsize_t> chunk = dims;
  if (dims.size() == 2) {
    chunk[1] = std::min(dims[1], kChunkElements);
    chunk[0] = std::clamp<hsize_t>(kChunkElements / chunk[1], 1, dims[0]);
  } else {
    chunk[0] = std::min(dims[0], kChunkElements);
  }
  H5Pset_chunk(dcpl.get(), static_cast<int>(chunk.size()), chunk.data());
  H5Pset_fletcher32(dcpl.get());  // checksum per chunk: corruption is an error on read, not silent garbage
  return dcpl;
}

template <class T>
hid_t native_type() {
  if constexpr (std::is_same_v<T, double>) return H5T_NATIVE_DOUBLE;
  else if constexpr (std::is_same_v<T, float>) return H5T_NATIVE_FLOAT;
  else if constexpr (std::is_same_v<T, int>) return H5T_NATIVE_INT;
  else return H5T_NATIVE_INT64;
}
template <class T>
hid_t file_type() {
  if constexpr (std::is_same_v<T, double>) return H5T_IEEE_F64LE;
  else if constexpr (std::is_same_v<T, float>) return H5T_IEEE_F32LE;
  else if constexpr (std::is_same_v<T, int>) return H5T_STD_I32LE;
  else return H5T_STD_I64LE;
}

/// Writes attribute text of any numeric or string attribute.
std::string attribute_text(hid_t attr) {
  Hid type(H5Aget_type(attr), H5Tclose);
  Hid space(H5Aget_space(attr), H5Sclose);
  const hssize_t n = H5Sget_simple_extent_npoints(space.get());
  const H5T_class_t cls = H5Tget_class(type.get());
  if (cls == H5T_STRING) {
    if (n != 1) return "<" + std::to_string(n) + " strings>";
    if (H5Tis_variable_str(type.get()) > 0) {
      Hid mem(H5Tcopy(H5T_C_S1), H5Tclose);
      H5Tset_size(mem.get(), H5T_VARIABLE);
      H5Tset_cset(mem.get(), H5Tget_cset(type.get()));
      char* p = nullptr;
      if (H5Aread(attr, mem.get(), &p) < 0) return "<unreadable>";
      std::string s = p ? p : "";
      H5free_memory(p);
      return s;
    }
    const std::size_t size = H5Tget_size(type.get());
    std::string buf(size, '\0');
    Hid mem(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(mem.get(), size);
    if (H5Aread(attr, mem.get(), buf.data()) < 0) return "<unreadable>";
    buf.erase(std::find(buf.begin(), buf.end(), '\0'), buf.end());
    return buf;
  }
  if (cls == H5T_FLOAT || cls == H5T_INTEGER) {
    std::string s;
    if (cls == H5T_FLOAT) {
      std::vector<double> v(static_cast<std::size_t>(std::max<hssize_t>(n, 0)));
      if (H5Aread(attr, H5T_NATIVE_DOUBLE, v.data()) < 0) return "<unreadable>";
      for (std::size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + format_double(v[i]);
    } else {
      std::vector<long long> v(static_cast<std::size_t>(std::max<hssize_t>(n, 0)));
      if (H5Aread(attr, H5T_NATIVE_LLONG, v.data()) < 0) return "<unreadable>";
      for (std::size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + std::to_string(v[i]);
    }
    return H5Sget_simple_extent_type(space.get()) == H5S_SCALAR ? s : "[" + s + "]";
  }
  return "<" + type_text(type.get()) + ">";
}

std::vector<std::pair<std::string, std::string>> all_attributes(hid_t obj) {
  std::vector<std::pair<std::string, std::string>> out;
  hsize_t idx = 0;
  H5Aiterate2(
      obj, H5_INDEX_NAME, H5_ITER_INC, &idx,
      [](hid_t loc, const char* name, const H5A_info_t*, void* data) -> herr_t {
        Hid attr(H5Aopen(loc, name, H5P_DEFAULT), H5Aclose);
        auto* vec = static_cast<std::vector<std::pair<std::string, std::string>>*>(data);
        vec->emplace_back(name, attr.ok() ? attribute_text(attr.get()) : "<unreadable>");
        return 0;
      },
      &out);
  H5Eclear2(H5E_DEFAULT);
  return out;
}

std::string object_name(const std::string& object) { return object.empty() || object == "/" ? "." : object; }

constexpr const char* kOptionPrefix = "option.";

}  // namespace

bool is_hdf5_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char sig[8] = {};
  if (!in.read(sig, 8)) return false;
  static const char kSignature[8] = {'\x89', 'H', 'D', 'F', '\r', '\n', '\x1a', '\n'};
  return std::equal(sig, sig + 8, kSignature);
}

// ------------------------------------------------------------------------------------------------
// Writer

struct Hdf5Writer::Impl {
  explicit Impl(const std::string& path) : atomic(path) {}
  AtomicFile atomic;
  Hid file;

  std::string where(const std::string& name) const { return atomic.path() + ": dataset " + name; }
  /// The IoError of a failed HDF5 call on the file being written: names the file, the object and
  /// the cause (HDF5's message, or the injected ENOSPC); the temporary is removed.
  [[noreturn]] void fail(const std::string& what, bool injected) {
    const std::string cause = injected ? std::string(std::strerror(ENOSPC)) + " (SRTC_FAULT_INJECT)" : hdf5_error_text();
    H5Eclear2(H5E_DEFAULT);
    throw IoError(atomic.failure(what, cause));
  }
  /// Checks the result of an HDF5 write-side call at a fault-injection stage.
  void check(const char* stage, const std::string& what, const std::function<herr_t()>& call) {
    const bool injected = inject_fault(stage);
    if (injected || call() < 0) fail(what, injected);
  }
  void check_open(const std::string& name) const {
    if (!file.ok()) throw IoError(where(name) + ": the file was already committed");
  }
  /// Groups remember the creation order of their links, so inspect lists in writing order.
  static Hid ordered_gcpl() {
    Hid gcpl(H5Pcreate(H5P_GROUP_CREATE), H5Pclose);
    H5Pset_link_creation_order(gcpl.get(), H5P_CRT_ORDER_TRACKED | H5P_CRT_ORDER_INDEXED);
    return gcpl;
  }
  /// Creates the missing parent groups of name ("calibration/v2s" needs "calibration").
  void make_parents(const std::string& name) {
    for (std::size_t pos = name.find('/'); pos != std::string::npos; pos = name.find('/', pos + 1)) {
      const std::string parent = name.substr(0, pos);
      if (parent.empty()) continue;
      if (H5Lexists(file.get(), parent.c_str(), H5P_DEFAULT) > 0) continue;
      H5Eclear2(H5E_DEFAULT);
      Hid gcpl = ordered_gcpl();
      Hid g(H5Gcreate2(file.get(), parent.c_str(), H5P_DEFAULT, gcpl.get(), H5P_DEFAULT), H5Gclose);
      if (!g.ok()) fail("group " + parent + ": cannot create", false);
      check("write", "group " + parent + ": close", [&] { return g.close(); });
    }
  }

  /// Creates a dataset of the given file type and dims.
  Hid create(const std::string& name, hid_t ftype, const std::vector<hsize_t>& dims) {
    check_open(name);
    make_parents(name);
    if (H5Lexists(file.get(), name.c_str(), H5P_DEFAULT) > 0) throw IoError(where(name) + ": already written");
    H5Eclear2(H5E_DEFAULT);
    Hid space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose);
    Hid dcpl = make_dcpl(dims);
    Hid ds(H5Dcreate2(file.get(), name.c_str(), ftype, space.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT), H5Dclose);
    if (!ds.ok()) fail("dataset " + name + ": cannot create", false);
    return ds;
  }

  template <class T>
  void write_1d(const std::string& name, const T* data, std::size_t n) {
    Hid ds = create(name, file_type<T>(), {hsize_t(n)});
    if (n > 0)
      check("write", "dataset " + name + ": write", [&] {
        return H5Dwrite(ds.get(), native_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, data);
      });
    // Closing writes the cached chunks: on a full disk this is where the write fails.
    check("write", "dataset " + name + ": close", [&] { return ds.close(); });
  }

  /// R x C column-major -> (R, C) row-major on disk, in blocks of rows (one row-major copy of a
  /// block at a time, not of the whole matrix).
  template <class Scalar>
  void write_2d(const std::string& name, const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>& m) {
    const hsize_t rows = static_cast<hsize_t>(m.rows()), cols = static_cast<hsize_t>(m.cols());
    Hid ds = create(name, file_type<Scalar>(), {rows, cols});
    if (rows == 0 || cols == 0) {
      check("write", "dataset " + name + ": close", [&] { return ds.close(); });
      return;
    }
    Hid fspace(H5Dget_space(ds.get()), H5Sclose);
    const hsize_t block = std::clamp<hsize_t>(kChunkElements / cols, 1, rows);
    Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> buf;
    for (hsize_t r0 = 0; r0 < rows; r0 += block) {
      const hsize_t nr = std::min(block, rows - r0);
      buf = m.middleRows(static_cast<Eigen::Index>(r0), static_cast<Eigen::Index>(nr));
      const hsize_t start[2] = {r0, 0}, count[2] = {nr, cols};
      if (H5Sselect_hyperslab(fspace.get(), H5S_SELECT_SET, start, nullptr, count, nullptr) < 0)
        fail("dataset " + name + ": cannot select rows " + std::to_string(r0), false);
      Hid mspace(H5Screate_simple(2, count, nullptr), H5Sclose);
      check("write", "dataset " + name + ": write of rows " + std::to_string(r0) + ".." + std::to_string(r0 + nr - 1), [&] {
        return H5Dwrite(ds.get(), native_type<Scalar>(), mspace.get(), fspace.get(), H5P_DEFAULT, buf.data());
      });
    }
    check("write", "dataset " + name + ": close", [&] { return ds.close(); });
  }

  Hid open_object(const std::string& object) const {
    check_open(object);
    Hid obj(H5Oopen(file.get(), object_name(object).c_str(), H5P_DEFAULT), H5Oclose);
    if (!obj.ok()) throw IoError(atomic.path() + ": no object \"" + object + "\" to attach an attribute to (" + hdf5_error_text() + ")");
    return obj;
  }

  Hid new_attribute(hid_t obj, const std::string& key, hid_t type, hid_t space) const {
    if (H5Aexists(obj, key.c_str()) > 0) H5Adelete(obj, key.c_str());
    Hid attr(H5Acreate2(obj, key.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
    if (!attr.ok()) throw IoError(atomic.path() + ": cannot create attribute " + key + " (" + hdf5_error_text() + ")");
    return attr;
  }
  /// Writes an attribute's value and closes it, both checked.
  void write_attribute(Hid& attr, const std::string& key, hid_t mem_type, const void* value) {
    check("write", "attribute " + key + ": write", [&] { return H5Awrite(attr.get(), mem_type, value); });
    check("write", "attribute " + key + ": close", [&] { return attr.close(); });
  }

  void set_string(hid_t obj, const std::string& key, const std::string& value) {
    Hid type(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(type.get(), H5T_VARIABLE);  // h5py reads variable-length UTF-8 as str
    H5Tset_cset(type.get(), H5T_CSET_UTF8);
    Hid space(H5Screate(H5S_SCALAR), H5Sclose);
    Hid attr = new_attribute(obj, key, type.get(), space.get());
    const char* p = value.c_str();
    write_attribute(attr, key, type.get(), &p);
  }

  void set_int64s(hid_t obj, const std::string& key, const std::vector<std::int64_t>& v, bool scalar) {
    const hsize_t n = v.size();
    Hid space(scalar ? H5Screate(H5S_SCALAR) : H5Screate_simple(1, &n, nullptr), H5Sclose);
    Hid attr = new_attribute(obj, key, H5T_STD_I64LE, space.get());
    write_attribute(attr, key, H5T_NATIVE_INT64, v.data());
  }
};

Hdf5Writer::Hdf5Writer(const std::string& path) : impl_(std::make_unique<Impl>(path)) {
  silence_hdf5();
  Hid fcpl(H5Pcreate(H5P_FILE_CREATE), H5Pclose);
  // Remember creation order, so inspect lists datasets in the order they were written.
  H5Pset_link_creation_order(fcpl.get(), H5P_CRT_ORDER_TRACKED | H5P_CRT_ORDER_INDEXED);
  Hid fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
  // The 1.8 file format has checksummed metadata (superblock v2); h5py and HDF5 >= 1.8 read it.
  H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_LATEST);
  const bool injected = inject_fault("open");
  if (!injected)
    impl_->file = Hid(H5Fcreate(impl_->atomic.temp_path().c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get()), H5Fclose);
  if (!impl_->file.ok())
    impl_->fail("cannot create the temporary HDF5 file " + impl_->atomic.temp_path() +
                    " (the folder must exist and be writable)",
                injected);
}

Hdf5Writer::~Hdf5Writer() = default;  // Hid closes the file, AtomicFile removes the temporary

const std::string& Hdf5Writer::path() const noexcept { return impl_->atomic.path(); }

void Hdf5Writer::write(const std::string& name, const Eigen::MatrixXd& m) { impl_->write_2d(name, m); }
void Hdf5Writer::write(const std::string& name, const Eigen::MatrixXf& m) { impl_->write_2d(name, m); }
void Hdf5Writer::write(const std::string& name, const Eigen::VectorXd& v) {
  impl_->write_1d(name, v.data(), static_cast<std::size_t>(v.size()));
}
void Hdf5Writer::write(const std::string& name, const Eigen::VectorXf& v) {
  impl_->write_1d(name, v.data(), static_cast<std::size_t>(v.size()));
}
void Hdf5Writer::write(const std::string& name, const Eigen::VectorXi& v) {
  impl_->write_1d(name, v.data(), static_cast<std::size_t>(v.size()));
}
void Hdf5Writer::write(const std::string& name, const std::vector<int>& v) { impl_->write_1d(name, v.data(), v.size()); }

void Hdf5Writer::write(const std::string& name, const Eigen::SparseMatrix<double>& m_in) {
  impl_->check_open(name);
  Eigen::SparseMatrix<double> m = m_in;  // column-major = CSC
  m.makeCompressed();
  const Eigen::Index nnz = m.nonZeros();
  std::vector<std::int64_t> indices(static_cast<std::size_t>(nnz)), indptr(static_cast<std::size_t>(m.cols() + 1));
  for (Eigen::Index k = 0; k < nnz; ++k) indices[k] = m.innerIndexPtr()[k];
  for (Eigen::Index c = 0; c <= m.cols(); ++c) indptr[c] = m.outerIndexPtr()[c];
  impl_->make_parents(name);
  if (H5Lexists(impl_->file.get(), name.c_str(), H5P_DEFAULT) > 0) throw IoError(impl_->where(name) + ": already written");
  H5Eclear2(H5E_DEFAULT);
  Hid gcpl = Impl::ordered_gcpl();
  Hid group(H5Gcreate2(impl_->file.get(), name.c_str(), H5P_DEFAULT, gcpl.get(), H5P_DEFAULT), H5Gclose);
  if (!group.ok()) impl_->fail("sparse group " + name + ": cannot create", false);
  impl_->write_1d(name + "/data", m.valuePtr(), static_cast<std::size_t>(nnz));
  impl_->write_1d(name + "/indices", indices.data(), indices.size());
  impl_->write_1d(name + "/indptr", indptr.data(), indptr.size());
  impl_->set_string(group.get(), "format", "csc");
  impl_->set_int64s(group.get(), "shape", {m.rows(), m.cols()}, false);
  impl_->check("write", "sparse group " + name + ": close", [&] { return group.close(); });
}

void Hdf5Writer::set_attribute(const std::string& object, const std::string& key, const std::string& value) {
  Hid obj = impl_->open_object(object);
  impl_->set_string(obj.get(), key, value);
}

void Hdf5Writer::set_attribute(const std::string& object, const std::string& key, double value) {
  Hid obj = impl_->open_object(object);
  Hid space(H5Screate(H5S_SCALAR), H5Sclose);
  Hid attr = impl_->new_attribute(obj.get(), key, H5T_IEEE_F64LE, space.get());
  impl_->write_attribute(attr, key, H5T_NATIVE_DOUBLE, &value);
}

void Hdf5Writer::set_attribute(const std::string& object, const std::string& key, std::int64_t value) {
  Hid obj = impl_->open_object(object);
  impl_->set_int64s(obj.get(), key, {value}, true);
}

void Hdf5Writer::set_provenance(const Provenance& p) {
  set_attribute("", "srtc_version", p.srtc_version);
  set_attribute("", "git_revision", p.git_revision);
  set_attribute("", "created_utc", p.created_utc);
  set_attribute("", "config_hash", p.config_hash);
  for (const auto& [k, v] : p.options) set_attribute("", kOptionPrefix + k, v);
}

void Hdf5Writer::commit() {
  if (!impl_->file.ok()) throw IoError(path() + ": commit() called twice");
  // Every result checked: on a full disk the flush or the close is where HDF5 fails, and renaming
  // the temporary then would replace a good file by an empty shell.
  impl_->check("flush", "H5Fflush", [&] { return H5Fflush(impl_->file.get(), H5F_SCOPE_GLOBAL); });
  impl_->check("close", "H5Fclose", [&] { return impl_->file.close(); });
  impl_->atomic.commit();
}

// ------------------------------------------------------------------------------------------------
// Reader

struct Hdf5Reader::Impl {
  std::string path;
  Hid file;

  std::string where(const std::string& name) const { return path + ": dataset " + name; }

  Hid open_dataset(const std::string& name) const {
    if (H5Lexists(file.get(), name.c_str(), H5P_DEFAULT) <= 0) {
      H5Eclear2(H5E_DEFAULT);
      throw IoError(where(name) + ": not found (srtc inspect " + path + " lists the datasets)");
    }
    Hid ds(H5Dopen2(file.get(), name.c_str(), H5P_DEFAULT), H5Dclose);
    if (!ds.ok()) throw IoError(where(name) + ": not a dataset (" + hdf5_error_text() + ")");
    return ds;
  }

  std::vector<std::int64_t> dims(hid_t ds) const {
    Hid space(H5Dget_space(ds), H5Sclose);
    const int rank = H5Sget_simple_extent_ndims(space.get());
    std::vector<hsize_t> d(static_cast<std::size_t>(std::max(rank, 0)));
    H5Sget_simple_extent_dims(space.get(), d.data(), nullptr);
    return {d.begin(), d.end()};
  }

  /// Checks the stored type: exact float type, or any integer when want_integer.
  void check_type(const std::string& name, hid_t ds, const std::string& expected) const {
    Hid type(H5Dget_type(ds), H5Tclose);
    const std::string got = type_text(type.get());
    const bool integer_ok = expected == "integer" && H5Tget_class(type.get()) == H5T_INTEGER;
    if (got != expected && !integer_ok) throw IoError(expected_got("dataset " + name + " in " + path, expected, got));
  }

  /// Refuses a dataset whose declared size cannot be real before anything is allocated: more
  /// bytes than this machine's memory, or (stored without compression, as srtc writes) more than
  /// the file stores for it: unwritten chunks that HDF5 would silently return as fill values.
  void check_declared_size(const std::string& name, hid_t ds, const std::vector<std::int64_t>& d,
                           std::size_t value_bytes) const {
    long double values = 1;
    for (const std::int64_t n : d) values *= static_cast<long double>(n);
    if (values == 0) return;
    const long double bytes = values * static_cast<long double>(value_bytes);
    const long double memory = static_cast<long double>(::sysconf(_SC_PHYS_PAGES)) * ::sysconf(_SC_PAGESIZE);
    if (memory > 0 && bytes > memory)
      throw IoError(expected_got("dataset " + name + " in " + path, "a size this machine can hold (" +
                                     format_double(static_cast<double>(memory / 1e9)) + " GB of memory)",
                                 "shape " + shape_text(d) + ", " + format_double(static_cast<double>(bytes / 1e9)) + " GB",
                                 "the file is corrupt or not an srtc file"));
    Hid dcpl(H5Dget_create_plist(ds), H5Pclose);
    const int n_filters = dcpl.ok() ? H5Pget_nfilters(dcpl.get()) : 0;
    for (int i = 0; i < n_filters; ++i) {
      unsigned flags = 0;
      std::size_t n_values = 0;
      unsigned filter_config = 0;
      if (H5Pget_filter2(dcpl.get(), static_cast<unsigned>(i), &flags, &n_values, nullptr, 0, nullptr, &filter_config) !=
          H5Z_FILTER_FLETCHER32) {
        H5Eclear2(H5E_DEFAULT);
        return;  // compressed: the stored size says nothing about the data size
      }
    }
    const hsize_t stored = H5Dget_storage_size(ds);
    if (static_cast<long double>(stored) < bytes)
      throw IoError(expected_got("dataset " + name + " in " + path,
                                 format_double(static_cast<double>(bytes)) + " bytes stored for shape " + shape_text(d),
                                 std::to_string(stored) + " bytes", "the dataset was never completely written"));
  }

  /// A NaN or an Inf in a matrix is bad input: IoError naming the dataset and the first bad
  /// element (row, column) of the (rows, cols) dataset; row0 offsets a block of rows.
  template <class Scalar>
  void check_finite(const std::string& name, const Scalar* values, std::int64_t n, std::int64_t cols,
                    std::int64_t row0) const {
    if constexpr (std::is_floating_point_v<Scalar>) {
      for (std::int64_t k = 0; k < n; ++k)
        if (!std::isfinite(values[k])) {
          const std::string index = cols > 0 ? "(" + std::to_string(row0 + k / cols) + ", " + std::to_string(k % cols) + ")"
                                             : "[" + std::to_string(k) + "]";
          throw IoError(expected_got("dataset " + name + " in " + path, "finite values",
                                     format_double(static_cast<double>(values[k])) + " at " + index,
                                     "every matrix srtc reads must be finite; the file is corrupt or was made by a "
                                     "failed computation"));
        }
    }
  }

  void read_all(const std::string& name, hid_t ds, hid_t mem_type, void* buf) const {
    if (H5Dread(ds, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf) < 0)
      throw IoError(where(name) + ": cannot read, the file is truncated or corrupt (" + hdf5_error_text() + ")");
  }

  template <class Scalar>
  Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> read_2d(const std::string& name, const std::string& expected) const {
    Hid ds = open_dataset(name);
    check_type(name, ds.get(), expected);
    const auto d = dims(ds.get());
    if (d.size() != 2) throw IoError(expected_got("dataset " + name + " in " + path, "a 2-D dataset", shape_text(d)));
    const Eigen::Index rows = d[0], cols = d[1];
    check_declared_size(name, ds.get(), d, sizeof(Scalar));
    Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> out(rows, cols);
    if (out.size() == 0) return out;
    linalg::prefer_huge_pages(out.data(), sizeof(Scalar) * static_cast<std::size_t>(out.size()));
    // The file is row-major (C order): read blocks of whole rows (the writer's chunks) into a small
    // buffer and transpose each into the column-major result in cache-sized tiles, so that a
    // 300 MB IM is neither held twice nor transposed element by element across the whole matrix.
    const hsize_t block = std::clamp<hsize_t>(kChunkElements / static_cast<hsize_t>(cols), 1, static_cast<hsize_t>(rows));
    Hid fspace(H5Dget_space(ds.get()), H5Sclose);
    Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> buf;
    constexpr Eigen::Index kTile = 64;
    for (hsize_t r0 = 0; r0 < static_cast<hsize_t>(rows); r0 += block) {
      const hsize_t nr = std::min<hsize_t>(block, static_cast<hsize_t>(rows) - r0);
      buf.resize(static_cast<Eigen::Index>(nr), cols);
      const hsize_t start[2] = {r0, 0}, count[2] = {nr, static_cast<hsize_t>(cols)};
      if (H5Sselect_hyperslab(fspace.get(), H5S_SELECT_SET, start, nullptr, count, nullptr) < 0)
        throw IoError(where(name) + ": cannot select rows " + std::to_string(r0) + " (" + hdf5_error_text() + ")");
      Hid mspace(H5Screate_simple(2, count, nullptr), H5Sclose);
      if (H5Dread(ds.get(), native_type<Scalar>(), mspace.get(), fspace.get(), H5P_DEFAULT, buf.data()) < 0)
        throw IoError(where(name) + ": cannot read, the file is truncated or corrupt (" + hdf5_error_text() + ")");
      check_finite(name, buf.data(), static_cast<std::int64_t>(buf.size()), cols, static_cast<std::int64_t>(r0));
      const Eigen::Index br = static_cast<Eigen::Index>(nr), row0 = static_cast<Eigen::Index>(r0);
      for (Eigen::Index c0 = 0; c0 < cols; c0 += kTile) {
        const Eigen::Index nc = std::min(kTile, cols - c0);
        out.block(row0, c0, br, nc) = buf.middleCols(c0, nc);
      }
    }
    return out;
  }

  template <class Vec>
  Vec read_1d(const std::string& name, const std::string& expected) const {
    Hid ds = open_dataset(name);
    check_type(name, ds.get(), expected);
    const auto d = dims(ds.get());
    if (d.size() != 1) throw IoError(expected_got("dataset " + name + " in " + path, "a 1-D dataset", shape_text(d)));
    check_declared_size(name, ds.get(), d, sizeof(typename Vec::Scalar));
    Vec v(d[0]);
    if (v.size() > 0) read_all(name, ds.get(), native_type<typename Vec::Scalar>(), v.data());
    check_finite(name, v.data(), static_cast<std::int64_t>(v.size()), 0, 0);
    return v;
  }

  Hid open_object(const std::string& object) const {
    const std::string n = object_name(object);
    if (n != "." && H5Lexists(file.get(), n.c_str(), H5P_DEFAULT) <= 0) {
      H5Eclear2(H5E_DEFAULT);
      throw IoError(path + ": no object \"" + object + "\"");
    }
    Hid obj(H5Oopen(file.get(), n.c_str(), H5P_DEFAULT), H5Oclose);
    if (!obj.ok()) throw IoError(path + ": cannot open \"" + object + "\" (" + hdf5_error_text() + ")");
    return obj;
  }

  Hid open_attribute(const std::string& object, const std::string& key) const {
    Hid obj = open_object(object);
    if (H5Aexists(obj.get(), key.c_str()) <= 0) {
      H5Eclear2(H5E_DEFAULT);
      throw IoError(path + ": attribute " + key + " not found on " + (object.empty() ? "/" : object));
    }
    return Hid(H5Aopen(obj.get(), key.c_str(), H5P_DEFAULT), H5Aclose);
  }

  bool is_csc_group(hid_t group) const {
    if (H5Aexists(group, "format") <= 0) return H5Eclear2(H5E_DEFAULT), false;
    Hid attr(H5Aopen(group, "format", H5P_DEFAULT), H5Aclose);
    return attribute_text(attr.get()) == "csc";
  }
};

Hdf5Reader::Hdf5Reader(const std::string& path) : impl_(std::make_unique<Impl>()) {
  silence_hdf5();
  impl_->path = path;
  if (!path_exists(path)) throw IoError(path + ": file not found");
  if (!is_hdf5_file(path)) throw IoError(path + ": not an HDF5 file (no HDF5 signature at the start)");
  impl_->file = Hid(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  if (!impl_->file.ok())
    throw IoError(path + ": cannot open HDF5 file, it is truncated or corrupt (" + hdf5_error_text() + ")");
}

Hdf5Reader::~Hdf5Reader() = default;

const std::string& Hdf5Reader::path() const noexcept { return impl_->path; }

bool Hdf5Reader::has(const std::string& name) const {
  const bool found = H5Lexists(impl_->file.get(), name.c_str(), H5P_DEFAULT) > 0;
  H5Eclear2(H5E_DEFAULT);
  return found;
}

Eigen::MatrixXd Hdf5Reader::read_matrix(const std::string& name) const { return impl_->read_2d<double>(name, "float64"); }
Eigen::MatrixXf Hdf5Reader::read_matrix_f32(const std::string& name) const { return impl_->read_2d<float>(name, "float32"); }

namespace {
template <class M>
void check_shape(const std::string& path, const std::string& name, const M& m, Eigen::Index rows, Eigen::Index cols) {
  if (m.rows() != rows || m.cols() != cols)
    throw IoError(expected_got("dataset " + name + " in " + path, "shape " + shape_text({rows, cols}),
                               shape_text({m.rows(), m.cols()})));
}
}  // namespace

Eigen::MatrixXd Hdf5Reader::read_matrix(const std::string& name, Eigen::Index rows, Eigen::Index cols) const {
  auto m = read_matrix(name);
  check_shape(impl_->path, name, m, rows, cols);
  return m;
}
Eigen::MatrixXf Hdf5Reader::read_matrix_f32(const std::string& name, Eigen::Index rows, Eigen::Index cols) const {
  auto m = read_matrix_f32(name);
  check_shape(impl_->path, name, m, rows, cols);
  return m;
}

Eigen::VectorXd Hdf5Reader::read_vector(const std::string& name) const { return impl_->read_1d<Eigen::VectorXd>(name, "float64"); }
Eigen::VectorXf Hdf5Reader::read_vector_f32(const std::string& name) const {
  return impl_->read_1d<Eigen::VectorXf>(name, "float32");
}
Eigen::VectorXi Hdf5Reader::read_vector_int(const std::string& name) const {
  // Any stored integer width; values outside int fail HDF5's conversion (overflow is an error).
  return impl_->read_1d<Eigen::VectorXi>(name, "integer");
}

Eigen::SparseMatrix<double> Hdf5Reader::read_sparse(const std::string& name) const {
  const std::string& path = impl_->path;
  if (!has(name)) throw IoError(impl_->where(name) + ": not found (srtc inspect " + path + " lists the datasets)");
  {
    Hid group(H5Gopen2(impl_->file.get(), name.c_str(), H5P_DEFAULT), H5Gclose);
    if (!group.ok() || !impl_->is_csc_group(group.get())) {
      H5Eclear2(H5E_DEFAULT);
      throw IoError(expected_got("dataset " + name + " in " + path, "a sparse CSC group (format = \"csc\")",
                                 "a dense dataset or another group", "read it with read_matrix"));
    }
  }
  const std::string shape_attr = string_attribute(name, "shape");
  std::vector<std::int64_t> shape(2);
  {
    Hid attr = impl_->open_attribute(name, "shape");
    Hid space(H5Aget_space(attr.get()), H5Sclose);
    if (H5Sget_simple_extent_npoints(space.get()) != 2 || H5Aread(attr.get(), H5T_NATIVE_INT64, shape.data()) < 0)
      throw IoError(impl_->where(name) + ": attribute shape must hold 2 integers, got " + shape_attr);
  }
  // data may be float32 or float64 (converted); indices/indptr any integer width.
  Eigen::VectorXd data;
  {
    Hid ds = impl_->open_dataset(name + "/data");
    Hid type(H5Dget_type(ds.get()), H5Tclose);
    if (H5Tget_class(type.get()) != H5T_FLOAT)
      throw IoError(expected_got("dataset " + name + "/data in " + path, "float64 or float32", type_text(type.get())));
    const auto d = impl_->dims(ds.get());
    if (d.size() != 1) throw IoError(impl_->where(name) + ": data must be 1-D, got shape " + shape_text(d));
    impl_->check_declared_size(name + "/data", ds.get(), d, H5Tget_size(type.get()));
    data.resize(d[0]);
    if (data.size()) impl_->read_all(name + "/data", ds.get(), H5T_NATIVE_DOUBLE, data.data());
    impl_->check_finite(name + "/data", data.data(), static_cast<std::int64_t>(data.size()), 0, 0);
  }
  using VecL = Eigen::Matrix<std::int64_t, Eigen::Dynamic, 1>;
  const VecL indices = impl_->read_1d<VecL>(name + "/indices", "integer");
  const VecL indptr = impl_->read_1d<VecL>(name + "/indptr", "integer");
  const std::int64_t rows = shape[0], cols = shape[1], nnz = data.size();
  const auto bad = [&](const std::string& what) { throw IoError(impl_->where(name) + ": invalid CSC matrix: " + what); };
  if (rows < 0 || cols < 0) bad("negative shape " + shape_attr);
  constexpr std::int64_t kMaxIndex = std::numeric_limits<int>::max();
  if (rows > kMaxIndex || cols >= kMaxIndex) bad("shape " + shape_attr + " beyond the int index range of a sparse matrix");
  if (indices.size() != nnz) bad("indices has " + std::to_string(indices.size()) + " entries, data " + std::to_string(nnz));
  if (indptr.size() != cols + 1) bad("indptr has " + std::to_string(indptr.size()) + " entries, expected columns + 1 = " + std::to_string(cols + 1));
  if (indptr[0] != 0 || indptr[cols] != nnz) bad("indptr must start at 0 and end at nnz");
  std::vector<Eigen::Triplet<double>> triplets;
  triplets.reserve(static_cast<std::size_t>(nnz));
  for (std::int64_t c = 0; c < cols; ++c) {
    if (indptr[c + 1] < indptr[c]) bad("indptr decreases at column " + std::to_string(c));
    for (std::int64_t k = indptr[c]; k < indptr[c + 1]; ++k) {
      if (indices[k] < 0 || indices[k] >= rows) bad("row index " + std::to_string(indices[k]) + " out of range");
      triplets.emplace_back(static_cast<int>(indices[k]), static_cast<int>(c), data[k]);
    }
  }
  Eigen::SparseMatrix<double> m(rows, cols);
  m.setFromTriplets(triplets.begin(), triplets.end());
  return m;
}

bool Hdf5Reader::has_attribute(const std::string& object, const std::string& key) const {
  if (!object.empty() && object != "/" && !has(object)) return false;
  Hid obj = impl_->open_object(object);
  const bool found = H5Aexists(obj.get(), key.c_str()) > 0;
  H5Eclear2(H5E_DEFAULT);
  return found;
}

std::string Hdf5Reader::string_attribute(const std::string& object, const std::string& key) const {
  Hid attr = impl_->open_attribute(object, key);
  return attribute_text(attr.get());
}

double Hdf5Reader::double_attribute(const std::string& object, const std::string& key) const {
  Hid attr = impl_->open_attribute(object, key);
  Hid type(H5Aget_type(attr.get()), H5Tclose);
  Hid space(H5Aget_space(attr.get()), H5Sclose);
  const H5T_class_t cls = H5Tget_class(type.get());
  if ((cls != H5T_FLOAT && cls != H5T_INTEGER) || H5Sget_simple_extent_npoints(space.get()) != 1)
    throw IoError(expected_got(path() + ": attribute " + key, "a number", type_text(type.get())));
  double v = 0;
  if (H5Aread(attr.get(), H5T_NATIVE_DOUBLE, &v) < 0) throw IoError(path() + ": cannot read attribute " + key);
  return v;
}

std::int64_t Hdf5Reader::int_attribute(const std::string& object, const std::string& key) const {
  Hid attr = impl_->open_attribute(object, key);
  Hid type(H5Aget_type(attr.get()), H5Tclose);
  Hid space(H5Aget_space(attr.get()), H5Sclose);
  if (H5Tget_class(type.get()) != H5T_INTEGER || H5Sget_simple_extent_npoints(space.get()) != 1)
    throw IoError(expected_got(path() + ": attribute " + key, "an integer", type_text(type.get())));
  std::int64_t v = 0;
  if (H5Aread(attr.get(), H5T_NATIVE_INT64, &v) < 0) throw IoError(path() + ": cannot read attribute " + key);
  return v;
}

std::vector<std::pair<std::string, std::string>> Hdf5Reader::attributes(const std::string& object) const {
  Hid obj = impl_->open_object(object);
  return all_attributes(obj.get());
}

Provenance Hdf5Reader::provenance() const {
  Provenance p;
  for (const auto& [k, v] : attributes("")) {
    if (k == "srtc_version") p.srtc_version = v;
    else if (k == "git_revision") p.git_revision = v;
    else if (k == "created_utc") p.created_utc = v;
    else if (k == "config_hash") p.config_hash = v;
    else if (k.rfind(kOptionPrefix, 0) == 0) p.options[k.substr(std::string(kOptionPrefix).size())] = v;
  }
  if (p.srtc_version.empty() || p.config_hash.empty())
    throw IoError(path() + ": no srtc provenance (root attributes srtc_version and config_hash missing)");
  return p;
}

std::vector<Hdf5DatasetInfo> Hdf5Reader::list_datasets() const {
  std::vector<std::string> names;
  const auto collect = [](hid_t, const char* name, const H5L_info_t*, void* data) -> herr_t {
    static_cast<std::vector<std::string>*>(data)->push_back(name);
    return 0;
  };
  // Creation order where the file tracks it (srtc files do), else alphabetical.
  if (H5Lvisit(impl_->file.get(), H5_INDEX_CRT_ORDER, H5_ITER_INC, collect, &names) < 0) {
    names.clear();
    H5Eclear2(H5E_DEFAULT);
    H5Lvisit(impl_->file.get(), H5_INDEX_NAME, H5_ITER_INC, collect, &names);
  }
  H5Eclear2(H5E_DEFAULT);
  std::vector<Hdf5DatasetInfo> out;
  std::vector<std::string> sparse_groups;
  for (const auto& name : names) {
    const bool inside_sparse = std::any_of(sparse_groups.begin(), sparse_groups.end(),
                                           [&](const std::string& g) { return name.rfind(g + "/", 0) == 0; });
    if (inside_sparse) continue;
    Hid obj(H5Oopen(impl_->file.get(), name.c_str(), H5P_DEFAULT), H5Oclose);
    if (!obj.ok()) {
      H5Eclear2(H5E_DEFAULT);
      continue;
    }
    Hdf5DatasetInfo info;
    info.name = name;
    info.attributes = all_attributes(obj.get());
    const H5I_type_t t = H5Iget_type(obj.get());
    if (t == H5I_DATASET) {
      info.kind = "dense";
      Hid type(H5Dget_type(obj.get()), H5Tclose);
      info.type = type_text(type.get());
      info.shape = impl_->dims(obj.get());
    } else if (t == H5I_GROUP && impl_->is_csc_group(obj.get())) {
      info.kind = "sparse";
      sparse_groups.push_back(name);
      try {
        Hid data(H5Dopen2(obj.get(), "data", H5P_DEFAULT), H5Dclose);
        Hid type(H5Dget_type(data.get()), H5Tclose);
        info.type = type_text(type.get());
        const auto d = impl_->dims(data.get());
        info.nnz = d.empty() ? 0 : d[0];
        Hid attr(H5Aopen(obj.get(), "shape", H5P_DEFAULT), H5Aclose);
        std::vector<std::int64_t> shape(2);
        if (H5Aread(attr.get(), H5T_NATIVE_INT64, shape.data()) >= 0) info.shape = shape;
      } catch (const std::exception&) {
      }
      H5Eclear2(H5E_DEFAULT);
    } else {
      info.kind = "group";
    }
    out.push_back(std::move(info));
  }
  return out;
}

}  // namespace srtc::io
