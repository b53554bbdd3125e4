# libsrtc modules, one block each, in an order where every DEPS entry is declared above.
# DEPS: the modules whose headers this module includes directly, no more and no less (the
# `layering` test compares it with the #include "srtc/<module>/..." lines of the module's headers
# and sources, and the build itself refuses a header of a module that is not in the transitive
# DEPS: cmake/SrtcModule.cmake). Adding a module is one block here, e.g.
#   srtc_add_module(misreg DEPS core linalg geometry)
# plus, where its tests use the shared fixtures, one line in tests/CMakeLists.txt.
configure_file(${PROJECT_SOURCE_DIR}/cmake/version.hpp.in
  ${PROJECT_BINARY_DIR}/generated/srtc/core/version_config.hpp @ONLY)

srtc_add_module(core)
target_include_directories(srtc_core PUBLIC ${PROJECT_BINARY_DIR}/generated)

srtc_add_module(linalg DEPS core
  PRIVATE_LIBS ${OPENBLAS_LIB} ${LAPACKE_LIB} ${CHOLMOD_LIB} ${SUITESPARSECONFIG_LIB}
               ${FFTW3F_THREADS_LIB} ${FFTW3F_LIB} ${FFTW3_THREADS_LIB} ${FFTW3_LIB}
  PRIVATE_INCLUDES ${OPENBLAS_INCLUDE_DIR} ${LAPACKE_INCLUDE_DIR} ${CHOLMOD_INCLUDE_DIR} ${FFTW3_INCLUDE_DIR})

srtc_add_module(geometry DEPS core)

srtc_add_module(atmos DEPS core linalg geometry)

srtc_add_module(dm DEPS core geometry)

srtc_add_module(wfs DEPS core linalg geometry)

srtc_add_module(basis DEPS core linalg geometry atmos dm)

srtc_add_module(calibration DEPS core linalg geometry dm wfs)

srtc_add_module(reconstruction DEPS core linalg atmos)

srtc_add_module(fitting DEPS core linalg)

srtc_add_module(cm DEPS core linalg geometry dm wfs calibration reconstruction fitting)

# Mis-registration identification (SPRINT-style) of M4 against the PWFS.
srtc_add_module(misreg DEPS core linalg geometry wfs)

srtc_add_module(metrics DEPS core linalg geometry)

srtc_add_module(control DEPS core linalg)

srtc_add_module(sim DEPS core linalg geometry atmos dm wfs fitting metrics control)

srtc_add_module(io DEPS core linalg geometry atmos dm wfs basis calibration reconstruction fitting cm
                        metrics control sim
  PRIVATE_LIBS HDF5::HDF5 PkgConfig::CFITSIO yaml-cpp PkgConfig::PLPLOT plplot)  # plplot: the C API (plplot-c++ links only the C++ wrapper)
# nlohmann-json is io's one public third-party type (srtc/io/json.hpp: io::Json, header-only), so
# the tools and tests that use the JSON documents of io get it through srtc::io.
target_link_libraries(srtc_io PUBLIC nlohmann_json::nlohmann_json)

# The one MPI layer (ranks of a distributed run); serial when srtc is built without Open MPI.
if(SRTC_HAVE_MPI)
  srtc_add_module(parallel PRIVATE_LIBS MPI::MPI_C)
  target_compile_definitions(srtc_parallel PRIVATE SRTC_HAVE_MPI)
else()
  srtc_add_module(parallel)
endif()

# The CM factory's chain as library calls (issue 13): calibrate, the angle table, the loop inputs.
# Above io: it reads the parsed configuration (io::Config), the M4 data files, the IM cache and the
# table entries; below the tools, the tests' small loop and the Python module, which all call it.
srtc_add_module(pipeline DEPS core geometry atmos dm wfs basis calibration reconstruction fitting cm metrics sim io parallel)

# Every module, for the tools and tests.
add_library(srtc INTERFACE)
add_library(srtc::srtc ALIAS srtc)
foreach(m ${SRTC_MODULES})
  target_link_libraries(srtc INTERFACE srtc_${m})
endforeach()

# The dependency table read by the layering check.
set(_table "")
foreach(m ${SRTC_MODULES})
  string(REPLACE ";" "," _d "${SRTC_DEPS_${m}}")
  string(APPEND _table "${m}:${_d}\n")
endforeach()
file(WRITE ${PROJECT_BINARY_DIR}/srtc_module_deps.txt "${_table}")
