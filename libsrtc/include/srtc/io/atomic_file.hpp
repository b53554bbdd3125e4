#pragma once
// Atomic file creation: write into "<path>.tmp.<pid>", then rename onto path on commit().
// A reader therefore sees either the previous file or the complete new one, never a partial
// one; when the writer is destroyed without commit() (an exception mid-write) the temporary
// file is removed and path is left untouched.
#include <string>

namespace srtc::io {

class AtomicFile {
 public:
  /// Reserves the temporary name; does not create anything yet. The folder of path must exist.
  explicit AtomicFile(std::string path);
  ~AtomicFile();  ///< Removes the temporary file unless committed.
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  const std::string& path() const noexcept { return path_; }
  /// Where to write: "<path>.tmp.<pid>".
  const std::string& temp_path() const noexcept { return temp_path_; }
  /// Flushes the temporary file to disk and renames it onto path (IoError on failure).
  void commit();
  bool committed() const noexcept { return committed_; }

 private:
  std::string path_;
  std::string temp_path_;
  bool committed_ = false;
};

/// Writes text to path atomically (IoError on failure).
void write_text_file(const std::string& path, const std::string& text);
/// Reads a whole file (IoError when missing or unreadable).
std::string read_text_file(const std::string& path);
/// Creates a folder and its parents if missing (IoError on failure).
void create_directories(const std::string& path);
/// True when path exists (file or folder).
bool path_exists(const std::string& path);

}  // namespace srtc::io
