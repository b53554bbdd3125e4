#include "srtc/io/hdf5.hpp"

#include <gtest/gtest.h>
#include <hdf5.h>

#include <filesystem>
#include <fstream>
#include <limits>
#include <random>

#include "srtc/core/error.hpp"
#include "temp_dir.hpp"

namespace srtc::io {
namespace {

using testing::TempDir;
using testing::io_error;

Eigen::SparseMatrix<double> random_sparse(int rows, int cols, double density, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<Eigen::Triplet<double>> t;
  for (int c = 0; c < cols; ++c)
    for (int r = 0; r < rows; ++r)
      if (u(rng) < density) t.emplace_back(r, c, u(rng) - 0.5);
  Eigen::SparseMatrix<double> m(rows, cols);
  m.setFromTriplets(t.begin(), t.end());
  return m;
}

TEST(Hdf5, RoundTripOfEveryKindWithProvenance) {
  TempDir dir;
  const std::string path = dir.file("calib.h5");
  // Non-square with distinct entries: a transposed or reshaped read cannot pass.
  const Eigen::MatrixXd v2s = Eigen::MatrixXd::Random(7, 5);
  const Eigen::MatrixXf s2m = Eigen::MatrixXf::Random(3, 11);
  const Eigen::VectorXd overlap = Eigen::VectorXd::LinSpaced(9, 0.0, 1.0);
  const Eigen::VectorXi valid = (Eigen::VectorXi(4) << 3, 1, 4, 1).finished();
  const std::vector<int> kept = {0, 2, 5};
  const auto c2p = random_sparse(40, 13, 0.1, 1);
  const Eigen::SparseMatrix<double> empty_sparse(6, 4);
  const Provenance prov = make_provenance("0123456789abcdef", {{"alpha", "0.1"}, {"stage", "imat"}});
  {
    Hdf5Writer w(path);
    w.write("v2s", v2s);
    w.write("cm/s2m", s2m);  // intermediate group created
    w.write("overlap", overlap);
    w.write("valid", valid);
    w.write("kept", kept);
    w.write("c2p", c2p);
    w.write("empty", empty_sparse);
    w.write("nothing", Eigen::MatrixXd(0, 3));
    w.set_provenance(prov);
    w.set_attribute("v2s", "unit", "slope per metre");
    w.set_attribute("v2s", "push_amplitude_m", 5e-8);
    w.set_attribute("", "n_modes", std::int64_t{4321});
    EXPECT_FALSE(std::filesystem::exists(path)) << "nothing at the final path before commit";
    w.commit();
  }
  EXPECT_EQ(dir.count(), 1) << "the temporary file was renamed";
  Hdf5Reader r(path);
  EXPECT_EQ(r.read_matrix("v2s"), v2s);  // bit-exact
  EXPECT_EQ(r.read_matrix_f32("cm/s2m"), s2m);
  EXPECT_EQ(r.read_vector("overlap"), overlap);
  EXPECT_EQ(r.read_vector_int("valid"), valid);
  EXPECT_EQ(r.read_vector_int("kept"), Eigen::Map<const Eigen::VectorXi>(kept.data(), 3));
  const auto c2p_back = r.read_sparse("c2p");
  EXPECT_EQ(c2p_back.rows(), 40);
  EXPECT_EQ(c2p_back.nonZeros(), c2p.nonZeros());
  EXPECT_EQ(Eigen::MatrixXd(c2p_back), Eigen::MatrixXd(c2p));
  EXPECT_EQ(r.read_sparse("empty").rows(), 6);
  EXPECT_EQ(r.read_sparse("empty").nonZeros(), 0);
  EXPECT_EQ(r.read_matrix("nothing").cols(), 3);

  const Provenance back = r.provenance();
  EXPECT_EQ(back.srtc_version, prov.srtc_version);
  EXPECT_EQ(back.git_revision, prov.git_revision);
  EXPECT_EQ(back.created_utc, prov.created_utc);
  EXPECT_EQ(back.config_hash, prov.config_hash);
  EXPECT_EQ(back.options, prov.options);
  EXPECT_EQ(r.string_attribute("v2s", "unit"), "slope per metre");
  EXPECT_EQ(r.double_attribute("v2s", "push_amplitude_m"), 5e-8);
  EXPECT_EQ(r.int_attribute("", "n_modes"), 4321);
  EXPECT_TRUE(r.has_attribute("/", "config_hash"));
  EXPECT_FALSE(r.has_attribute("", "nope"));

  const auto list = r.list_datasets();
  std::vector<std::string> names;
  for (const auto& d : list) names.push_back(d.name);
  // Creation order; the CSC group's members are not listed separately.
  EXPECT_EQ(names, (std::vector<std::string>{"v2s", "cm", "cm/s2m", "overlap", "valid", "kept", "c2p", "empty", "nothing"}));
  EXPECT_EQ(list[0].type, "float64");
  EXPECT_EQ(list[0].shape, (std::vector<std::int64_t>{7, 5}));
  EXPECT_EQ(list[1].kind, "group");
  EXPECT_EQ(list[2].type, "float32");
  EXPECT_EQ(list[6].kind, "sparse");
  EXPECT_EQ(list[6].shape, (std::vector<std::int64_t>{40, 13}));
  EXPECT_EQ(list[6].nnz, c2p.nonZeros());
}

TEST(Hdf5, StoredRowMajorSoH5pyReadsShapeRowsCols) {
  // Read with the raw C API: dims must be (R, C) and element [i][j] == M(i, j).
  TempDir dir;
  const std::string path = dir.file("m.h5");
  Eigen::MatrixXd m(2, 3);
  m << 1, 2, 3, 4, 5, 6;
  {
    Hdf5Writer w(path);
    w.write("m", m);
    w.commit();
  }
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  const hid_t ds = H5Dopen2(f, "m", H5P_DEFAULT);
  const hid_t space = H5Dget_space(ds);
  hsize_t dims[2] = {};
  ASSERT_EQ(H5Sget_simple_extent_ndims(space), 2);
  H5Sget_simple_extent_dims(space, dims, nullptr);
  EXPECT_EQ(dims[0], 2u);
  EXPECT_EQ(dims[1], 3u);
  double raw[6] = {};
  H5Dread(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, raw);
  EXPECT_EQ(raw[1], 2.0);  // row 0, column 1 (C order)
  EXPECT_EQ(raw[3], 4.0);  // row 1, column 0
  H5Sclose(space);
  H5Dclose(ds);
  H5Fclose(f);
}

TEST(Hdf5, LargeMatrixWrittenInBlocks) {
  // More rows than one write block (2^18 elements / 3 columns), so several hyperslabs are written.
  TempDir dir;
  const Eigen::MatrixXf m = Eigen::MatrixXf::Random(100000, 3);
  {
    Hdf5Writer w(dir.file("big.h5"));
    w.write("m", m);
    w.commit();
  }
  EXPECT_EQ(Hdf5Reader(dir.file("big.h5")).read_matrix_f32("m"), m);
}

TEST(Hdf5, TypeShapeAndNameMismatchesAreClear) {
  TempDir dir;
  const std::string path = dir.file("t.h5");
  {
    Hdf5Writer w(path);
    w.write("v2s", Eigen::MatrixXf::Zero(4, 3).eval());
    w.write("m", Eigen::MatrixXd::Zero(4, 3).eval());
    w.write("v", Eigen::VectorXd::Zero(4).eval());
    w.write("s", random_sparse(4, 3, 0.5, 2));
    w.commit();
  }
  Hdf5Reader r(path);
  EXPECT_NE(io_error([&] { r.read_matrix("v2s"); }).find("dataset v2s in " + path + ": expected float64, got float32"),
            std::string::npos);
  EXPECT_NE(io_error([&] { r.read_matrix("m", 3, 4); }).find("expected shape (3, 4), got (4, 3)"), std::string::npos);
  EXPECT_NE(io_error([&] { r.read_matrix("v"); }).find("expected a 2-D dataset, got (4,)"), std::string::npos);
  EXPECT_NE(io_error([&] { r.read_vector_int("v"); }).find("expected integer, got float64"), std::string::npos);
  EXPECT_NE(io_error([&] { r.read_matrix("missing"); }).find("dataset missing: not found"), std::string::npos);
  EXPECT_NE(io_error([&] { r.read_sparse("m"); }).find("expected a sparse CSC group"), std::string::npos);
  EXPECT_NE(io_error([&] { r.read_matrix("s"); }).find("not a dataset"), std::string::npos);
  EXPECT_NE(io_error([&] { r.provenance(); }).find("no srtc provenance"), std::string::npos);
  EXPECT_TRUE(r.has("m"));
  EXPECT_FALSE(r.has("missing"));
}

TEST(Hdf5, MissingNotHdf5TruncatedAndCorruptFilesAreRefused) {
  TempDir dir;
  EXPECT_NE(io_error([&] { Hdf5Reader r(dir.file("none.h5")); }).find("file not found"), std::string::npos);
  {
    std::ofstream(dir.file("text.h5")) << "not hdf5 at all";
  }
  EXPECT_NE(io_error([&] { Hdf5Reader r(dir.file("text.h5")); }).find("not an HDF5 file"), std::string::npos);

  const std::string path = dir.file("full.h5");
  const Eigen::MatrixXd m = Eigen::MatrixXd::Random(300, 200);
  {
    Hdf5Writer w(path);
    w.write("m", m);
    w.set_provenance(make_provenance("0000000000000000"));
    w.commit();
  }
  const auto size = std::filesystem::file_size(path);
  std::string bytes(size, '\0');
  std::ifstream(path, std::ios::binary).read(bytes.data(), static_cast<std::streamsize>(size));

  // Truncated: the end of the file (and the data) missing.
  const std::string cut = dir.file("cut.h5");
  std::ofstream(cut, std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(size / 2));
  const std::string msg = io_error([&] {
    Hdf5Reader r(cut);
    r.read_matrix("m");
  });
  EXPECT_NE(msg.find("truncated or corrupt"), std::string::npos) << msg;

  // Corrupt data in the middle: the Fletcher-32 checksum of the chunk catches it.
  std::string flipped = bytes;
  for (std::size_t i = size / 2; i < size / 2 + 64; ++i) flipped[i] = static_cast<char>(~flipped[i]);
  const std::string bad = dir.file("bad.h5");
  std::ofstream(bad, std::ios::binary).write(flipped.data(), static_cast<std::streamsize>(size));
  const std::string msg2 = io_error([&] {
    Hdf5Reader r(bad);
    r.read_matrix("m");
  });
  EXPECT_NE(msg2.find("truncated or corrupt"), std::string::npos) << msg2;
}

TEST(Hdf5, AbandonedWriterLeavesNoFile) {
  TempDir dir;
  const std::string path = dir.file("x.h5");
  try {
    Hdf5Writer w(path);
    w.write("a", Eigen::MatrixXd::Ones(10, 10).eval());
    throw std::runtime_error("failure mid-write");
  } catch (const std::runtime_error&) {
  }
  EXPECT_EQ(dir.count(), 0) << "neither the file nor its temporary remains";

  // An existing file survives a failed rewrite unchanged.
  {
    Hdf5Writer w(path);
    w.write("a", Eigen::MatrixXd::Constant(2, 2, 1.0).eval());
    w.commit();
  }
  try {
    Hdf5Writer w(path);
    w.write("a", Eigen::MatrixXd::Constant(2, 2, 2.0).eval());
    w.write("a", Eigen::MatrixXd::Constant(2, 2, 3.0).eval());  // duplicate name: IoError
    w.commit();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("already written"), std::string::npos);
  }
  EXPECT_EQ(Hdf5Reader(path).read_matrix("a")(0, 0), 1.0);
  EXPECT_EQ(dir.count(), 1);
}

TEST(Hdf5, WriterNeedsAnExistingFolder) {
  EXPECT_NE(io_error([] { Hdf5Writer w("/nonexistent-folder/x.h5"); }).find("the folder must exist"), std::string::npos);
}

}  // namespace
}  // namespace srtc::io

namespace srtc::io {
namespace {

/// A file with one dataset `name` of the given dims, created with the raw C API and, unless
/// write_data, never written (HDF5 would return fill values for every unwritten chunk).
void write_raw_dataset(const std::string& path, const char* name, std::vector<hsize_t> dims, bool chunked,
                       const std::vector<double>* data = nullptr) {
  const hid_t f = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  const hid_t space = H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr);
  const hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
  if (chunked) {
    std::vector<hsize_t> chunk(dims.size(), 16);
    H5Pset_chunk(dcpl, static_cast<int>(chunk.size()), chunk.data());
  }
  const hid_t ds = H5Dcreate2(f, name, H5T_IEEE_F64LE, space, H5P_DEFAULT, dcpl, H5P_DEFAULT);
  if (data) H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, data->data());
  H5Dclose(ds);
  H5Pclose(dcpl);
  H5Sclose(space);
  H5Fclose(f);
}

// A corrupt or hostile file that declares a huge dataset used to end in std::bad_alloc (exit 70,
// "internal error") or in gigabytes of fill values; it is refused before anything is allocated.
TEST(Hdf5, DeclaredShapesBeyondMemoryOrBeyondTheStoredDataAreRefused) {
  TempDir dir;
  const std::string huge = dir.file("huge.h5");
  write_raw_dataset(huge, "s2v", {hsize_t(1) << 24, hsize_t(1) << 24}, true);  // 2 PB declared
  const std::string m1 = io_error([&] { Hdf5Reader(huge).read_matrix("s2v"); });
  EXPECT_NE(m1.find("s2v"), std::string::npos) << m1;
  EXPECT_NE(m1.find("GB"), std::string::npos) << m1;
  const std::string hollow = dir.file("hollow.h5");
  write_raw_dataset(hollow, "s2v", {4096, 4096}, true);  // 128 MB declared, nothing written
  const std::string m2 = io_error([&] { Hdf5Reader(hollow).read_matrix("s2v"); });
  EXPECT_NE(m2.find("never completely written"), std::string::npos) << m2;
  const std::string vec = dir.file("vector.h5");
  write_raw_dataset(vec, "lambda", {hsize_t(1) << 40}, true);
  EXPECT_NE(io_error([&] { Hdf5Reader(vec).read_vector("lambda"); }).find("lambda"), std::string::npos);
}

TEST(Hdf5, NonFiniteValuesAreRefusedWithTheirIndex) {
  TempDir dir;
  const std::string path = dir.file("nan.h5");
  std::vector<double> data(3 * 5, 1.0);
  data[2 * 5 + 4] = std::numeric_limits<double>::infinity();  // row 2, column 4
  write_raw_dataset(path, "m", {3, 5}, false, &data);
  const std::string m = io_error([&] { Hdf5Reader(path).read_matrix("m"); });
  EXPECT_NE(m.find("(2, 4)"), std::string::npos) << m;
  EXPECT_NE(m.find("inf"), std::string::npos) << m;
  const std::string vpath = dir.file("nanvec.h5");
  std::vector<double> v(6, 0.5);
  v[5] = std::numeric_limits<double>::quiet_NaN();
  write_raw_dataset(vpath, "v", {6}, false, &v);
  const std::string mv = io_error([&] { Hdf5Reader(vpath).read_vector("v"); });
  EXPECT_NE(mv.find("[5]"), std::string::npos) << mv;
  // The same values, finite, read back.
  v[5] = 2.0;
  write_raw_dataset(vpath, "v", {6}, false, &v);
  EXPECT_EQ(Hdf5Reader(vpath).read_vector("v")(5), 2.0);
}

}  // namespace
}  // namespace srtc::io
