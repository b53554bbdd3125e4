// The Python module `srtc` (compiled part `srtc._srtc`; python/srtc/__init__.py re-exports it):
// thin bindings of the C++ library, no physics of their own. Every function calls the library
// functions the CLI calls (the subcommand named in each docstring); arrays cross as numpy arrays
// (copies, except the CmUpdater's CM, which is a view of the updater's result buffer).
//
// Conventions at this boundary:
//   maps      numpy (ny, nx) with map[iy, ix] (as FITS images read by astropy: NAXIS1 = x);
//   cubes     numpy (n_frames, ny, nx) (FITS NAXIS3 = frames);
//   sparse    {"shape": (rows, cols), "data", "indices", "indptr"}: CSC, as
//             scipy.sparse.csc_matrix((data, indices, indptr), shape) takes it;
//   headers   FITS headers as dicts {key: value} in file order (str, float, int or bool);
//   errors    srtc::Error and its subclasses as srtc.Error, srtc.InvalidArgument, ... with the
//             library's message (what was expected, what was found, the hint).
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/cm/cm_updater.hpp"
#include "srtc/cm/command_matrix.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/problems.hpp"
#include "srtc/core/version.hpp"
#include "srtc/dm/m4.hpp"
#include "srtc/dm/virtual_dm.hpp"
#include "srtc/geometry/pupil.hpp"
#include "srtc/geometry/wfs_grid.hpp"
#include "srtc/io/analysis.hpp"
#include "srtc/io/atomic_file.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/config.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/hdf5.hpp"
#include "srtc/io/imat_cache.hpp"
#include "srtc/io/json.hpp"
#include "srtc/io/m4_files.hpp"
#include "srtc/io/provenance.hpp"
#include "srtc/pipeline/calibrate.hpp"
#include "srtc/pipeline/cm_factory.hpp"
#include "srtc/pipeline/imat.hpp"
#include "srtc/pipeline/loop_inputs.hpp"
#include "srtc/io/summary.hpp"
#include "srtc/sim/validation.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"

namespace py = pybind11;
using namespace srtc;

namespace {

// ---------------------------------------------------------------------------------------------
// Conversions

/// A configuration and the folder its relative paths (M4 data files) are resolved against.
struct SrtcConfig {
  io::Config config;
  std::string base_dir;
};

py::dict to_dict(const io::Provenance& p) {
  py::dict d;
  d["srtc_version"] = p.srtc_version;
  d["git_revision"] = p.git_revision;
  d["created_utc"] = p.created_utc;
  d["config_hash"] = p.config_hash;
  d["options"] = p.options;
  return d;
}

/// A provenance from a dict with any of the keys of to_dict (missing ones: make_provenance's), or
/// from a bare configuration hash.
io::Provenance provenance_from(const py::object& o) {
  if (py::isinstance<py::str>(o)) return io::make_provenance(o.cast<std::string>());
  const py::dict d = o.cast<py::dict>();
  std::map<std::string, std::string> options;
  if (d.contains("options")) options = d["options"].cast<std::map<std::string, std::string>>();
  io::Provenance p = io::make_provenance(d.contains("config_hash") ? d["config_hash"].cast<std::string>() : "", options);
  if (d.contains("srtc_version")) p.srtc_version = d["srtc_version"].cast<std::string>();
  if (d.contains("git_revision")) p.git_revision = d["git_revision"].cast<std::string>();
  if (d.contains("created_utc")) p.created_utc = d["created_utc"].cast<std::string>();
  return p;
}

py::dict to_dict(const io::FitsHeader& h) {
  py::dict d;
  for (const auto& k : h.keywords) std::visit([&](const auto& v) { d[py::str(k.key)] = v; }, k.value);
  return d;
}

/// A header from a dict {key: value} or a list of (key, value[, comment]); None: empty.
io::FitsHeader header_from(const py::object& o) {
  io::FitsHeader h;
  if (o.is_none()) return h;
  auto add = [&](const std::string& key, const py::handle& v, const std::string& comment) {
    if (py::isinstance<py::bool_>(v))
      h.set(key, v.cast<bool>(), comment);
    else if (py::isinstance<py::int_>(v))
      h.set(key, v.cast<std::int64_t>(), comment);
    else if (py::isinstance<py::float_>(v))
      h.set(key, v.cast<double>(), comment);
    else if (py::isinstance<py::str>(v))
      h.set(key, v.cast<std::string>(), comment);
    else
      throw InvalidArgument(expected_got("FITS keyword " + key, "a str, float, int or bool value",
                                         py::str(py::type::of(v)).cast<std::string>()));
  };
  if (py::isinstance<py::dict>(o)) {
    for (const auto& [k, v] : o.cast<py::dict>()) add(k.cast<std::string>(), v, "");
  } else {
    for (const auto& item : o) {
      const py::tuple t = item.cast<py::tuple>();
      add(t[0].cast<std::string>(), t[1], t.size() > 2 ? t[2].cast<std::string>() : "");
    }
  }
  return h;
}

py::dict to_dict(const Eigen::SparseMatrix<double>& m) {
  Eigen::SparseMatrix<double> c = m;
  c.makeCompressed();
  py::dict d;
  d["shape"] = py::make_tuple(c.rows(), c.cols());
  d["data"] = Eigen::Map<const Eigen::VectorXd>(c.valuePtr(), c.nonZeros()).eval();
  d["indices"] = Eigen::Map<const Eigen::VectorXi>(c.innerIndexPtr(), c.nonZeros()).eval();
  d["indptr"] = Eigen::Map<const Eigen::VectorXi>(c.outerIndexPtr(), c.outerSize() + 1).eval();
  return d;
}

/// A CSC matrix from the dict of to_dict (or anything with shape, data, indices, indptr, such as a
/// scipy.sparse.csc_matrix).
Eigen::SparseMatrix<double> sparse_from(const py::object& o) {
  auto get = [&](const char* k) -> py::object {
    if (py::isinstance<py::dict>(o)) return o.cast<py::dict>()[k];
    return o.attr(k);
  };
  const auto shape = get("shape").cast<std::pair<Eigen::Index, Eigen::Index>>();
  const Eigen::VectorXd data = get("data").cast<Eigen::VectorXd>();
  const Eigen::VectorXi indices = get("indices").cast<Eigen::VectorXi>();
  const Eigen::VectorXi indptr = get("indptr").cast<Eigen::VectorXi>();
  if (indptr.size() != shape.second + 1 || indices.size() != data.size() ||
      (indptr.size() > 0 && indptr(indptr.size() - 1) != data.size()))
    throw DimensionMismatch(expected_got("CSC matrix", "indptr of cols + 1 entries ending at nnz, indices of nnz",
                                         std::to_string(indptr.size()) + " indptr, " + std::to_string(indices.size()) +
                                             " indices, " + std::to_string(data.size()) + " values"));
  std::vector<Eigen::Triplet<double>> t;
  t.reserve(static_cast<std::size_t>(data.size()));
  for (Eigen::Index j = 0; j < shape.second; ++j)
    for (int k = indptr(j); k < indptr(j + 1); ++k) {
      if (indices(k) < 0 || indices(k) >= shape.first)
        throw InvalidArgument(expected_got("CSC row index", "within [0, " + std::to_string(shape.first) + ")",
                                           std::to_string(indices(k))));
      t.emplace_back(indices(k), j, data(k));
    }
  Eigen::SparseMatrix<double> m(shape.first, shape.second);
  m.setFromTriplets(t.begin(), t.end());
  return m;
}

/// Frames (k, ny, nx) of a numpy cube (any float dtype: converted to float64).
std::vector<Eigen::ArrayXXd> frames_from(const py::array_t<double, py::array::c_style | py::array::forcecast>& cube) {
  if (cube.ndim() != 3)
    throw DimensionMismatch(expected_got("cube", "a 3-D array (n_frames, ny, nx)", std::to_string(cube.ndim()) + "-D"));
  const auto c = cube.unchecked<3>();
  std::vector<Eigen::ArrayXXd> frames(static_cast<std::size_t>(c.shape(0)), Eigen::ArrayXXd(c.shape(1), c.shape(2)));
  for (py::ssize_t k = 0; k < c.shape(0); ++k)
    for (py::ssize_t iy = 0; iy < c.shape(1); ++iy)
      for (py::ssize_t ix = 0; ix < c.shape(2); ++ix) frames[static_cast<std::size_t>(k)](iy, ix) = c(k, iy, ix);
  return frames;
}

py::array_t<double> cube_to_numpy(const std::vector<Eigen::ArrayXXd>& frames) {
  const py::ssize_t k = static_cast<py::ssize_t>(frames.size());
  const py::ssize_t ny = k ? frames[0].rows() : 0, nx = k ? frames[0].cols() : 0;
  py::array_t<double> out({k, ny, nx});
  auto o = out.mutable_unchecked<3>();
  for (py::ssize_t f = 0; f < k; ++f)
    for (py::ssize_t iy = 0; iy < ny; ++iy)
      for (py::ssize_t ix = 0; ix < nx; ++ix) o(f, iy, ix) = frames[static_cast<std::size_t>(f)](iy, ix);
  return out;
}

py::dict to_dict(const io::FitsHduInfo& h) {
  py::dict d;
  d["index"] = h.index;
  d["type"] = h.type;
  d["extname"] = h.extname;
  d["bitpix"] = h.bitpix;
  d["naxes"] = h.naxes;
  d["header"] = to_dict(h.header);
  return d;
}

geometry::Misregistration misregistration_from(const py::object& o, const geometry::Misregistration& fallback) {
  geometry::Misregistration m = fallback;
  if (o.is_none()) return m;
  if (py::isinstance<geometry::Misregistration>(o)) {
    m = o.cast<geometry::Misregistration>();
  } else {
    for (const auto& [k, v] : o.cast<py::dict>()) {
      const std::string key = k.cast<std::string>();
      if (key == "shift_x_m") m.shift_x_m = v.cast<double>();
      else if (key == "shift_y_m") m.shift_y_m = v.cast<double>();
      else if (key == "rotation_deg") m.rotation_deg = v.cast<double>();
      else if (key == "magnification_x") m.magnification_x = v.cast<double>();
      else if (key == "magnification_y") m.magnification_y = v.cast<double>();
      else
        throw InvalidArgument(expected_got("misregistration key '" + key + "'",
                                           "shift_x_m, shift_y_m, rotation_deg, magnification_x or magnification_y", key));
    }
  }
  Problems problems;
  m.validate(problems, "mis-registration");
  problems.throw_if_any("mis-registration options");
  return m;
}

cm::CmKind kind_from(const std::string& text) {
  cm::CmKind kind{};
  if (!cm::parse(text, kind)) throw InvalidArgument(expected_got("kind", "modal or zonal", "'" + text + "'"));
  return kind;
}

// ---------------------------------------------------------------------------------------------
// The CM updater: `srtc cm` with its result buffer exposed.

/// Text -> CalibrationPupil at the Python boundary (the library holds the enum).
void set_calibration_pupil(const std::string& text, calibration::CalibrationPupil& out) {
  if (!calibration::parse(text, out))
    throw InvalidArgument("calibration_pupil: expected envelope, actual or table, got '" + text + "'");
}

class PyCmUpdater {
 public:
  PyCmUpdater(const SrtcConfig& config, const std::string& calibration_dir, const std::optional<std::string>& fitting_mode,
              bool force_foreign)
      : config_(config) {
    fitting::FittingOptions fo = config.config.fitting;
    if (fitting_mode && !fitting::parse(*fitting_mode, fo.misregistration_mode))
      throw InvalidArgument("fitting_mode: expected fast or exact, got '" + *fitting_mode + "'");
    const std::string expected = io::calibration_hash(config.config);
    pipeline::StoredCalibration stored = pipeline::read_stored_calibration(calibration_dir, fo);
    // The provenance check first, as `srtc cm`: a foreign calibration is refused as such.
    if (!force_foreign) cm::check_provenance("calibration " + calibration_dir, expected, stored.calibration->config_hash);
    factory_ = std::make_unique<pipeline::CmFactory>(config.config, config.base_dir, std::move(stored), fo);
  }

  /// The CM at rotation_deg as a float32 view of the buffer of its kind (rows x n_signals); the
  /// array's base keeps the buffer alive, the next update of the same kind overwrites it.
  py::array update(double rotation_deg, const py::object& misregistration, const std::string& kind_text,
                   bool nearest_only) {
    const cm::CmKind kind = kind_from(kind_text);
    const geometry::Misregistration misreg = misregistration_from(misregistration, config_.config.m4_misregistration);
    std::shared_ptr<cm::CommandMatrix>& buffer = kind == cm::CmKind::kModal ? modal_ : zonal_;
    const cm::Calibration& cal = factory_->calibration();
    const Eigen::Index rows = kind == cm::CmKind::kModal ? cal.n_modes() : cal.n_act();
    // A buffer of another size would be reallocated under the arrays that view it: a new one
    // instead (the old arrays keep theirs). With one calibration the size never changes.
    if (!buffer || buffer->data.rows() != rows || buffer->data.cols() != cal.n_signals())
      buffer = std::make_shared<cm::CommandMatrix>();
    {
      py::gil_scoped_release release;
      const std::lock_guard<std::mutex> lock(mutex_);  // one update at a time (the GIL is released)
      made_ = factory_->make(rotation_deg, misreg, kind, nearest_only, *buffer);
    }
    last_ = buffer;
    return view(buffer);
  }

  /// The last CM written like `srtc cm --out path` (FITS + _m2c.fits, or HDF5, by the extension).
  void write(const std::string& path) const {
    const cm::CommandMatrix& cm = last();
    if (const auto parent = std::filesystem::path(path).parent_path(); !parent.empty())
      io::create_directories(parent.string());
    io::write_cm(path, cm, factory_->calibration().m2c,
                 io::make_provenance(io::config_hash(config_.config), factory_->provenance_options(cm)),
                 factory_->file_contents(made_));
  }

  const cm::CommandMatrix& last() const {
    if (!last_) throw InvalidArgument("CmUpdater: no CM yet (call update first)");
    return *last_;
  }
  py::object last_array() const { return last_ ? py::object(view(last_)) : py::object(py::none()); }
  const pipeline::CmFactory& factory() const { return *factory_; }
  const pipeline::CmFactory::Result& made() const { return made_; }

 private:
  static py::array view(const std::shared_ptr<cm::CommandMatrix>& buffer) {
    auto* owner = new std::shared_ptr<cm::CommandMatrix>(buffer);
    py::capsule base(owner, [](void* p) { delete static_cast<std::shared_ptr<cm::CommandMatrix>*>(p); });
    const Eigen::MatrixXf& m = buffer->data;
    const auto f = static_cast<py::ssize_t>(sizeof(float));
    py::array_t<float> a({static_cast<py::ssize_t>(m.rows()), static_cast<py::ssize_t>(m.cols())},
                         {f, f * static_cast<py::ssize_t>(m.rows())}, m.data(), base);  // column-major
    a.attr("setflags")(py::arg("write") = false);
    return a;
  }

  SrtcConfig config_;
  std::unique_ptr<pipeline::CmFactory> factory_;
  std::shared_ptr<cm::CommandMatrix> modal_, zonal_, last_;
  pipeline::CmFactory::Result made_;
  std::mutex mutex_;
};

py::dict timing_dict(const cm::UpdateTiming& t) {
  py::dict d;
  d["projector_s"] = t.projector_s;
  d["sparse_s"] = t.sparse_s;
  d["solve_s"] = t.solve_s;
  d["gemm_s"] = t.gemm_s;
  d["refit_s"] = t.refit_s;
  d["petal_s"] = t.petal_s;
  d["total_s"] = t.total_s;
  d["projector_nnz"] = t.projector_nnz;
  return d;
}

py::dict contents_dict(const io::CmFileContents& c) {
  py::dict d;
  d["valid_subapertures"] = c.valid_subapertures ? py::cast(*c.valid_subapertures) : py::none();
  d["reference"] = c.reference ? py::cast(*c.reference) : py::none();
  d["signal"] = c.signal;
  d["normalisation"] = c.normalisation;
  d["n_petals"] = c.n_petals;
  d["m2c_file"] = c.m2c_file;
  d["m2c_hash"] = c.m2c_hash;
  return d;
}

io::CmFileContents contents_from(const py::object& o) {
  io::CmFileContents c;
  if (o.is_none()) return c;
  const py::dict d = o.cast<py::dict>();
  if (d.contains("valid_subapertures") && !d["valid_subapertures"].is_none())
    c.valid_subapertures = d["valid_subapertures"].cast<Eigen::MatrixXd>();
  if (d.contains("reference") && !d["reference"].is_none()) c.reference = d["reference"].cast<Eigen::VectorXd>();
  if (d.contains("signal")) c.signal = d["signal"].cast<std::string>();
  if (d.contains("normalisation")) c.normalisation = d["normalisation"].cast<std::string>();
  if (d.contains("n_petals")) c.n_petals = d["n_petals"].cast<int>();
  return c;
}

py::dict extras_dict(const io::CalibrationExtras& e) {
  py::dict d;
  d["v2s"] = e.v2s ? py::cast(*e.v2s) : py::none();
  d["vdm_kept"] = e.vdm_kept ? py::cast(*e.vdm_kept) : py::none();
  d["valid_subapertures"] = e.valid_subapertures ? py::cast(*e.valid_subapertures) : py::none();
  d["reference"] = e.reference ? py::cast(*e.reference) : py::none();
  d["table"] = py::none();
  if (e.table) {
    py::dict t;
    t["angles_deg"] = e.table->angles_deg;
    t["prior_inverse"] = e.table->prior_inverse;
    t["vdm_grid_indices"] = e.table->vdm_grid_indices;
    t["vdm_n_side"] = e.table->vdm_n_side;
    t["signal"] = e.table->signal;
    t["period_deg"] = e.table->period_deg;
    t["mirror"] = e.table->mirror;
    t["step_deg"] = e.table->step_deg;
    t["hash"] = e.table->hash;
    t["symmetry_message"] = e.table->symmetry_message;
    t["im_periodic_relative"] = e.table->im_periodic_relative;
    t["im_mirror_relative"] = e.table->im_mirror_relative;
    d["table"] = t;
  }
  return d;
}

io::CalibrationExtras extras_from(const py::object& o) {
  io::CalibrationExtras e;
  if (o.is_none()) return e;
  const py::dict d = o.cast<py::dict>();
  auto has = [&](const char* k) { return d.contains(k) && !d[k].is_none(); };
  if (has("v2s")) e.v2s = d["v2s"].cast<Eigen::MatrixXd>();
  if (has("vdm_kept")) e.vdm_kept = d["vdm_kept"].cast<std::vector<int>>();
  if (has("valid_subapertures")) e.valid_subapertures = d["valid_subapertures"].cast<Eigen::MatrixXd>();
  if (has("reference")) e.reference = d["reference"].cast<Eigen::VectorXd>();
  if (has("table")) {
    const py::dict t = d["table"].cast<py::dict>();
    io::CalibrationExtras::Table tb;
    tb.angles_deg = t["angles_deg"].cast<std::vector<double>>();
    tb.prior_inverse = t["prior_inverse"].cast<Eigen::MatrixXd>();
    tb.vdm_grid_indices = t["vdm_grid_indices"].cast<std::vector<int>>();
    tb.vdm_n_side = t["vdm_n_side"].cast<int>();
    tb.signal = t["signal"].cast<std::string>();
    tb.period_deg = t["period_deg"].cast<double>();
    tb.mirror = t["mirror"].cast<bool>();
    tb.step_deg = t["step_deg"].cast<double>();
    tb.hash = t["hash"].cast<std::string>();
    tb.symmetry_message = t["symmetry_message"].cast<std::string>();
    tb.im_periodic_relative = t["im_periodic_relative"].cast<double>();
    tb.im_mirror_relative = t["im_mirror_relative"].cast<double>();
    e.table = std::move(tb);
  }
  return e;
}

py::dict entry_dict(const calibration::TableEntry& e) {
  py::dict d;
  d["angle_deg"] = e.angle_deg;
  d["v2s"] = e.v2s;
  d["noise_variance"] = e.noise_variance;
  d["reference"] = e.reference;
  return d;
}

// ---------------------------------------------------------------------------------------------
// HDF5: every dataset of a file, by its stored type.

py::dict read_hdf5(const std::string& path) {
  io::Hdf5Reader r(path);
  py::dict datasets, attributes;
  attributes[""] = r.attributes("");
  for (const auto& info : r.list_datasets()) {
    if (info.kind == "group") continue;
    if (!info.attributes.empty()) attributes[py::str(info.name)] = info.attributes;
    if (info.kind == "sparse") {
      datasets[py::str(info.name)] = to_dict(r.read_sparse(info.name));
      continue;
    }
    const bool vector = info.shape.size() == 1;
    if (info.type == "float32")
      datasets[py::str(info.name)] = vector ? py::cast(r.read_vector_f32(info.name)) : py::cast(r.read_matrix_f32(info.name));
    else if (info.type == "int32" || info.type == "int64")
      datasets[py::str(info.name)] = py::cast(r.read_vector_int(info.name));
    else if (info.type == "float64")
      datasets[py::str(info.name)] = vector ? py::cast(r.read_vector(info.name)) : py::cast(r.read_matrix(info.name));
  }
  py::dict out;
  out["datasets"] = datasets;
  out["attributes"] = attributes;
  out["provenance"] = to_dict(r.provenance());
  return out;
}

void write_hdf5(const std::string& path, const py::dict& datasets, const py::object& attributes,
                const py::object& provenance) {
  io::Hdf5Writer w(path);
  for (const auto& [k, v] : datasets) {
    const std::string name = k.cast<std::string>();
    if (py::isinstance<py::dict>(v) || py::hasattr(v, "indptr")) {
      w.write(name, sparse_from(py::reinterpret_borrow<py::object>(v)));
      continue;
    }
    const py::array a = py::array::ensure(v);
    if (!a) throw InvalidArgument(expected_got("dataset " + name, "an array or a CSC dict", "another object"));
    if (a.ndim() == 1) {
      if (a.dtype().kind() == 'i' || a.dtype().kind() == 'u')
        w.write(name, a.cast<Eigen::VectorXi>());
      else if (a.dtype().is(py::dtype::of<float>()))
        w.write(name, a.cast<Eigen::VectorXf>());
      else
        w.write(name, a.cast<Eigen::VectorXd>());
    } else if (a.ndim() == 2) {
      if (a.dtype().is(py::dtype::of<float>()))
        w.write(name, a.cast<Eigen::MatrixXf>());
      else
        w.write(name, a.cast<Eigen::MatrixXd>());
    } else {
      throw DimensionMismatch(expected_got("dataset " + name, "a 1-D or 2-D array", std::to_string(a.ndim()) + "-D"));
    }
  }
  if (!attributes.is_none())
    for (const auto& [obj, kv] : attributes.cast<py::dict>())
      for (const auto& [key, value] : kv.cast<py::dict>()) {
        const std::string o = obj.cast<std::string>(), k = key.cast<std::string>();
        if (py::isinstance<py::int_>(value) && !py::isinstance<py::bool_>(value))
          w.set_attribute(o, k, value.cast<std::int64_t>());
        else if (py::isinstance<py::float_>(value))
          w.set_attribute(o, k, value.cast<double>());
        else
          w.set_attribute(o, k, py::str(value).cast<std::string>());
      }
  if (!provenance.is_none()) w.set_provenance(provenance_from(provenance));
  w.commit();
}

// ---------------------------------------------------------------------------------------------
// Geometry and IM: the library calls of `srtc geometry` and `srtc imat`.

py::dict geometry_maps(const SrtcConfig& c) {
  const io::Config& cfg = c.config;
  const geometry::ElPupil pupil(cfg.pupil);
  const geometry::WfsGrid wfs(cfg.wfs.grid);
  const geometry::SquareGrid grid = wfs.pupil_grid();
  // Valid subapertures and VDM actuators: those of the IM (the PWFS model and the VDM on the
  // calibration pupil), as `srtc geometry` writes them.
  const geometry::Map cal_pupil = calibration::calibration_pupil(cfg.pupil, wfs, cfg.calibration);
  const wfs::PyramidWfs pwfs(cal_pupil, cfg.wfs);
  const dm::VirtualDm vdm(wfs, cal_pupil, cfg.vdm);
  const dm::M4 m4 = io::load_m4(cfg.m4, c.base_dir);
  py::dict d;
  d["pupil"] = pupil.sample(grid);
  d["pupil_envelope"] = pupil.sample_envelope(grid);
  d["petals"] = pupil.petal_labels(grid);
  d["valid_subapertures"] = pwfs.valid_subapertures();
  d["vdm_valid_indices"] = vdm.valid_indices();
  d["vdm_n_side"] = vdm.n_side();
  d["m4_positions"] = m4.positions_m();
  d["m4_petal"] = m4.petal();
  d["pupil_pixel_m"] = grid.pixel_m;
  d["subaperture_m"] = wfs.subaperture_m();
  d["m4_pitch_m"] = m4.pitch_m();
  return d;
}

py::dict imat(const SrtcConfig& c, const std::optional<std::string>& method) {
  io::Config config = c.config;
  if (method && !calibration::parse(*method, config.calibration.method))
    throw InvalidArgument("method: expected fast or brute, got '" + *method + "'");
  std::optional<pipeline::ImBuild> b;
  {
    py::gil_scoped_release release;
    b.emplace(pipeline::build_im(config));
  }
  const calibration::ImResult& im = b->im;
  py::dict d;
  d["v2s"] = im.v2s;
  d["kept"] = im.kept;
  d["column_norms"] = im.column_norms;
  d["reference"] = im.reference;
  d["valid_subapertures"] = b->wfs.valid_subaperture_indices();
  d["vdm_valid_indices"] = b->vdm.valid_indices();
  d["method"] = im.report.method;
  d["n_valid_subapertures"] = b->wfs.n_valid_subapertures();
  d["n_signals"] = b->wfs.n_signals();
  d["n_valid_actuators"] = b->vdm.n_valid();
  d["imat_hash"] = io::imat_hash(config);
  return d;
}

// ---------------------------------------------------------------------------------------------
// calibrate: `srtc calibrate` (pipeline::calibrate, or calibrate_angle_table for a table).

py::dict stage_dict(const pipeline::StageReport& st) {
  py::dict d;
  d["name"] = st.name;
  d["run"] = st.ran();
  d["status"] = std::string(to_string(st.status));
  d["message"] = st.message;
  d["time_s"] = st.time_s;
  d["rcond"] = st.rcond;
  return d;
}

/// The calibration of c written into out_dir, as `srtc calibrate CONFIG --out out_dir` (serial
/// for an angle table, resuming the entries already there); returns its report.
py::dict calibrate(const SrtcConfig& c, const std::string& out_dir, const std::string& imat_cache_dir) {
  pipeline::CalibrateOptions options;
  options.config_dir = c.base_dir;
  options.imat_cache_dir = imat_cache_dir;
  options.calibration_hash = io::calibration_hash(c.config);
  pipeline::CalibrationResult r;
  const bool table = c.config.calibration.pupil == calibration::CalibrationPupil::kTable;
  {
    py::gil_scoped_release release;
    if (table) {
      const pipeline::TablePlan plan = pipeline::plan_angle_table(c.config, options.calibration_hash);
      r = pipeline::calibrate_angle_table(c.config, plan, out_dir, options, nullptr);
    } else {
      r = pipeline::calibrate(c.config, options);
    }
    pipeline::write_calibration(out_dir, c.config, r);
  }
  py::dict d;
  d["calibration"] = out_dir;
  d["calibration_hash"] = options.calibration_hash;
  d["calibration_pupil"] = std::string(calibration::to_string(r.calibration.calibration_pupil));
  d["n_signals"] = r.calibration.n_signals();
  d["n_vdm"] = r.calibration.n_vdm();
  d["n_act"] = r.calibration.n_act();
  d["n_modes"] = r.calibration.n_modes();
  d["fitting_symmetrised"] = r.fitting_symmetrised;
  d["ok"] = r.report.ok();
  d["total_time_s"] = r.report.total_time_s;
  py::list stages;
  for (const pipeline::StageReport& st : r.report.stages) stages.append(stage_dict(st));
  d["stages"] = stages;
  return d;
}

// ---------------------------------------------------------------------------------------------
// validate: `srtc validate` (pipeline::load_loop_cm, make_loop_inputs, run_validation or
// run_multi_seed_sheet).

/// The summary.json document of `srtc validate CONFIG --cm cm_path [--calibration DIR]
/// [--rotation-deg R] [--seeds N] [--out out_dir]` as JSON text (the Python side parses it); the
/// sheet (with N seeds: every run's and the worst run's) is written into out_dir when given.
/// seeds: 0 = validation.n_seeds.
std::string validate_json(const SrtcConfig& c, const std::string& cm_path, const std::string& calibration_dir,
                          const std::optional<double>& rotation_deg, const std::string& out_dir, bool force_foreign,
                          int seeds, const std::string& dump_residuals) {
  io::Config config = c.config;
  sim::SimOptions& opts = config.validation;
  if (seeds < 0 || seeds > 1000) throw InvalidArgument(expected_got("seeds", "0 (validation.n_seeds) .. 1000", std::to_string(seeds)));
  if (seeds > 0) opts.n_seeds = seeds;
  if (opts.n_seeds > 1 && !dump_residuals.empty())
    throw ConfigError(expected_got("dump_residuals", "a single-seed validation", std::to_string(opts.n_seeds) + " seeds",
                                   "dump the residuals of one seed (seeds=1)"));
  const pipeline::LoopCm cm = pipeline::load_loop_cm(cm_path, calibration_dir);
  const std::string expected = io::calibration_hash(config);
  if (!force_foreign) cm::check_provenance("cm " + cm_path, expected, cm.calibration_hash);
  pipeline::LoopOptions lo;
  lo.rotation_deg = rotation_deg;
  pipeline::ValidationFiles files;
  files.cm_path = cm_path;
  files.out_dir = out_dir;
  if (expected != cm.calibration_hash)  // force_foreign: the sheet says so, as the CLI's
    files.foreign_inputs.push_back("foreign input (force_foreign): cm " + cm_path + " has calibration_hash '" +
                                   cm.calibration_hash + "', this configuration '" + expected + "'");
  io::Json run;
  std::optional<sim::ValidationResult> result;
  {
    py::gil_scoped_release release;
    const pipeline::LoopSetup setup = pipeline::make_loop_inputs(config, cm, lo);
    if (opts.n_seeds > 1) {
      const pipeline::MultiSeedSheet ms = pipeline::run_multi_seed_sheet(
          config, setup.inputs, opts, pipeline::validation_record(config, cm, setup, files), out_dir);
      return io::json_text(io::summary_json(ms.sheet, ms.record));
    }
    io::CommitGroup outputs;  // the dump and the sheet, or none (as the CLI)
    pipeline::SingleSeedSheet sheet = pipeline::run_single_seed_sheet(
        config, setup.inputs, opts, pipeline::validation_record(config, cm, setup, files), dump_residuals, "", cm_path);
    result = std::move(sheet.result);
    run = std::move(sheet.record);
    if (!out_dir.empty()) io::write_summary(out_dir, *result, run);
    outputs.commit();
  }
  return io::json_text(io::summary_json(*result, run));
}

// ---------------------------------------------------------------------------------------------
// analyze: `srtc analyze` on a cube in memory.

std::string analyze_json(const py::array_t<double, py::array::c_style | py::array::forcecast>& cube,
                         const Eigen::MatrixXd& pupil, const io::AnalysisOptions& options) {
  if (cube.ndim() != 3)
    throw DimensionMismatch(expected_got("cube", "a 3-D array (n_frames, ny, nx)", std::to_string(cube.ndim()) + "-D"));
  const double to_m = io::metres_per_unit(options.unit, options.wavelength_m);
  metrics::MetricsAccumulator acc = io::make_analysis(options, pupil, "pupil");
  const auto c = cube.unchecked<3>();
  const py::ssize_t n = pupil.rows();
  if (c.shape(1) != n || c.shape(2) != n)
    throw DimensionMismatch(expected_got("cube frame size", std::to_string(n) + " x " + std::to_string(n) + " (the pupil's)",
                                         std::to_string(c.shape(2)) + " x " + std::to_string(c.shape(1))));
  if (c.shape(0) == 0) throw InvalidArgument(expected_got("cube", "at least one frame", "0"));
  acc.reserve(c.shape(0));
  Eigen::ArrayXXd f(n, n), f_m;  // the frame as given, in metres (as the CLI: f_m = f to_m)
  for (py::ssize_t k = 0; k < c.shape(0); ++k) {
    for (py::ssize_t iy = 0; iy < n; ++iy)
      for (py::ssize_t ix = 0; ix < n; ++ix) f(iy, ix) = c(k, iy, ix);
    f_m = f * to_m;
    py::gil_scoped_release release;
    acc.add(f_m);
  }
  return io::json_text(io::analysis_json(acc.summary(), options), 2) + "\n";
}

}  // namespace

PYBIND11_MODULE(_srtc, m) {
  m.doc() = "srtc: command matrices for the METIS SCAO system (C++ library bindings)";
  m.attr("__version__") = version();

  // Exceptions: srtc.Error and one subclass per srtc error class (the library's messages). The
  // Python type objects are held for the life of the process (never released: a static object's
  // destructor would run after the interpreter is gone).
  static auto* error = new py::exception<Error>(m, "Error", PyExc_RuntimeError);
  static auto* invalid_argument = new py::exception<InvalidArgument>(m, "InvalidArgument", error->ptr());
  static auto* dimension_mismatch = new py::exception<DimensionMismatch>(m, "DimensionMismatch", error->ptr());
  static auto* numerical_error = new py::exception<NumericalError>(m, "NumericalError", error->ptr());
  static auto* io_error = new py::exception<IoError>(m, "IoError", error->ptr());
  static auto* config_error = new py::exception<ConfigError>(m, "ConfigError", error->ptr());
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const ConfigError& e) {
      PyErr_SetString(config_error->ptr(), e.what());
    } catch (const InvalidArgument& e) {
      PyErr_SetString(invalid_argument->ptr(), e.what());
    } catch (const DimensionMismatch& e) {
      PyErr_SetString(dimension_mismatch->ptr(), e.what());
    } catch (const NumericalError& e) {
      PyErr_SetString(numerical_error->ptr(), e.what());
    } catch (const IoError& e) {
      PyErr_SetString(io_error->ptr(), e.what());
    } catch (const Error& e) {
      PyErr_SetString(error->ptr(), e.what());
    }
  });

  // Configuration.
  py::class_<SrtcConfig>(m, "Config", "A validated srtc configuration (`srtc config`).")
      .def_property_readonly("name", [](const SrtcConfig& c) { return c.config.name; })
      .def_property_readonly("base_dir", [](const SrtcConfig& c) { return c.base_dir; },
                             "Folder that relative paths (M4 data files) are resolved against.")
      .def("to_yaml", [](const SrtcConfig& c) { return io::to_yaml(c.config); }, "Fully resolved YAML (every default).")
      .def("to_json", [](const SrtcConfig& c) { return io::to_json(c.config); }, "Fully resolved JSON.")
      .def("hash", [](const SrtcConfig& c) { return io::config_hash(c.config); }, "config_hash (16 hex digits).")
      .def("calibration_hash", [](const SrtcConfig& c) { return io::calibration_hash(c.config); },
           "Hash of the sections a calibration depends on (a calibration directory's config_hash).")
      .def("imat_hash",
           [](const SrtcConfig& c) { return io::imat_hash(c.config); },
           "Hash of the sections an IM depends on (the <hash> of `srtc imat`'s imat-<hash>.h5).")
      .def("misregistration", [](const SrtcConfig& c) { return c.config.m4_misregistration; },
           "The m4_misregistration section.");
  m.def("load_config",
        [](const std::string& path) {
          return SrtcConfig{io::load_config(path), std::filesystem::path(path).parent_path().string()};
        },
        py::arg("path"), "Loads and validates a YAML configuration (srtc.ConfigError lists every problem).");
  m.def("parse_config",
        [](const std::string& text, const std::string& base_dir, const std::string& source_name) {
          return SrtcConfig{io::parse_config(text, source_name), base_dir};
        },
        py::arg("text"), py::arg("base_dir") = "", py::arg("source_name") = "<string>",
        "Parses and validates configuration text (YAML; JSON is YAML too).");
  m.def("config_reference", &io::config_reference_markdown, "Markdown reference of every key (`srtc config --reference`).");
  m.def("config_template", &io::config_template_yaml, "Commented YAML template (`srtc config --template`).");

  py::class_<geometry::Misregistration>(m, "Misregistration", "M4 mis-registration relative to the PWFS grid.")
      .def(py::init([](double sx, double sy, double rot, double mx, double my) {
             geometry::Misregistration g;
             g.shift_x_m = sx;
             g.shift_y_m = sy;
             g.rotation_deg = rot;
             g.magnification_x = mx;
             g.magnification_y = my;
             return g;
           }),
           py::arg("shift_x_m") = 0.0, py::arg("shift_y_m") = 0.0, py::arg("rotation_deg") = 0.0,
           py::arg("magnification_x") = 1.0, py::arg("magnification_y") = 1.0)
      .def_readwrite("shift_x_m", &geometry::Misregistration::shift_x_m)
      .def_readwrite("shift_y_m", &geometry::Misregistration::shift_y_m)
      .def_readwrite("rotation_deg", &geometry::Misregistration::rotation_deg)
      .def_readwrite("magnification_x", &geometry::Misregistration::magnification_x)
      .def_readwrite("magnification_y", &geometry::Misregistration::magnification_y)
      .def("is_identity", &geometry::Misregistration::is_identity);

  m.def("geometry", &geometry_maps, py::arg("config"),
        "The maps of `srtc geometry --out`: pupil, pupil_envelope, petals, valid_subapertures (map[iy, ix]), "
        "vdm_valid_indices (grid index iy + vdm_n_side ix), m4_positions (n_act x 2 [m]), m4_petal, and the pixel sizes.");
  m.def("calibrate", &calibrate, py::arg("config"), py::arg("out_dir"), py::arg("imat_cache_dir") = "",
        "`srtc calibrate CONFIG --out out_dir` (pipeline::calibrate; calibrate_angle_table, serial, for "
        "calibration.pupil: table): writes the calibration and returns its report (one dict per stage: name, "
        "status, message, time_s, rcond).");
  m.def("_validate_json", &validate_json, py::arg("config"), py::arg("cm_path"), py::arg("calibration_dir") = "",
        py::arg("rotation_deg") = py::none(), py::arg("out_dir") = "", py::arg("force_foreign") = false,
        py::arg("seeds") = 0, py::arg("dump_residuals") = "");
  m.def("imat", &imat, py::arg("config"), py::arg("method") = py::none(),
        "The synthetic IM of the VDM (`srtc imat`, pipeline::build_im): the datasets of imat-<hash>.h5 (v2s, kept, column_norms, "
        "reference, valid_subapertures, vdm_valid_indices) and its counts.");

  // CMs.
  py::class_<cm::CommandMatrix>(m, "CommandMatrix", "A CM with its provenance (s2m or s2c, float32).")
      .def(py::init<>())
      .def_readwrite("data", &cm::CommandMatrix::data)
      .def_property("kind", [](const cm::CommandMatrix& c) { return std::string(cm::to_string(c.kind)); },
                    [](cm::CommandMatrix& c, const std::string& k) { c.kind = kind_from(k); })
      .def_readwrite("rotation_deg", &cm::CommandMatrix::rotation_deg)
      .def_readwrite("misregistration", &cm::CommandMatrix::misregistration)
      .def_readwrite("alpha", &cm::CommandMatrix::alpha)
      .def_readwrite("alpha_f", &cm::CommandMatrix::alpha_f)
      .def_readwrite("n_modes", &cm::CommandMatrix::n_modes)
      .def_property(
          "fitting_mode", [](const cm::CommandMatrix& c) { return std::string(fitting::to_string(c.fitting_mode)); },
          [](cm::CommandMatrix& c, const std::string& t) {
            if (!fitting::parse(t, c.fitting_mode)) throw InvalidArgument("fitting_mode: expected fast or exact, got '" + t + "'");
          })
      .def_property(
          "calibration_pupil", [](const cm::CommandMatrix& c) { return std::string(calibration::to_string(c.calibration_pupil)); },
          [](cm::CommandMatrix& c, const std::string& t) { set_calibration_pupil(t, c.calibration_pupil); })
      .def_readwrite("config_hash", &cm::CommandMatrix::config_hash)
      .def_readwrite("srtc_version", &cm::CommandMatrix::srtc_version)
      .def_readwrite("table_hash", &cm::CommandMatrix::table_hash)
      .def_readwrite("table_lo_deg", &cm::CommandMatrix::table_lo_deg)
      .def_readwrite("table_hi_deg", &cm::CommandMatrix::table_hi_deg)
      .def_readwrite("table_weight", &cm::CommandMatrix::table_weight)
      .def_readwrite("table_domain_deg", &cm::CommandMatrix::table_domain_deg)
      .def_readwrite("table_mirrored", &cm::CommandMatrix::table_mirrored);

  py::class_<PyCmUpdater>(m, "CmUpdater",
                          "CMs of a calibration directory for any pupil angle and M4 mis-registration (`srtc cm`).")
      .def(py::init<const SrtcConfig&, const std::string&, const std::optional<std::string>&, bool>(), py::arg("config"),
           py::arg("calibration_dir"), py::arg("fitting_mode") = py::none(), py::arg("force_foreign") = false)
      .def("update", &PyCmUpdater::update, py::arg("rotation_deg"), py::arg("misregistration") = py::none(),
           py::arg("kind") = "modal", py::arg("nearest_only") = false,
           "The CM for the pupil at rotation_deg (added to the configuration's pupil.rotation_deg, as "
           "`srtc cm --rotation-deg`), M4 mis-registered by misregistration (a Misregistration, a dict, or None: "
           "the configuration's). Returns a read-only float32 numpy VIEW (rows x n_signals, column-major) of "
           "the updater's result buffer, not a copy: the next update of the same kind overwrites it in place "
           "(copy it to keep it). Its base keeps the buffer alive. The GIL is released during the "
           "update; concurrent updates of one updater run one after the other.")
      .def("write", &PyCmUpdater::write, py::arg("path"),
           "Writes the last CM as `srtc cm --out path` does (.fits: + _m2c.fits; .h5).")
      .def_property_readonly("command_matrix", &PyCmUpdater::last, py::return_value_policy::copy,
                             "The last CM with its provenance (a copy).")
      .def_property_readonly("last", &PyCmUpdater::last_array, "The last CM's view (None before the first update).")
      .def_property_readonly("m2c", [](const PyCmUpdater& u) -> const Eigen::MatrixXd& { return u.factory().calibration().m2c; },
                             py::return_value_policy::reference_internal, "Modal basis n_act x n_modes (read-only view).")
      .def_property_readonly("calibration_pupil", [](const PyCmUpdater& u) {
        return std::string(calibration::to_string(u.factory().calibration().calibration_pupil));
      })
      .def_property_readonly("petal_correction", [](const PyCmUpdater& u) { return u.factory().updater().petal_correction(); })
      .def_property_readonly("timing", [](const PyCmUpdater& u) { return timing_dict(u.made().timing); },
                             "Times of the last update [s].")
      .def_property_readonly("file_contents", [](const PyCmUpdater& u) { return contents_dict(u.factory().file_contents(u.made())); },
                             "Mask, reference and signal description of the last CM's file.");

  // Calibration.
  py::class_<cm::Calibration>(m, "Calibration", "The angle-independent calibration (calibration.h5).")
      .def(py::init<>())
      .def_readwrite("s2v", &cm::Calibration::s2v)
      .def_readwrite("m2c", &cm::Calibration::m2c)
      .def_readwrite("lambda_", &cm::Calibration::lambda)
      .def_property("v2p", [](const cm::Calibration& c) { return to_dict(c.v2p); },
                    [](cm::Calibration& c, const py::object& o) { c.v2p = sparse_from(o); })
      .def_property("pupil_grid_n", [](const cm::Calibration& c) { return c.pupil_grid.n; },
                    [](cm::Calibration& c, int n) { c.pupil_grid.n = n; })
      .def_property("pupil_grid_pixel_m", [](const cm::Calibration& c) { return c.pupil_grid.pixel_m; },
                    [](cm::Calibration& c, double p) { c.pupil_grid.pixel_m = p; })
      .def_property("q", [](const cm::Calibration& c) { return c.fitting.q; },
                    [](cm::Calibration& c, const Eigen::MatrixXf& q) { c.fitting.q = q; })
      .def_property("penalty", [](const cm::Calibration& c) { return c.fitting.penalty; },
                    [](cm::Calibration& c, const Eigen::VectorXd& p) { c.fitting.penalty = p; })
      .def_property("alpha_f", [](const cm::Calibration& c) { return c.fitting.alpha_f; },
                    [](cm::Calibration& c, double a) { c.fitting.alpha_f = a; })
      .def_property("scale_s", [](const cm::Calibration& c) { return c.fitting.scale_s; },
                    [](cm::Calibration& c, double s) { c.fitting.scale_s = s; })
      .def_property("rcond_g", [](const cm::Calibration& c) { return c.fitting.rcond; },
                    [](cm::Calibration& c, double r) { c.fitting.rcond = r; })
      .def_readwrite("alpha", &cm::Calibration::alpha)
      .def_property(
          "calibration_pupil", [](const cm::Calibration& c) { return std::string(calibration::to_string(c.calibration_pupil)); },
          [](cm::Calibration& c, const std::string& t) { set_calibration_pupil(t, c.calibration_pupil); })
      .def_readwrite("calibration_rotation_deg", &cm::Calibration::calibration_rotation_deg)
      .def_readwrite("config_hash", &cm::Calibration::config_hash)
      .def("check", &cm::Calibration::check);

  // Files.
  m.def("read_calibration",
        [](const std::string& dir, bool read_im) {
          io::CalibrationFile f = io::read_calibration(dir, read_im ? io::CalibrationParts::kAll : io::CalibrationParts::kNoIm);
          return py::make_tuple(std::move(f.calibration), extras_dict(f.extras), to_dict(f.provenance));
        },
        py::arg("dir"), py::arg("read_im") = true, "DIR/calibration.h5 -> (Calibration, extras dict, provenance dict).");
  m.def("write_calibration",
        [](const std::string& dir, const cm::Calibration& cal, const py::object& provenance, const py::object& extras) {
          io::write_calibration(dir, cal, provenance_from(provenance), extras_from(extras));
        },
        py::arg("dir"), py::arg("calibration"), py::arg("provenance"), py::arg("extras") = py::none(),
        "Writes DIR/calibration.h5 (atomic); provenance: a dict or a configuration hash.");
  m.def("read_cm", &io::read_cm, py::arg("path"), "A CM file (.fits or .h5) -> CommandMatrix.");
  m.def("read_cm_contents",
        [](const std::string& path, const cm::CommandMatrix& cm) { return contents_dict(io::read_cm_contents(path, cm)); },
        py::arg("path"), py::arg("cm"), "Mask, reference signals and signal description stored in a CM file.");
  m.def("write_cm",
        [](const std::string& path, const cm::CommandMatrix& cm, const Eigen::MatrixXd& m2c, const py::object& provenance,
           const py::object& contents) { io::write_cm(path, cm, m2c, provenance_from(provenance), contents_from(contents)); },
        py::arg("path"), py::arg("cm"), py::arg("m2c"), py::arg("provenance"), py::arg("contents") = py::none(),
        "Writes a CM (.fits: + _m2c.fits; .h5) atomically.");
  m.def("read_table_entry",
        [](const std::string& dir, double angle_deg, const std::string& table_hash) {
          return entry_dict(io::read_table_entry(dir, angle_deg, table_hash));
        },
        py::arg("dir"), py::arg("angle_deg"), py::arg("table_hash"), "One entry of an angle-table calibration.");
  m.def("write_table_entry",
        [](const std::string& dir, const py::dict& entry, const std::string& table_hash, const py::object& provenance) {
          calibration::TableEntry e;
          e.angle_deg = entry["angle_deg"].cast<double>();
          e.v2s = entry["v2s"].cast<Eigen::MatrixXf>();
          e.noise_variance = entry["noise_variance"].cast<Eigen::VectorXd>();
          e.reference = entry["reference"].cast<Eigen::VectorXd>();
          io::write_table_entry(dir, e, table_hash, provenance_from(provenance));
        },
        py::arg("dir"), py::arg("entry"), py::arg("table_hash"), py::arg("provenance"));
  m.def("table_entry_path", &io::table_entry_path, py::arg("dir"), py::arg("angle_deg"));
  m.def("float32_data_hash", &io::float32_data_hash, py::arg("m"), "M2CHASH of a float32 matrix.");

  py::class_<io::FitsImage>(m, "FitsImage")
      .def_readonly("data", &io::FitsImage::data)
      .def_property_readonly("header", [](const io::FitsImage& f) { return to_dict(f.header); })
      .def_readonly("bitpix", &io::FitsImage::bitpix);
  m.def("read_fits_image", &io::read_fits_image, py::arg("path"), "The primary 2-D image (float64) and its header.");
  m.def("read_fits_extension", &io::read_fits_extension, py::arg("path"), py::arg("extname"));
  m.def("write_fits_image",
        [](const std::string& path, const py::array& data, const py::object& header) {
          if (data.dtype().is(py::dtype::of<float>()))
            io::write_fits_image(path, data.cast<Eigen::MatrixXf>(), header_from(header));
          else
            io::write_fits_image(path, data.cast<Eigen::MatrixXd>(), header_from(header));
        },
        py::arg("path"), py::arg("data"), py::arg("header") = py::none(),
        "A 2-D image (float32 arrays as BITPIX -32, others -64), atomic, with checksums.");
  m.def("read_fits_cube",
        [](const std::string& path) {
          const io::FitsCube c = io::read_fits_cube(path);
          return py::make_tuple(cube_to_numpy(c.frames), to_dict(c.header));
        },
        py::arg("path"), "A 3-D primary HDU -> (cube (n_frames, ny, nx) float64, header).");
  m.def("write_fits_cube",
        [](const std::string& path, const py::array_t<double, py::array::c_style | py::array::forcecast>& cube,
           const py::object& header, bool float32) {
          io::write_fits_cube(path, frames_from(cube), header_from(header),
                              float32 ? io::FitsPixel::kFloat32 : io::FitsPixel::kFloat64);
        },
        py::arg("path"), py::arg("cube"), py::arg("header") = py::none(), py::arg("float32") = false);
  m.def("write_fits_table",
        [](const std::string& path, const std::string& extname, const std::vector<py::tuple>& columns,
           const py::object& header) {
          std::vector<io::FitsColumn> cols;
          for (const auto& c : columns)
            cols.push_back({c[0].cast<std::string>(), c[1].cast<std::string>(), c[2].cast<Eigen::VectorXd>()});
          io::write_fits_table(path, extname, cols, header_from(header));
        },
        py::arg("path"), py::arg("extname"), py::arg("columns"), py::arg("header") = py::none(),
        "A binary table of float64 columns [(name, unit, values), ...].");
  m.def("list_fits_hdus",
        [](const std::string& path) {
          py::list l;
          for (const auto& h : io::list_fits_hdus(path)) l.append(to_dict(h));
          return l;
        },
        py::arg("path"));
  m.def("read_hdf5", &read_hdf5, py::arg("path"),
        "Every dataset of an srtc HDF5 file by its stored type, the attributes as text, the provenance.");
  m.def("write_hdf5", &write_hdf5, py::arg("path"), py::arg("datasets"), py::arg("attributes") = py::none(),
        py::arg("provenance") = py::none(), "Datasets {name: array or CSC dict}, attributes {object: {key: value}}.");
  m.def("read_m4_positions", &io::read_m4_positions, py::arg("path"));
  m.def("read_m4_stiffness", [](const std::string& path) { return to_dict(io::read_m4_stiffness(path)); }, py::arg("path"));
  m.def("read_m4_influence",
        [](const std::string& path) {
          const dm::InfluenceCube c = io::read_m4_influence(path);
          py::dict d;
          d["pixel_m"] = c.pixel_m;
          d["origin_m"] = c.origin_m;
          d["maps"] = cube_to_numpy(c.maps);
          return d;
        },
        py::arg("path"));
  m.def("make_provenance", [](const std::string& hash, const std::map<std::string, std::string>& options) {
          return to_dict(io::make_provenance(hash, options));
        },
        py::arg("config_hash"), py::arg("options") = std::map<std::string, std::string>{});
  m.def("read_text_file", &io::read_text_file, py::arg("path"));
  m.def("write_text_file", &io::write_text_file, py::arg("path"), py::arg("text"), "Atomic text file.");

  // analyze.
  m.def("_analyze_json",
        [](const py::array_t<double, py::array::c_style | py::array::forcecast>& cube, const Eigen::MatrixXd& pupil,
           double pixel_scale_m, const std::string& unit, double wavelength_m, int psf_size, double loop_hz, int n_zernike) {
          io::AnalysisOptions o;
          o.pixel_scale_m = pixel_scale_m;
          o.unit = unit;
          o.wavelength_m = wavelength_m;
          o.psf_size = psf_size;
          o.loop_hz = loop_hz;
          o.n_zernike = n_zernike;
          return analyze_json(cube, pupil, o);
        },
        py::arg("cube"), py::arg("pupil"), py::arg("pixel_scale_m"), py::arg("unit"), py::arg("wavelength_m"),
        py::arg("psf_size"), py::arg("loop_hz"), py::arg("n_zernike"));
}
