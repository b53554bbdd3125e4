# libsrtc modules, lowest first (STYLE.md). A module may include only its own headers and
# those of the modules it depends on (transitively); the `layering` test enforces it.
configure_file(${PROJECT_SOURCE_DIR}/cmake/version.hpp.in
  ${PROJECT_BINARY_DIR}/generated/srtc/core/version_config.hpp @ONLY)

srtc_add_module(core)
target_include_directories(srtc_core PUBLIC ${PROJECT_BINARY_DIR}/generated)
srtc_add_module(linalg DEPS core
  PRIVATE_LIBS ${OPENBLAS_LIB} ${LAPACKE_LIB} ${CHOLMOD_LIB} ${SUITESPARSECONFIG_LIB}
               ${FFTW3F_THREADS_LIB} ${FFTW3F_LIB} ${FFTW3_THREADS_LIB} ${FFTW3_LIB}
  PRIVATE_INCLUDES ${OPENBLAS_INCLUDE_DIR} ${LAPACKE_INCLUDE_DIR} ${CHOLMOD_INCLUDE_DIR} ${FFTW3_INCLUDE_DIR})
srtc_add_module(geometry DEPS linalg)
srtc_add_module(atmos DEPS geometry)
srtc_add_module(dm DEPS geometry)
srtc_add_module(wfs DEPS geometry)
srtc_add_module(basis DEPS atmos dm wfs)
srtc_add_module(calibration DEPS basis)
srtc_add_module(reconstruction DEPS calibration)
srtc_add_module(fitting DEPS reconstruction)
srtc_add_module(cm DEPS fitting)
srtc_add_module(misreg DEPS cm)  # mis-registration identification (SPRINT-style), after the CM it updates
srtc_add_module(metrics DEPS cm)
srtc_add_module(control DEPS metrics)
srtc_add_module(sim DEPS control)
srtc_add_module(io DEPS sim
  PRIVATE_LIBS HDF5::HDF5 PkgConfig::CFITSIO yaml-cpp PkgConfig::PLPLOT plplot)  # plplot: the C API (plplot-c++ links only the C++ wrapper)
# The one MPI layer (ranks of a distributed run); serial when srtc is built without Open MPI.
if(SRTC_HAVE_MPI)
  srtc_add_module(parallel DEPS core PRIVATE_LIBS MPI::MPI_C)
  target_compile_definitions(srtc_parallel PRIVATE SRTC_HAVE_MPI)
else()
  srtc_add_module(parallel DEPS core)
endif()

# Every module, for the tools and tests.
add_library(srtc INTERFACE)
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
