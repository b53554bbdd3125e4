# srtc_add_module(NAME DEPS <modules...> PRIVATE_LIBS <libs...> PRIVATE_INCLUDES <dirs...>)
#
# One static library target srtc_<NAME> per libsrtc module, built from every
# libsrtc/src/<NAME>/*.cpp. Public headers live in libsrtc/include/srtc/<NAME>/ and
# may only use std and Eigen types; third-party libraries are linked PRIVATE.
# The include layering is checked by the test `layering` (cmake/check_layering.cmake).
set(SRTC_MODULES "" CACHE INTERNAL "")
function(srtc_add_module name)
  cmake_parse_arguments(M "" "" "DEPS;PRIVATE_LIBS;PRIVATE_INCLUDES" ${ARGN})
  file(GLOB sources CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/libsrtc/src/${name}/*.cpp)
  if(NOT sources)
    set(sources ${PROJECT_SOURCE_DIR}/cmake/empty.cpp)
  endif()
  add_library(srtc_${name} STATIC ${sources})
  target_include_directories(srtc_${name}
    PUBLIC ${PROJECT_SOURCE_DIR}/libsrtc/include
    PRIVATE ${PROJECT_SOURCE_DIR}/libsrtc/src ${M_PRIVATE_INCLUDES})
  set(dep_targets "")
  foreach(d ${M_DEPS})
    list(APPEND dep_targets srtc_${d})
  endforeach()
  target_link_libraries(srtc_${name} PUBLIC Eigen3::Eigen Threads::Threads ${dep_targets} PRIVATE ${M_PRIVATE_LIBS})
  set_target_properties(srtc_${name} PROPERTIES POSITION_INDEPENDENT_CODE ON)
  set(SRTC_MODULES ${SRTC_MODULES} ${name} CACHE INTERNAL "")
  set(SRTC_DEPS_${name} ${M_DEPS} CACHE INTERNAL "")
endfunction()
