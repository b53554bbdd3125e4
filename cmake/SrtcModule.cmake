# Build hygiene and the libsrtc module targets.
#
# srtc_warnings: the warning flags of every srtc target (modules, CLI, tests, examples, benchmarks,
# fuzzers), linked PRIVATE so they never reach a consumer. -Wall -Wextra with no exception; with
# -DSRTC_WERROR=ON (CI: tools/test.sh and tools/ci_extra.sh) a warning fails the build. Third-party
# headers (Eigen, GoogleTest, ...) come from imported targets as system headers and do not warn.
option(SRTC_WERROR "Treat compiler warnings as errors (CI turns it on)" OFF)
add_library(srtc_warnings INTERFACE)
add_library(srtc::warnings ALIAS srtc_warnings)
target_compile_options(srtc_warnings INTERFACE -Wall -Wextra $<$<BOOL:${SRTC_WERROR}>:-Werror>)

# srtc_target_hygiene(<targets...>): the srtc warnings on targets that are not modules.
function(srtc_target_hygiene)
  foreach(t ${ARGN})
    target_link_libraries(${t} PRIVATE srtc_warnings)
  endforeach()
endfunction()

# srtc_add_module(NAME DEPS <modules...> PRIVATE_LIBS <libs...> PRIVATE_INCLUDES <dirs...>)
#
# One static library target srtc_<NAME> (alias srtc::<NAME>) per libsrtc module, built from every
# libsrtc/src/<NAME>/*.cpp. DEPS are the modules whose headers the module includes directly (its
# public headers and its sources); their own DEPS follow transitively. Public headers live in
# libsrtc/include/srtc/<NAME>/ and may only use std and Eigen types; third-party libraries are
# linked PRIVATE.
#
# The graph is enforced by the compiler: a module's include path holds only its own headers and
# those of its DEPS (transitively). Each module gets its own include root in the build folder,
# <build>/module_include/<NAME>/srtc/<NAME> -> libsrtc/include/srtc/<NAME> (a symbolic link), and
# <build>/module_src/<NAME>/<NAME> -> libsrtc/src/<NAME> for its private headers ("<NAME>/x.hpp").
# An #include "srtc/<other>/..." of a module that is not a dependency does not compile ("No such
# file"), and neither does a test of <NAME> that uses such a header without linking it. The
# `layering` test (cmake/check_layering.cmake) checks the same table from the sources, and
# `layering_sideways_include_fails` proves that the build refuses a planted sideways include.
set(SRTC_MODULES "" CACHE INTERNAL "")
function(srtc_add_module name)
  cmake_parse_arguments(M "" "" "DEPS;PRIVATE_LIBS;PRIVATE_INCLUDES" ${ARGN})
  foreach(d ${M_DEPS})
    if(NOT TARGET srtc_${d})
      message(FATAL_ERROR "srtc_add_module(${name}): DEPS '${d}' is not a module declared before it")
    endif()
  endforeach()
  file(GLOB sources CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/libsrtc/src/${name}/*.cpp)
  if(NOT sources)
    set(sources ${PROJECT_SOURCE_DIR}/cmake/empty.cpp)
  endif()
  add_library(srtc_${name} STATIC ${sources})
  add_library(srtc::${name} ALIAS srtc_${name})

  set(public_root ${PROJECT_BINARY_DIR}/module_include/${name})
  set(private_root ${PROJECT_BINARY_DIR}/module_src/${name})
  file(MAKE_DIRECTORY ${public_root}/srtc ${private_root})
  if(EXISTS ${PROJECT_SOURCE_DIR}/libsrtc/include/srtc/${name})
    file(CREATE_LINK ${PROJECT_SOURCE_DIR}/libsrtc/include/srtc/${name} ${public_root}/srtc/${name} SYMBOLIC)
  endif()
  if(EXISTS ${PROJECT_SOURCE_DIR}/libsrtc/src/${name})
    file(CREATE_LINK ${PROJECT_SOURCE_DIR}/libsrtc/src/${name} ${private_root}/${name} SYMBOLIC)
  endif()
  target_include_directories(srtc_${name}
    PUBLIC $<BUILD_INTERFACE:${public_root}> $<INSTALL_INTERFACE:include>
    PRIVATE ${private_root} ${M_PRIVATE_INCLUDES})
  set(dep_targets "")
  foreach(d ${M_DEPS})
    list(APPEND dep_targets srtc_${d})
  endforeach()
  target_link_libraries(srtc_${name} PUBLIC Eigen3::Eigen Threads::Threads ${dep_targets}
                                     PRIVATE srtc_warnings ${M_PRIVATE_LIBS})
  set_target_properties(srtc_${name} PROPERTIES POSITION_INDEPENDENT_CODE ON)
  set(SRTC_MODULES ${SRTC_MODULES} ${name} CACHE INTERNAL "")
  set(SRTC_DEPS_${name} ${M_DEPS} CACHE INTERNAL "")
endfunction()
