cmake_minimum_required(VERSION 3.20)
project(srtc VERSION 0.1.0 LANGUAGES C CXX)

# srtc: a command-matrix factory and closed-loop validator for the METIS SCAO system.
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")
set(CMAKE_CXX_FLAGS_RELWITHDEBINFO "-O2 -g -DNDEBUG")

option(SRTC_NATIVE "Compile for the host CPU (-march=native)" OFF)
option(SRTC_BUILD_TESTS "Build the GoogleTest suite" ON)
option(SRTC_BUILD_BENCHMARKS "Build srtc_bench (Google Benchmark)" ON)
# The Python module `srtc` (python/, pybind11): built when pybind11-dev and python3-dev are found.
# Off in the sanitizer and fuzz builds (an instrumented extension cannot be loaded into an
# uninstrumented interpreter without preloading the sanitizer run-time).
option(SRTC_BUILD_PYTHON "Build the Python module srtc (python/) when pybind11 and Python are found" ON)
if(SRTC_NATIVE)
  add_compile_options(-march=native)
endif()
# Warnings: per target (srtc_warnings, cmake/SrtcModule.cmake), -DSRTC_WERROR=ON makes them errors.

# Sanitizer build (CI gate, tools/ci_extra.sh): every target of the build folder is compiled and
# linked with -fsanitize=<list>, e.g. -DSRTC_SANITIZE=address,undefined with Debian's gcc. UB is
# fatal (-fno-sanitize-recover), so a test that triggers it fails. Run the tests with the
# environment of tools/ci_extra.sh (LSAN_OPTIONS suppressions=tests/lsan.supp).
set(SRTC_SANITIZE "" CACHE STRING "Comma-separated -fsanitize= list for every target (empty: none)")
# libFuzzer targets of tests/fuzz (needs clang: CC=clang CXX=clang++). The library is built with
# coverage instrumentation and ASan + UBSan in that build folder; see tests/fuzz/README.md.
option(SRTC_BUILD_FUZZERS "Build the libFuzzer targets of tests/fuzz (clang only)" OFF)
if(SRTC_BUILD_FUZZERS)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "SRTC_BUILD_FUZZERS=ON needs clang (libFuzzer): configure with CC=clang CXX=clang++, "
                        "got ${CMAKE_CXX_COMPILER_ID}")
  endif()
  if(NOT SRTC_SANITIZE)
    set(SRTC_SANITIZE "address,undefined")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()
if(SRTC_SANITIZE)
  # -O1 with line tables only: the quickest to build and run that still gives file:line in reports
  # (these options come after CMAKE_CXX_FLAGS_<CONFIG>, so they win over Release's -O3).
  add_compile_options(-fsanitize=${SRTC_SANITIZE} -fno-omit-frame-pointer -O1
                      $<IF:$<CXX_COMPILER_ID:Clang>,-gline-tables-only,-g1>)
  if(SRTC_SANITIZE MATCHES "undefined")
    add_compile_options(-fno-sanitize-recover=undefined)
  endif()
  add_link_options(-fsanitize=${SRTC_SANITIZE})
endif()

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)

list(APPEND CMAKE_MODULE_PATH ${PROJECT_SOURCE_DIR}/cmake)
include(SrtcDependencies)
include(SrtcModule)

# Git revision for provenance.
execute_process(COMMAND git rev-parse --short=12 HEAD
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
  OUTPUT_VARIABLE SRTC_GIT_REVISION OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(NOT SRTC_GIT_REVISION)
  set(SRTC_GIT_REVISION "unknown")
endif()

add_subdirectory(libsrtc)
add_subdirectory(tools)
add_subdirectory(examples)
set(SRTC_HAVE_PYTHON OFF)
if(SRTC_BUILD_PYTHON AND NOT SRTC_SANITIZE AND NOT SRTC_BUILD_FUZZERS)
  add_subdirectory(python)
endif()

if(SRTC_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(SRTC_BUILD_FUZZERS)
  add_subdirectory(tests/fuzz)
endif()
