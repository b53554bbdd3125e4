// `srtc calibrate --angle-table` + `srtc cm` on a table, end to end on the tiny system (16 x 16
// subapertures): the entries and their provenance, resume, the per-angle CM (interpolated,
// mirrored, nearest-entry fallback), refusals, and the 2-rank MPI build giving the same files.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "srtc/core/error.hpp"
#include "srtc/io/calibration_files.hpp"
#include "srtc/io/config.hpp"
#include "testing/cli_runner.hpp"
#include "srtc/io/hdf5.hpp"

namespace {
namespace fs = std::filesystem;

struct TinyTable {
  fs::path dir, cfg, cal;
  int calibrate_rc = -1;
  std::string calibrate_output;
  TinyTable() {
    dir = fs::temp_directory_path() / ("srtc_cli_table_" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    cfg = dir / "tiny.yaml";
    std::ofstream(cfg) << "name: tiny\nwfs:\n  n_subapertures: 16\nm4:\n  pitch_m: 2.8125\n  actuators_per_petal: 28\n";
    cal = dir / "table";
    calibrate_rc = run("calibrate " + cfg.string() + " --angle-table 0:30:10 --out " + cal.string());
    calibrate_output = output();
  }
  ~TinyTable() { fs::remove_all(dir); }
  int run(const std::string& args, const std::string& prefix = "") const {
    return srtc::testing::run_cli(SRTC_CLI, args, dir / "out.txt", prefix);
  }
  std::string output() const { return srtc::testing::read_text(dir / "out.txt"); }
};
const TinyTable& tiny() {
  static TinyTable t;
  return t;
}

TEST(CliTable, BuildsEveryEntryWithItsProvenance) {
  const TinyTable& t = tiny();
  ASSERT_EQ(t.calibrate_rc, 0) << t.calibrate_output;
  const auto [cal, extras, provenance] = srtc::io::read_calibration(t.cal.string());
  EXPECT_EQ(cal.calibration_pupil, srtc::calibration::CalibrationPupil::kTable);
  ASSERT_TRUE(extras.table);
  EXPECT_EQ(extras.table->angles_deg, (std::vector<double>{0, 10, 20, 30}));
  EXPECT_EQ(extras.table->period_deg, 60.0);
  EXPECT_TRUE(extras.table->mirror);
  EXPECT_GE(extras.table->im_periodic_relative, 0.0);
  EXPECT_LT(extras.table->im_periodic_relative, 1e-10);
  EXPECT_LT(extras.table->im_mirror_relative, 1e-5);
  for (double a : extras.table->angles_deg) {
    EXPECT_TRUE(srtc::io::table_entry_done(t.cal.string(), a, extras.table->hash)) << a;
    const srtc::calibration::TableEntry e = srtc::io::read_table_entry(t.cal.string(), a, extras.table->hash);
    EXPECT_EQ(e.v2s.rows(), cal.n_signals());
    EXPECT_EQ(e.v2s.cols(), cal.n_vdm());
  }
  EXPECT_THROW(srtc::io::read_table_entry(t.cal.string(), 10.0, "another"), srtc::IoError);
  // No temporary file left behind.
  for (const auto& f : fs::directory_iterator(t.cal / "table")) EXPECT_EQ(f.path().extension(), ".h5") << f.path();
}

TEST(CliTable, ResumesAndRebuildsOnlyMissingEntries) {
  const TinyTable& t = tiny();
  ASSERT_EQ(t.calibrate_rc, 0);
  const fs::path copy = t.dir / "resume";
  fs::copy(t.cal, copy, fs::copy_options::recursive);
  fs::remove(srtc::io::table_entry_path(copy.string(), 20.0));
  const auto before = fs::last_write_time(srtc::io::table_entry_path(copy.string(), 10.0));
  ASSERT_EQ(t.run("--json calibrate " + t.cfg.string() + " --angle-table 0:30:10 --out " + copy.string()), 0) << t.output();
  EXPECT_NE(t.output().find("\"entries_built_rank0\": 1"), std::string::npos) << t.output();
  EXPECT_NE(t.output().find("\"entries_resumed_rank0\": 3"), std::string::npos) << t.output();
  EXPECT_EQ(fs::last_write_time(srtc::io::table_entry_path(copy.string(), 10.0)), before);
  EXPECT_TRUE(fs::exists(srtc::io::table_entry_path(copy.string(), 20.0)));
}

TEST(CliTable, CmAtAnyAngleRecordsItsEntries) {
  const TinyTable& t = tiny();
  ASSERT_EQ(t.calibrate_rc, 0);
  const fs::path out = t.dir / "cm17.h5";
  ASSERT_EQ(t.run("cm " + t.cfg.string() + " --calibration " + t.cal.string() + " --rotation-deg 17 --nearest-first --out " +
                  out.string()),
            0)
      << t.output();
  const srtc::cm::CommandMatrix cm = srtc::io::read_cm(out.string());
  EXPECT_FALSE(cm.table_hash.empty());
  EXPECT_DOUBLE_EQ(cm.table_lo_deg, 10.0);
  EXPECT_DOUBLE_EQ(cm.table_hi_deg, 20.0);
  EXPECT_NEAR(cm.table_weight, 0.7, 1e-12);
  EXPECT_FALSE(cm.table_mirrored);
  EXPECT_TRUE(cm.data.allFinite());
  const srtc::cm::CommandMatrix near = srtc::io::read_cm((t.dir / "cm17_nearest.h5").string());
  EXPECT_DOUBLE_EQ(near.table_weight, 0.0);
  EXPECT_DOUBLE_EQ(near.table_lo_deg, 20.0);
  EXPECT_GT((near.data - cm.data).norm(), 0.0);
  // The CM file holds the reference of its angle (here the 20 deg entry's), not the first entry's
  // that calibration.h5 keeps, and the table's valid subapertures.
  {
    const srtc::io::CalibrationExtras extras =
        srtc::io::read_calibration(t.cal.string(), srtc::io::CalibrationParts::kNoIm).extras;
    const srtc::calibration::TableEntry e20 = srtc::io::read_table_entry(t.cal.string(), 20.0, cm.table_hash);
    srtc::io::Hdf5Reader r((t.dir / "cm17_nearest.h5").string());
    const Eigen::VectorXd ref = r.read_vector("reference_signals");
    EXPECT_EQ(ref, e20.reference);
    EXPECT_GT((ref - *extras.reference).norm(), 0.0) << "the 0 deg reference was written";
    EXPECT_EQ(r.read_matrix("valid_subapertures"), *extras.valid_subapertures);
    EXPECT_EQ(2 * r.int_attribute("/", "n_subapertures"), near.n_signals());
  }
  // 43 deg is the mirror image of 17 deg; a FITS CM carries the same record.
  const fs::path fits = t.dir / "cm43.fits";
  ASSERT_EQ(t.run("cm " + t.cfg.string() + " --calibration " + t.cal.string() + " --rotation-deg 43 --out " + fits.string()), 0)
      << t.output();
  const srtc::cm::CommandMatrix m = srtc::io::read_cm(fits.string());
  EXPECT_TRUE(m.table_mirrored);
  EXPECT_NEAR(m.table_domain_deg, 17.0, 1e-9);
  EXPECT_EQ(m.table_hash, cm.table_hash);
  // --nearest-first needs a table; angles outside a sub-range table are refused by srtc cm.
  const fs::path sub = t.dir / "sub";
  ASSERT_EQ(t.run("calibrate " + t.cfg.string() + " --angle-table 0:10:10 --out " + sub.string()), 0) << t.output();
  EXPECT_EQ(t.run("cm " + t.cfg.string() + " --calibration " + sub.string() + " --rotation-deg 17 --out " +
                  (t.dir / "x.h5").string()),
            3)
      << t.output();
  EXPECT_NE(t.output().find("outside"), std::string::npos) << t.output();
}

// A FITS table CM validates with its calibration directory (m2c is then read from the CM's own
// _m2c.fits, not from calibration.h5 where it is float64).
TEST(CliTable, AFitsTableCmValidatesWithItsCalibration) {
  const TinyTable& t = tiny();
  ASSERT_EQ(t.calibrate_rc, 0);
  const fs::path fits = t.dir / "cm23.fits";
  ASSERT_EQ(t.run("cm " + t.cfg.string() + " --calibration " + t.cal.string() + " --rotation-deg 23 --out " + fits.string()), 0)
      << t.output();
  const int rc = t.run("validate " + t.cfg.string() + " --cm " + fits.string() + " --calibration " + t.cal.string() +
                       " --frames 24 --out " + (t.dir / "val23").string());
  EXPECT_TRUE(rc == 0 || rc == 6) << rc << t.output();
  EXPECT_TRUE(fs::exists(t.dir / "val23" / "summary.json")) << t.output();
}

TEST(CliTable, RefusesBadTablesWithTheRule) {
  const TinyTable& t = tiny();
  EXPECT_EQ(t.run("calibrate " + t.cfg.string() + " --angle-table 0:45:5 --out " + (t.dir / "bad").string()), 3);
  EXPECT_NE(t.output().find("fundamental domain"), std::string::npos) << t.output();
  EXPECT_EQ(t.run("calibrate " + t.cfg.string() + " --angle-table 0:30 --out " + (t.dir / "bad").string()), 3);
  EXPECT_EQ(t.run("calibrate " + t.cfg.string() + " --angle-table 0:30:nan --out " + (t.dir / "bad").string()), 3);
  EXPECT_FALSE(fs::exists(t.dir / "bad" / "calibration.h5"));
  // A missing segment breaks the symmetry: the domain widens and 0:45:45 is accepted.
  const fs::path asym = t.dir / "asym.yaml";
  std::ofstream(asym) << "name: tiny\nwfs:\n  n_subapertures: 16\nm4:\n  pitch_m: 2.8125\n  actuators_per_petal: 28\n"
                      << "pupil:\n  missing_segments: [3]\n";
  ASSERT_EQ(t.run("calibrate " + asym.string() + " --angle-table 0:45:45 --out " + (t.dir / "asym").string()), 0)
      << t.output();
  EXPECT_NE(t.output().find("widens"), std::string::npos) << t.output();
}

TEST(CliTable, TwoMpiRanksWriteTheSameEntriesAsTheSerialBuild) {
  const TinyTable& t = tiny();
  ASSERT_EQ(t.calibrate_rc, 0);
  if (std::system("command -v mpirun > /dev/null 2>&1") != 0) GTEST_SKIP() << "mpirun not installed";
  if (t.run("info") != 0 || t.output().find("MPI: yes") == std::string::npos) GTEST_SKIP() << "srtc built without MPI";
  const fs::path mpi = t.dir / "mpi";
  // Under AddressSanitizer the ranks run without leak detection: Open MPI 4.1 leaves ~120 KB of
  // its runtime allocated at MPI_Finalize in components it has already dlclose()d, whose frames
  // LeakSanitizer cannot name, so no suppression matches them (memory errors are still fatal).
#if defined(__SANITIZE_ADDRESS__)
  const std::string no_leaks = "ASAN_OPTIONS=${ASAN_OPTIONS}:detect_leaks=0 ";
#else
  const std::string no_leaks;
#endif
  ASSERT_EQ(t.run("calibrate " + t.cfg.string() + " --angle-table 0:30:10 --out " + mpi.string(),
                  no_leaks + "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 mpirun --oversubscribe -np 2 "),
            0)
      << t.output();
  EXPECT_NE(t.output().find("rank 0 of 2"), std::string::npos) << t.output();
  const auto [serial, serial_x, serial_provenance] = srtc::io::read_calibration(t.cal.string());
  const auto [par, mpi_x, mpi_provenance] = srtc::io::read_calibration(mpi.string());
  EXPECT_EQ(serial_x.table->hash, mpi_x.table->hash);
  // The entries are the same to the float32 rounding of the optical model: bit for bit on an
  // idle machine, but FFTW_MEASURE picks its plans by timing, so on a loaded one the ranks and
  // the serial build may run other (equally exact) FFT algorithms (measured: noise variance
  // 1e-11 relative, single float32 rounding flips in v2s). The reconstructor of calibration.h5
  // agrees to the round-off of a BLAS with another thread count under mpirun, amplified by the
  // conditioning of the normal matrix.
  EXPECT_LT((serial.s2v - par.s2v).norm() / serial.s2v.norm(), 1e-6);  // measured 3e-11 idle
  for (double a : serial_x.table->angles_deg) {
    srtc::io::Hdf5Reader rs(srtc::io::table_entry_path(t.cal.string(), a)), rm(srtc::io::table_entry_path(mpi.string(), a));
    const Eigen::MatrixXf gs = rs.read_matrix_f32("v2s"), gm = rm.read_matrix_f32("v2s");
    EXPECT_LT((gs - gm).norm() / gs.norm(), 1e-6) << a;
    const Eigen::VectorXd ns = rs.read_vector("noise_variance"), nm = rm.read_vector("noise_variance");
    // float32 FFTs of other plans: measured 1e-11 idle, 2.5e-8 in the -O1 sanitizer build.
    EXPECT_LT((ns - nm).norm() / ns.norm(), 1e-7) << a;
  }
}

}  // namespace
