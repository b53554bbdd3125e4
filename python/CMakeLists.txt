# The Python module `srtc` (README, "Python module"): python/srtc_module.cpp (pybind11) compiled
# as srtc._srtc into <build>/python/srtc/ beside python/srtc/__init__.py, so that
# PYTHONPATH=<build>/python makes `import srtc` work. Built when pybind11 (pybind11-dev) and the
# Python development files (python3-dev) are found; SRTC_HAVE_PYTHON tells tests/CMakeLists.txt.
set(SRTC_HAVE_PYTHON OFF PARENT_SCOPE)
# Debian's interpreter (where python3-numpy / python3-pybind11 install) before another python3 on PATH.
if(NOT Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python interpreter of the srtc module and its tests")
endif()
find_package(Python3 COMPONENTS Interpreter Development.Module QUIET)
if(Python3_FOUND)
  set(PYBIND11_FINDPYTHON ON)
  find_package(pybind11 CONFIG QUIET)
endif()
if(NOT Python3_FOUND OR NOT pybind11_FOUND)
  message(STATUS "srtc: Python module OFF (needs pybind11-dev and python3-dev)")
  return()
endif()

pybind11_add_module(srtc_python MODULE NO_EXTRAS ${CMAKE_CURRENT_SOURCE_DIR}/srtc_module.cpp)
target_link_libraries(srtc_python PRIVATE srtc)
srtc_target_hygiene(srtc_python)
set_target_properties(srtc_python PROPERTIES OUTPUT_NAME _srtc LIBRARY_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/python/srtc)
configure_file(${CMAKE_CURRENT_SOURCE_DIR}/srtc/__init__.py ${PROJECT_BINARY_DIR}/python/srtc/__init__.py COPYONLY)
set(SRTC_HAVE_PYTHON ON PARENT_SCOPE)
message(STATUS "srtc: Python module ON (${Python3_EXECUTABLE}, pybind11 ${pybind11_VERSION})")
