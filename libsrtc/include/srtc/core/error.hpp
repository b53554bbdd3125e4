#pragma once
// Exceptions thrown by srtc set-up code. Each says what was expected, what was found and,
// where one exists, how to fix it. Expected numerical outcomes (ill-conditioning, dropped
// modes) are not exceptions: they come back in a Report (status.hpp).
#include <stdexcept>
#include <string>

namespace srtc {

/// Error category, one per CLI exit code (tools/main.cpp maps them).
enum class ErrorCategory { kUsage, kInvalidConfiguration, kNumerical, kIo, kInternal };

/// Base class of every srtc exception.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
  virtual ErrorCategory category() const noexcept { return ErrorCategory::kInternal; }
};

/// A caller passed a value outside its documented range.
class InvalidArgument : public Error {
 public:
  using Error::Error;
  ErrorCategory category() const noexcept override { return ErrorCategory::kInvalidConfiguration; }
};

/// Matrix or array sizes do not agree ("expected X, got Y").
class DimensionMismatch : public Error {
 public:
  using Error::Error;
  ErrorCategory category() const noexcept override { return ErrorCategory::kInvalidConfiguration; }
};

/// A computation could not produce a trustworthy result (e.g. a factorisation failed).
class NumericalError : public Error {
 public:
  using Error::Error;
  ErrorCategory category() const noexcept override { return ErrorCategory::kNumerical; }
};

/// A file is missing, truncated, corrupt, or of the wrong shape or type.
class IoError : public Error {
 public:
  using Error::Error;
  ErrorCategory category() const noexcept override { return ErrorCategory::kIo; }
};

/// A configuration has one or more problems; what() lists every one of them.
class ConfigError : public Error {
 public:
  using Error::Error;
  ErrorCategory category() const noexcept override { return ErrorCategory::kInvalidConfiguration; }
};

/// Builds "expected <expected>, got <got>" messages with an optional hint.
std::string expected_got(const std::string& what, const std::string& expected, const std::string& got,
                         const std::string& hint = "");

}  // namespace srtc
