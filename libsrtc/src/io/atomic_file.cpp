#include "srtc/io/atomic_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "srtc/core/error.hpp"

namespace srtc::io {

AtomicFile::AtomicFile(std::string path) : path_(std::move(path)) {
  if (path_.empty()) throw IoError("AtomicFile: empty file name");
  temp_path_ = path_ + ".tmp." + std::to_string(::getpid());
}

AtomicFile::~AtomicFile() {
  if (!committed_) std::remove(temp_path_.c_str());  // nothing to remove is fine
}

void AtomicFile::commit() {
  if (committed_) throw IoError(path_ + ": commit() called twice");
  // Flush the data to disk before the rename, so a crash cannot leave a renamed empty file.
  const int fd = ::open(temp_path_.c_str(), O_RDONLY);
  if (fd < 0) throw IoError("cannot commit " + path_ + ": temporary file " + temp_path_ + ": " + std::strerror(errno));
  ::fsync(fd);
  ::close(fd);
  if (std::rename(temp_path_.c_str(), path_.c_str()) != 0)
    throw IoError("cannot rename " + temp_path_ + " to " + path_ + ": " + std::strerror(errno));
  committed_ = true;
}

void write_text_file(const std::string& path, const std::string& text) {
  AtomicFile file(path);
  {
    std::ofstream out(file.temp_path(), std::ios::binary | std::ios::trunc);
    if (!out) throw IoError("cannot create " + file.temp_path() + ": " + std::strerror(errno));
    out << text;
    out.flush();
    if (!out) throw IoError("cannot write " + file.temp_path() + ": " + std::strerror(errno));
  }
  file.commit();
}

std::string read_text_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError("cannot read " + path + ": " + std::strerror(errno));
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw IoError("error while reading " + path);
  return text.str();
}

void create_directories(const std::string& path) {
  std::error_code ec;
  std::filesystem::create_directories(path, ec);
  if (ec) throw IoError("cannot create folder " + path + ": " + ec.message());
}

bool path_exists(const std::string& path) {
  std::error_code ec;
  return std::filesystem::exists(path, ec);
}

}  // namespace srtc::io
