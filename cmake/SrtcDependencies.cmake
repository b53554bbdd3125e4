# Debian 12 packages only (see tools/run.sh for the package list).
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)

# OpenBLAS (pthread build) + LAPACKE, linked directly so the kernel can be queried.
find_library(OPENBLAS_LIB NAMES openblas REQUIRED)
find_library(LAPACKE_LIB NAMES lapacke REQUIRED)
find_path(OPENBLAS_INCLUDE_DIR NAMES cblas.h PATHS /usr/include/x86_64-linux-gnu/openblas-pthread /usr/include/openblas /usr/include REQUIRED)
find_path(LAPACKE_INCLUDE_DIR NAMES lapacke.h REQUIRED)

# SuiteSparse CHOLMOD.
find_library(CHOLMOD_LIB NAMES cholmod REQUIRED)
find_library(SUITESPARSECONFIG_LIB NAMES suitesparseconfig REQUIRED)
find_path(CHOLMOD_INCLUDE_DIR NAMES cholmod.h PATHS /usr/include/suitesparse REQUIRED)

# FFTW3 (single and double precision, threaded).
find_library(FFTW3F_LIB NAMES fftw3f REQUIRED)
find_library(FFTW3F_THREADS_LIB NAMES fftw3f_threads REQUIRED)
find_library(FFTW3_LIB NAMES fftw3 REQUIRED)
find_library(FFTW3_THREADS_LIB NAMES fftw3_threads REQUIRED)
find_path(FFTW3_INCLUDE_DIR NAMES fftw3.h REQUIRED)

# HDF5 (C API), cfitsio, yaml-cpp, CLI11, PLplot, nlohmann-json (header-only: the JSON value of io).
set(HDF5_PREFER_PARALLEL FALSE)
find_package(HDF5 REQUIRED COMPONENTS C)
pkg_check_modules(CFITSIO REQUIRED IMPORTED_TARGET cfitsio)
find_package(yaml-cpp REQUIRED)
find_package(CLI11 CONFIG QUIET)
find_path(CLI11_INCLUDE_DIR NAMES CLI/CLI.hpp REQUIRED)
pkg_check_modules(PLPLOT REQUIRED IMPORTED_TARGET plplot-c++)
find_package(nlohmann_json 3 REQUIRED)

# Open MPI (optional, libopenmpi-dev): the distributed angle-table build and sweeps
# (srtc/parallel/ranks.hpp). Without it srtc runs serially; SRTC_WITH_MPI=OFF forces that.
option(SRTC_WITH_MPI "Build the MPI layer when Open MPI is found" ON)
set(SRTC_HAVE_MPI OFF)
if(SRTC_WITH_MPI)
  find_package(MPI COMPONENTS C QUIET)
  if(MPI_C_FOUND)
    set(SRTC_HAVE_MPI ON)
  endif()
endif()
message(STATUS "srtc: MPI layer ${SRTC_HAVE_MPI}")
