#pragma once
// Atomic file creation, the one way srtc writes a file (HDF5, FITS, PNG, JSON, text).
//
// A writer fills a temporary file "<path>.tmp.<pid>.<n>" in the folder of path (same file
// system, so the rename is atomic), then commit():
//   1. fsync(temporary)  -- the data is on disk before it gets the final name,
//   2. rename(temporary, path),
//   3. fsync(folder)     -- the new name itself survives a power cut.
// A reader therefore sees either the previous file or the complete new one, never a partial
// one. On any failure before the rename (including an exception of the library filling the
// temporary, and a writer destroyed without commit()) the temporary is removed and path is left
// byte-identical; the IoError names the file, the step and the cause (strerror: "No space left on
// device", "Read-only file system", "Permission denied", ...). A failure of step 3 happens after
// the rename: the new file is complete in place, and the IoError says so.
//
// Stale temporaries: a killed run leaves "<name>.tmp.<pid>[.<n>]"; the next AtomicFile of the
// same path removes those whose process <pid> no longer exists (kill(pid, 0) == ESRCH).
//
// Fault injection (tests, CI): SRTC_FAULT_INJECT="<stage>[:<n>]" in the environment, or
// set_fault_injection(), makes the n-th (default first) operation of that stage in the process
// fail with ENOSPC, as a full disk would. Stages, in the order of a write:
//   open    create the temporary (H5Fcreate, fits_create_diskfile, open)
//   write   write data or metadata (H5Dwrite/H5Awrite, fits_write_*, write)
//   flush   flush library buffers (H5Fflush, fits_flush_file)
//   close   close the file (H5Fclose, fits_close_file, close)
//   fsync   step 1 of commit()
//   rename  step 2 of commit()
//   dirsync step 3 of commit()
// Every writer calls inject_fault(stage) just before the real operation and treats a true as
// that operation failing, so the same error path runs as on a real full disk.
#include <string>
#include <utility>
#include <vector>

namespace srtc::io {

class AtomicFile {
 public:
  /// Reserves a unique temporary name in the folder of path (nothing is created yet) and removes
  /// stale temporaries of path left by dead processes. IoError when path is empty.
  explicit AtomicFile(std::string path);
  ~AtomicFile();  ///< Removes the temporary file unless committed.
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  const std::string& path() const noexcept { return path_; }
  /// Where to write: "<path>.tmp.<pid>.<n>" (n: a per-process counter, so two writers of the same
  /// path in one process never share a temporary).
  const std::string& temp_path() const noexcept { return temp_path_; }
  /// fsync of the temporary, rename onto path, fsync of the folder (see the header comment).
  /// IoError on failure, naming path, the step and strerror(errno); before the rename the
  /// temporary is removed and path is untouched.
  void commit();
  bool committed() const noexcept { return committed_; }
  /// Removes the temporary now (a failed write); path is untouched. Idempotent.
  void abandon() noexcept;
  /// "cannot write <path>: <what>: <strerror(err)> (<path> is unchanged)": the error of a
  /// failed step before the rename, for the libraries' own error paths.
  std::string failure(const std::string& what, int err) const;
  /// The same with the cause as text (a library's own message).
  std::string failure(const std::string& what, const std::string& cause) const;

 private:
  std::string path_;
  std::string temp_path_;
  bool committed_ = false;
};

/// All-or-nothing for a command's several files (geometry's maps, validate's sheet, a FITS CM and
/// its _m2c.fits). While a CommitGroup lives on a thread, AtomicFile::commit() on that thread
/// does step 1 (fsync) and hands the temporary to the group instead of renaming it; the group's
/// commit() renames them all, in writing order, then syncs their folders. Destroyed without
/// commit() (a later file failed: an exception), the group removes every temporary it holds, so
/// every previous file is byte-identical. Inside the group a written file is at its final path
/// only after commit(). A group created while another is active on the thread joins it (its own
/// commit() does nothing; the outer one commits all). Only a failure of a rename itself (after
/// every file was written and synced) can leave the files of the group half renamed; the
/// IoError says which ones are in place.
class CommitGroup {
 public:
  CommitGroup();
  ~CommitGroup();
  CommitGroup(const CommitGroup&) = delete;
  CommitGroup& operator=(const CommitGroup&) = delete;
  /// Renames every held temporary onto its path, then fsyncs the folders (IoError on failure).
  void commit();

 private:
  friend class AtomicFile;
  std::vector<std::pair<std::string, std::string>> staged_;  // (path, temporary), writing order
  bool joined_ = false;                                     // an outer group holds the files
  bool done_ = false;
};

/// Writes text to path atomically (IoError on failure, naming path and the cause).
void write_text_file(const std::string& path, const std::string& text);
/// Reads a whole file (IoError when missing or unreadable).
std::string read_text_file(const std::string& path);
/// Creates a folder and its parents if missing (IoError on failure).
void create_directories(const std::string& path);
/// True when path exists (file or folder).
bool path_exists(const std::string& path);

/// Fault injection (see the header comment): true when this operation of stage must fail; it
/// then sets errno = ENOSPC. Thread-safe. An unknown stage name in SRTC_FAULT_INJECT is an
/// InvalidArgument naming the variable, its value and the stages.
bool inject_fault(const char* stage);
/// Replaces SRTC_FAULT_INJECT's value for this process ("" disables) and resets the counters.
void set_fault_injection(const std::string& spec);

}  // namespace srtc::io
