// Issue 11, failures 1 and 4: a write that fails at any stage (a full disk) leaves the previous
// file byte-identical, no temporary file behind, and an IoError naming the file and the cause.
// Every srtc writer (text/JSON, HDF5, FITS image / image + extensions / table / cube) is driven
// through every stage of the fault-injection hook (atomic_file.hpp), through every single write
// operation of a file (write:1, write:2, ... until the write succeeds), and through a real full
// file system (a small tmpfs, where this process may mount one).
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/mount.h>
#include <sys/statvfs.h>
#include <sys/wait.h>
#include <unistd.h>

#include <Eigen/SparseCore>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "srtc/core/error.hpp"
#include "srtc/io/atomic_file.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/hdf5.hpp"

namespace {

namespace fs = std::filesystem;
using srtc::IoError;
namespace io = srtc::io;

struct Folder {
  fs::path path;
  Folder() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    path = fs::temp_directory_path() /
           ("srtc_rel_" + std::to_string(::getpid()) + "_" + info->test_suite_name() + "." + info->name());
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~Folder() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

std::string bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

/// Names of the entries of dir that look like temporaries ("<name>.tmp.<...>").
std::vector<std::string> temporaries(const fs::path& dir) {
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().filename().string().find(".tmp.") != std::string::npos) out.push_back(e.path().filename().string());
  return out;
}

/// Restores "no injection" however a test ends.
struct NoInjectionAfter {
  ~NoInjectionAfter() { io::set_fault_injection(""); }
};

/// One srtc writer: write(path, version) writes a file whose content depends on version;
/// check(path, version) reads it back with srtc's reader.
struct Writer {
  std::string name;
  bool has_flush;  // the writer has a library flush step (text files have none)
  std::function<void(const std::string&, int)> write;
  std::function<void(const std::string&, int)> check;
};

std::vector<Writer> writers() {
  std::vector<Writer> w;
  w.push_back({"text", false,
               [](const std::string& p, int v) { io::write_text_file(p, std::string(20000, static_cast<char>('a' + v))); },
               [](const std::string& p, int v) {
                 EXPECT_EQ(io::read_text_file(p), std::string(20000, static_cast<char>('a' + v)));
               }});
  w.push_back({"hdf5", true,
               [](const std::string& p, int v) {
                 io::Hdf5Writer h(p);
                 h.write("group/m", Eigen::MatrixXd(Eigen::MatrixXd::Constant(300, 70, v)));
                 h.write("f", Eigen::MatrixXf(Eigen::MatrixXf::Constant(20, 30, static_cast<float>(v))));
                 h.write("v", Eigen::VectorXd(Eigen::VectorXd::Constant(50, v)));
                 h.write("i", std::vector<int>{v, v + 1, v + 2});
                 Eigen::SparseMatrix<double> s(40, 30);
                 s.insert(3, 4) = v;
                 s.insert(20, 7) = 2.0 * v;
                 h.write("s", s);
                 h.set_attribute("", "version", static_cast<std::int64_t>(v));
                 h.set_attribute("v", "unit", "m");
                 h.set_attribute("", "scale", 0.5 * v);
                 h.commit();
               },
               [](const std::string& p, int v) {
                 io::Hdf5Reader r(p);
                 EXPECT_EQ(r.int_attribute("", "version"), v);
                 EXPECT_EQ(r.read_matrix("group/m")(299, 69), v);
                 EXPECT_EQ(r.read_sparse("s").coeff(20, 7), 2.0 * v);
               }});
  w.push_back({"fits_image", true,
               [](const std::string& p, int v) {
                 io::FitsHeader h;
                 h.set("VERSION", static_cast<std::int64_t>(v), "test version");
                 io::write_fits_image(p, Eigen::MatrixXd(Eigen::MatrixXd::Constant(60, 50, v)), h);
               },
               [](const std::string& p, int v) {
                 const io::FitsImage img = io::read_fits_image(p);
                 EXPECT_EQ(img.header.get_int("VERSION"), v);
                 EXPECT_EQ(img.data(59, 49), v);
               }});
  w.push_back({"fits_extensions", true,
               [](const std::string& p, int v) {
                 io::FitsImageExtension e;
                 e.extname = "M2C";
                 e.data = Eigen::MatrixXd::Constant(30, 10, 2.0 * v);
                 io::write_fits_image(p, Eigen::MatrixXf(Eigen::MatrixXf::Constant(10, 40, static_cast<float>(v))), io::FitsHeader{}, {e});
               },
               [](const std::string& p, int v) {
                 EXPECT_EQ(io::read_fits_image(p).data(9, 39), v);
                 EXPECT_EQ(io::read_fits_extension(p, "M2C").data(29, 9), 2.0 * v);
               }});
  w.push_back({"fits_table", true,
               [](const std::string& p, int v) {
                 io::write_fits_table(p, "ACTUATORS", {{"x", "m", Eigen::VectorXd::Constant(500, v)}}, io::FitsHeader{});
               },
               [](const std::string& p, int) { EXPECT_EQ(io::list_fits_hdus(p).size(), 2u); }});
  w.push_back({"fits_cube", true,
               [](const std::string& p, int v) {
                 io::write_fits_cube(p, std::vector<Eigen::ArrayXXd>(3, Eigen::ArrayXXd::Constant(40, 40, v)));
               },
               [](const std::string& p, int v) {
                 const io::FitsCube c = io::read_fits_cube(p);
                 ASSERT_EQ(c.frames.size(), 3u);
                 EXPECT_EQ(c.frames[2](39, 39), v);
               }});
  return w;
}

TEST(AtomicWrites, EveryStageFailureLeavesThePreviousFileAndNoTemporary) {
  NoInjectionAfter reset;
  Folder dir;
  for (const Writer& w : writers()) {
    const std::string path = (dir.path / (w.name + ".out")).string();
    w.write(path, 1);
    const std::string before = bytes(path);
    ASSERT_FALSE(before.empty()) << w.name;
    for (const std::string stage : {"open", "write", "flush", "close", "fsync", "rename"}) {
      if (stage == "flush" && !w.has_flush) continue;
      SCOPED_TRACE(w.name + " at " + stage);
      io::set_fault_injection(stage);
      std::string message;
      try {
        w.write(path, 2);
      } catch (const IoError& e) {
        message = e.what();
      }
      io::set_fault_injection("");
      EXPECT_NE(message.find(path), std::string::npos) << message;
      EXPECT_NE(message.find("No space left on device"), std::string::npos) << message;
      EXPECT_NE(message.find("is unchanged"), std::string::npos) << message;
      EXPECT_EQ(bytes(path), before) << "the previous file was changed";
      EXPECT_TRUE(temporaries(dir.path).empty()) << temporaries(dir.path).front();
      w.check(path, 1);
    }
    w.write(path, 3);  // and a write without fault succeeds afterwards
    w.check(path, 3);
  }
}

TEST(AtomicWrites, EverySingleWriteOperationIsChecked) {
  // write:n fails the n-th write operation; every n up to the file's last operation must fail
  // cleanly, then the first n past it writes the whole file.
  NoInjectionAfter reset;
  Folder dir;
  for (const Writer& w : writers()) {
    const std::string path = (dir.path / (w.name + ".out")).string();
    w.write(path, 1);
    const std::string before = bytes(path);
    int n = 1;
    for (; n < 2000; ++n) {
      io::set_fault_injection("write:" + std::to_string(n));
      bool failed = false;
      try {
        w.write(path, 2);
      } catch (const IoError& e) {
        failed = true;
        EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
      }
      io::set_fault_injection("");
      if (!failed) break;
      ASSERT_EQ(bytes(path), before) << w.name << " write:" << n;
      ASSERT_TRUE(temporaries(dir.path).empty()) << w.name << " write:" << n;
    }
    EXPECT_GT(n, 1) << w.name << ": no write operation was ever injected";
    EXPECT_LT(n, 2000) << w.name;
    w.check(path, 2);
    std::cout << "[ writes   ] " << w.name << ": " << n - 1 << " write operations, each one failed cleanly\n";
  }
}

TEST(AtomicWrites, FolderSyncFailureComesAfterACompleteRename) {
  NoInjectionAfter reset;
  Folder dir;
  const std::string path = (dir.path / "a.txt").string();
  io::write_text_file(path, "old");
  io::set_fault_injection("dirsync");
  try {
    io::write_text_file(path, "new");
    ADD_FAILURE() << "no error";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("complete in place"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("No space left on device"), std::string::npos) << e.what();
  }
  EXPECT_EQ(bytes(path), "new");
  EXPECT_TRUE(temporaries(dir.path).empty());
}

TEST(AtomicWrites, WrongFaultSpecificationsAreRefused) {
  NoInjectionAfter reset;
  for (const char* bad : {"bogus", "write:0", "write:x", "write:", "fsync:-1"}) {
    try {
      io::set_fault_injection(bad);
      ADD_FAILURE() << bad;
    } catch (const srtc::InvalidArgument& e) {
      EXPECT_NE(std::string(e.what()).find("SRTC_FAULT_INJECT"), std::string::npos) << e.what();
    }
  }
  io::set_fault_injection("rename:2");  // the second rename only
  Folder dir;
  const std::string path = (dir.path / "a.txt").string();
  EXPECT_NO_THROW(io::write_text_file(path, "1"));
  EXPECT_THROW(io::write_text_file(path, "2"), IoError);
  EXPECT_NO_THROW(io::write_text_file(path, "3"));
  EXPECT_EQ(bytes(path), "3");
}

TEST(AtomicWrites, ACommitGroupIsAllOrNothing) {
  NoInjectionAfter reset;
  Folder dir;
  const std::string a = (dir.path / "a.txt").string(), b = (dir.path / "b.fits").string(),
                    c = (dir.path / "c.h5").string();
  const auto write_all = [&](int v, bool fail_last) {
    io::CommitGroup group;
    io::write_text_file(a, "a" + std::to_string(v));
    io::write_fits_image(b, Eigen::MatrixXd(Eigen::MatrixXd::Constant(3, 3, v)));
    {
      io::CommitGroup inner;  // joins the outer group
      io::Hdf5Writer h(c);
      h.write("v", Eigen::VectorXd(Eigen::VectorXd::Constant(4, v)));
      if (fail_last) io::set_fault_injection("close");
      h.commit();
      inner.commit();  // does nothing: the outer group commits
    }
    EXPECT_NE(bytes(a), "a" + std::to_string(v)) << "inside the group the file is renamed only at commit()";
    group.commit();
  };
  write_all(1, false);
  const std::string ba = bytes(a), bb = bytes(b), bc = bytes(c);
  EXPECT_EQ(ba, "a1");
  // The third file fails: the first two, already written and synced, are not renamed.
  EXPECT_THROW(write_all(2, true), IoError);
  io::set_fault_injection("");
  EXPECT_EQ(bytes(a), ba);
  EXPECT_EQ(bytes(b), bb);
  EXPECT_EQ(bytes(c), bc);
  EXPECT_TRUE(temporaries(dir.path).empty());
  // The group's own rename fails: nothing renamed, nothing left.
  {
    io::CommitGroup group;
    io::write_text_file(a, "a3");
    io::write_text_file((dir.path / "d.txt").string(), "d3");
    io::set_fault_injection("rename");
    EXPECT_THROW(group.commit(), IoError);
    io::set_fault_injection("");
  }
  EXPECT_EQ(bytes(a), ba);
  EXPECT_FALSE(fs::exists(dir.path / "d.txt"));
  EXPECT_TRUE(temporaries(dir.path).empty());
  // And without fault all are renamed.
  {
    io::CommitGroup group;
    io::write_text_file(a, "a4");
    io::write_text_file((dir.path / "d.txt").string(), "d4");
    group.commit();
  }
  EXPECT_EQ(bytes(a), "a4");
  EXPECT_EQ(bytes(dir.path / "d.txt"), "d4");
}

/// A pid that no longer exists: a child that has exited and been reaped.
pid_t dead_pid() {
  const pid_t pid = ::fork();
  if (pid == 0) ::_exit(0);
  int status = 0;
  ::waitpid(pid, &status, 0);
  return pid;
}

TEST(AtomicWrites, StaleTemporariesOfDeadRunsAreRemovedAtTheNextWrite) {
  Folder dir;
  const fs::path target = dir.path / "calibration.h5";
  const std::string dead = std::to_string(dead_pid());
  const std::string alive = std::to_string(::getppid());  // our parent runs
  const std::vector<std::string> stale = {"calibration.h5.tmp." + dead, "calibration.h5.tmp." + dead + ".7"};
  const std::vector<std::string> kept = {"calibration.h5.tmp." + alive + ".0", "other.h5.tmp." + dead,
                                         "calibration.h5.tmp.notapid", "calibration.h5.tmp." + dead + ".x"};
  for (const auto& n : stale) std::ofstream(dir.path / n) << "half a file";
  for (const auto& n : kept) std::ofstream(dir.path / n) << "not ours";
  io::write_text_file(target.string(), "complete");
  for (const auto& n : stale) EXPECT_FALSE(fs::exists(dir.path / n)) << n;
  for (const auto& n : kept) EXPECT_TRUE(fs::exists(dir.path / n)) << n;
  EXPECT_EQ(bytes(target), "complete");
}

TEST(AtomicWrites, TwoWritersOfOnePathHaveTheirOwnTemporary) {
  Folder dir;
  const std::string path = (dir.path / "x").string();
  io::AtomicFile a(path), b(path);
  EXPECT_NE(a.temp_path(), b.temp_path());
  EXPECT_EQ(a.temp_path().rfind(path + ".tmp." + std::to_string(::getpid()) + ".", 0), 0u) << a.temp_path();
  EXPECT_EQ(fs::path(a.temp_path()).parent_path(), dir.path);  // same folder: the rename is atomic
}

TEST(AtomicWrites, ReadOnlyAndMissingFoldersNameTheFileAndTheCause) {
  Folder dir;
  const std::string missing = (dir.path / "no" / "x.txt").string();
  std::string m;
  try {
    io::write_text_file(missing, "x");
  } catch (const IoError& e) {
    m = e.what();
  }
  EXPECT_NE(m.find(missing), std::string::npos) << m;
  EXPECT_NE(m.find("No such file or directory"), std::string::npos) << m;
  if (::geteuid() == 0) GTEST_SKIP() << "root writes into a read-only folder";
  const fs::path ro = dir.path / "ro";
  fs::create_directories(ro);
  io::write_text_file((ro / "x.txt").string(), "old");
  fs::permissions(ro, fs::perms::owner_read | fs::perms::owner_exec);
  m.clear();
  try {
    io::Hdf5Writer w((ro / "x.txt").string());
  } catch (const IoError& e) {
    m = e.what();
  }
  fs::permissions(ro, fs::perms::owner_all);
  EXPECT_NE(m.find((ro / "x.txt").string()), std::string::npos) << m;
  EXPECT_EQ(bytes(ro / "x.txt"), "old");
}

/// A small tmpfs at path for the real full-disk test (root with CAP_SYS_ADMIN only).
struct SmallDisk {
  fs::path path;
  bool mounted = false;
  std::string why;
  explicit SmallDisk(const fs::path& p, const char* size) : path(p) {
    fs::create_directories(path);
    if (::geteuid() != 0) {
      why = "not root";
      return;
    }
    const std::string opts = std::string("size=") + size;
    if (::mount("tmpfs", path.c_str(), "tmpfs", 0, opts.c_str()) != 0) {
      why = std::string("mount tmpfs: ") + std::strerror(errno);
      return;
    }
    mounted = true;
  }
  ~SmallDisk() {
    if (mounted) ::umount2(path.c_str(), MNT_DETACH);
  }
  /// Fills the disk with a file "filler", leaving about free_bytes.
  void fill_leaving(std::uint64_t free_bytes) const {
    fs::remove(path / "filler");
    struct statvfs st {};
    ::statvfs(path.c_str(), &st);
    const std::uint64_t avail = static_cast<std::uint64_t>(st.f_bavail) * st.f_frsize;
    const std::uint64_t n = avail > free_bytes ? avail - free_bytes : 0;
    std::ofstream f(path / "filler", std::ios::binary);
    const std::string block(4096, 'z');
    for (std::uint64_t k = 0; k + block.size() <= n; k += block.size()) f.write(block.data(), block.size());
  }
};

TEST(AtomicWrites, RealFullDiskLeavesThePreviousFile) {
  Folder dir;
  SmallDisk disk(dir.path / "disk", "6m");
  if (!disk.mounted) GTEST_SKIP() << "no small file system to fill (" << disk.why << "); the injection tests cover it";
  std::vector<Writer> big;
  big.push_back({"text", false, [](const std::string& p, int v) { io::write_text_file(p, std::string(1 << 20, char('a' + v))); },
                 [](const std::string& p, int v) { EXPECT_EQ(io::read_text_file(p), std::string(1 << 20, char('a' + v))); }});
  big.push_back({"hdf5", true,
                 [](const std::string& p, int v) {
                   io::Hdf5Writer h(p);
                   h.write("m", Eigen::MatrixXd(Eigen::MatrixXd::Random(400, 330)));
                   h.set_attribute("", "version", static_cast<std::int64_t>(v));
                   h.commit();
                 },
                 [](const std::string& p, int v) { EXPECT_EQ(io::Hdf5Reader(p).int_attribute("", "version"), v); }});
  big.push_back({"fits", true,
                 [](const std::string& p, int v) {
                   io::FitsHeader h;
                   h.set("VERSION", static_cast<std::int64_t>(v));
                   io::write_fits_image(p, Eigen::MatrixXd(Eigen::MatrixXd::Random(400, 330)), h);
                 },
                 [](const std::string& p, int v) { EXPECT_EQ(io::read_fits_image(p).header.get_int("VERSION"), v); }});
  int cases = 0;
  for (const Writer& w : big) {
    const std::string path = (disk.path / (w.name + ".out")).string();
    fs::remove(disk.path / "filler");
    w.write(path, 1);
    const std::string before = bytes(path);
    for (const std::uint64_t free_kb : {0, 8, 64, 256, 700}) {
      SCOPED_TRACE(w.name + " with " + std::to_string(free_kb) + " KiB free");
      disk.fill_leaving(free_kb * 1024);
      std::string message;
      try {
        w.write(path, 2);
      } catch (const IoError& e) {
        message = e.what();
      }
      EXPECT_NE(message.find("No space left on device"), std::string::npos) << message;
      EXPECT_NE(message.find(path), std::string::npos) << message;
      EXPECT_EQ(bytes(path), before);
      EXPECT_TRUE(temporaries(disk.path).empty());
      w.check(path, 1);
      ++cases;
    }
    fs::remove(disk.path / "filler");
    w.write(path, 3);  // room again: the write succeeds
    w.check(path, 3);
  }
  std::cout << "[ disk     ] " << cases << " writes on a full tmpfs, each refused cleanly\n";
}

}  // namespace
