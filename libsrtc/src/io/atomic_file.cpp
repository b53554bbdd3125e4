#include "srtc/io/atomic_file.hpp"

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <optional>
#include <sstream>

#include "srtc/core/error.hpp"

namespace srtc::io {
namespace {

namespace fs = std::filesystem;

// ------------------------------------------------------------------------------------------------
// Fault injection

constexpr std::array<const char*, 7> kStages = {"open", "write", "flush", "close", "fsync", "rename", "dirsync"};

struct FaultPlan {
  std::optional<std::string> spec;  // unset: SRTC_FAULT_INJECT not read yet
  int stage = -1;                   // index in kStages, -1: no injection
  long nth = 0;                     // 1-based operation of that stage that fails
  long count = 0;                   // operations of that stage seen so far
};

std::mutex& fault_mutex() {
  static std::mutex m;
  return m;
}
FaultPlan& fault_plan() {
  static FaultPlan p;
  return p;
}

std::string stage_list() {
  std::string s;
  for (const char* st : kStages) s += (s.empty() ? "" : ", ") + std::string(st);
  return s;
}

/// Parses "<stage>[:<n>]" into plan (caller holds the mutex).
void parse_plan(FaultPlan& plan, const std::string& spec) {
  plan = FaultPlan{};
  plan.spec = spec;
  if (spec.empty()) return;
  const std::size_t colon = spec.find(':');
  const std::string stage = spec.substr(0, colon);
  long nth = 1;
  if (colon != std::string::npos) {
    const std::string n = spec.substr(colon + 1);
    char* end = nullptr;
    errno = 0;
    nth = std::strtol(n.c_str(), &end, 10);
    if (n.empty() || *end != '\0' || errno != 0 || nth < 1)
      throw InvalidArgument(expected_got("SRTC_FAULT_INJECT=" + spec + ": n", "an integer >= 1", "'" + n + "'"));
  }
  for (std::size_t i = 0; i < kStages.size(); ++i)
    if (stage == kStages[i]) plan.stage = static_cast<int>(i);
  if (plan.stage < 0)
    throw InvalidArgument(expected_got("SRTC_FAULT_INJECT=" + spec + ": stage", "one of " + stage_list(),
                                       "'" + stage + "'", "the form is <stage>[:<n>], e.g. write:2"));
  plan.nth = nth;
}

// ------------------------------------------------------------------------------------------------
// Temporaries

std::atomic<unsigned long> g_counter{0};
thread_local CommitGroup* t_group = nullptr;  // the outermost active group of this thread

fs::path folder_of(const std::string& path) {
  const fs::path parent = fs::path(path).parent_path();
  return parent.empty() ? fs::path(".") : parent;
}

/// True when name is "<base>.tmp.<pid>" or "<base>.tmp.<pid>.<n>" of a process that is gone.
bool is_stale_temporary(const std::string& name, const std::string& base) {
  const std::string prefix = base + ".tmp.";
  if (name.size() <= prefix.size() || name.compare(0, prefix.size(), prefix) != 0) return false;
  const std::string rest = name.substr(prefix.size());
  const std::size_t dot = rest.find('.');
  const std::string pid_text = rest.substr(0, dot);
  const std::string n_text = dot == std::string::npos ? "" : rest.substr(dot + 1);
  const auto digits = [](const std::string& s) {
    return !s.empty() && s.size() < 12 && s.find_first_not_of("0123456789") == std::string::npos;
  };
  if (!digits(pid_text) || (dot != std::string::npos && !digits(n_text))) return false;
  const long pid = std::stol(pid_text);
  if (pid <= 0 || pid == static_cast<long>(::getpid())) return false;
  return ::kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH;
}

/// Removes the temporaries of path left by processes that no longer exist (best effort).
void remove_stale_temporaries(const std::string& path) {
  const std::string base = fs::path(path).filename().string();
  if (base.empty()) return;
  std::error_code ec;
  fs::directory_iterator it(folder_of(path), ec);
  if (ec) return;  // the folder is missing or unreadable: creating the temporary reports it
  for (const fs::directory_entry& e : it) {
    const std::string name = e.path().filename().string();
    if (is_stale_temporary(name, base)) {
      std::error_code rm;
      fs::remove(e.path(), rm);
    }
  }
}

std::string cause(int err) {
  std::string s = std::strerror(err);
  if (err == ENOSPC || err == EDQUOT) s += "; free some space or write elsewhere";
  else if (err == EROFS) s += "; the file system is mounted read-only";
  else if (err == EACCES || err == EPERM) s += "; the folder is not writable by this user";
  return s;
}

/// Step 3 of a commit. Some file systems cannot fsync a folder (EINVAL): nothing to do there.
void sync_folder(const std::string& path) {
  const std::string dir = folder_of(path).string();
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd < 0 || inject_fault("dirsync") || (::fsync(dfd) != 0 && errno != EINVAL)) {
    const int err = errno;
    if (dfd >= 0) ::close(dfd);
    throw IoError(path + ": the new file is complete in place, but its folder " + dir + " could not be synced (" +
                  cause(err) + "); it may not survive a power cut");
  }
  ::close(dfd);
}

}  // namespace

bool inject_fault(const char* stage) {
  std::lock_guard<std::mutex> lock(fault_mutex());
  FaultPlan& plan = fault_plan();
  if (!plan.spec) {
    const char* env = std::getenv("SRTC_FAULT_INJECT");
    parse_plan(plan, env ? env : "");
  }
  if (plan.stage < 0 || std::strcmp(stage, kStages[static_cast<std::size_t>(plan.stage)]) != 0) return false;
  if (++plan.count != plan.nth) return false;
  errno = ENOSPC;
  return true;
}

void set_fault_injection(const std::string& spec) {
  std::lock_guard<std::mutex> lock(fault_mutex());
  parse_plan(fault_plan(), spec);
}

AtomicFile::AtomicFile(std::string path) : path_(std::move(path)) {
  if (path_.empty()) throw IoError("AtomicFile: empty file name");
  remove_stale_temporaries(path_);
  temp_path_ = path_ + ".tmp." + std::to_string(::getpid()) + "." + std::to_string(g_counter.fetch_add(1));
}

AtomicFile::~AtomicFile() { abandon(); }

void AtomicFile::abandon() noexcept {
  if (!committed_) ::unlink(temp_path_.c_str());  // nothing to remove is fine
}

std::string AtomicFile::failure(const std::string& what, int err) const { return failure(what, cause(err)); }

std::string AtomicFile::failure(const std::string& what, const std::string& why) const {
  return "cannot write " + path_ + ": " + what + ": " + why + " (" + path_ + " is unchanged)";
}

void AtomicFile::commit() {
  if (committed_) throw IoError(path_ + ": commit() called twice");
  const auto fail = [&](const std::string& what, int err) {
    abandon();
    throw IoError(failure(what, err));
  };
  // 1. The data on disk before the rename, so a crash cannot leave a renamed empty file.
  const int fd = ::open(temp_path_.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) fail("cannot reopen the temporary file " + temp_path_, errno);
  if (inject_fault("fsync") || ::fsync(fd) != 0) {
    const int err = errno;
    ::close(fd);
    fail("fsync of the temporary file " + temp_path_, err);
  }
  ::close(fd);  // read-only descriptor: nothing left to write back
  if (t_group) {  // the group renames it with the others (or removes it)
    t_group->staged_.emplace_back(path_, temp_path_);
    committed_ = true;
    return;
  }
  // 2. The atomic switch.
  if (inject_fault("rename") || std::rename(temp_path_.c_str(), path_.c_str()) != 0)
    fail("rename of " + temp_path_ + " onto it", errno);
  committed_ = true;
  sync_folder(path_);
}

CommitGroup::CommitGroup() {
  if (t_group) joined_ = true;
  else t_group = this;
}

CommitGroup::~CommitGroup() {
  if (joined_) return;
  t_group = nullptr;
  if (!done_)
    for (const auto& [path, temp] : staged_) ::unlink(temp.c_str());
}

void CommitGroup::commit() {
  if (joined_) return;
  if (done_) throw IoError("CommitGroup: commit() called twice");
  t_group = nullptr;
  done_ = true;
  std::string renamed;
  for (std::size_t i = 0; i < staged_.size(); ++i) {
    const auto& [path, temp] = staged_[i];
    if (inject_fault("rename") || std::rename(temp.c_str(), path.c_str()) != 0) {
      const int err = errno;
      for (std::size_t j = i; j < staged_.size(); ++j) ::unlink(staged_[j].second.c_str());
      throw IoError("cannot write " + path + ": rename of " + temp + " onto it: " + cause(err) + " (" + path +
                    " is unchanged, and so are the files written after it" +
                    (renamed.empty() ? std::string() : "; already in place: " + renamed) + ")");
    }
    renamed += (renamed.empty() ? "" : ", ") + path;
  }
  std::vector<std::string> folders;
  for (const auto& [path, temp] : staged_) {
    const std::string f = folder_of(path).string();
    if (std::find(folders.begin(), folders.end(), f) == folders.end()) {
      folders.push_back(f);
      sync_folder(path);
    }
  }
}

void write_text_file(const std::string& path, const std::string& text) {
  AtomicFile file(path);
  const std::string& temp = file.temp_path();
  const int fd = inject_fault("open") ? -1 : ::open(temp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666);
  if (fd < 0) throw IoError(file.failure("cannot create the temporary file " + temp, errno));
  const char* p = text.data();
  std::size_t left = text.size();
  while (left > 0) {
    const ssize_t n = inject_fault("write") ? -1 : ::write(fd, p, left);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int err = n < 0 ? errno : EIO;
      ::close(fd);
      throw IoError(file.failure("write of " + std::to_string(text.size()) + " bytes", err));
    }
    p += n;
    left -= static_cast<std::size_t>(n);
  }
  // No user-space buffer to flush; close reports a deferred write error (NFS, quotas).
  const bool injected = inject_fault("close");
  if (::close(fd) != 0 || injected) throw IoError(file.failure("close of " + temp, injected ? ENOSPC : errno));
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
