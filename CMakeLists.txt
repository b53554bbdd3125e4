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
if(SRTC_NATIVE)
  add_compile_options(-march=native)
endif()
add_compile_options(-Wall -Wextra -Wno-unused-parameter)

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

if(SRTC_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
