find_package(GTest REQUIRED)
include(GoogleTest)

# Shared test helpers (tests/testing/), three libraries so that a module's tests link no module
# above their own unless they say so:
#   srtc_testing          allocation counter, tolerances, the JSON / CLI helpers (no module)
#   srtc_testing_systems  the small sample systems (sample_systems.hpp: pupils, M4, virtual DM)
#   srtc_testing_loop     the small closed loop (small_loop.hpp: the shipped chain, pipeline::calibrate)
add_library(srtc_testing STATIC ${CMAKE_CURRENT_SOURCE_DIR}/testing/allocation_counter.cpp)
target_include_directories(srtc_testing PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(srtc_testing PUBLIC GTest::gtest nlohmann_json::nlohmann_json PRIVATE srtc_warnings)  # json_parse.hpp
target_compile_definitions(srtc_testing PUBLIC SRTC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_library(srtc_testing_systems STATIC ${CMAKE_CURRENT_SOURCE_DIR}/testing/sample_systems.cpp)
target_link_libraries(srtc_testing_systems PUBLIC srtc_testing srtc_dm srtc_geometry PRIVATE srtc_warnings)
add_library(srtc_testing_loop STATIC ${CMAKE_CURRENT_SOURCE_DIR}/testing/small_loop.cpp)
target_link_libraries(srtc_testing_loop
  PUBLIC srtc_testing_systems srtc_core srtc_basis srtc_cm srtc_sim srtc_io srtc_pipeline
  PRIVATE srtc_warnings)

# One test executable per module: tests/<module>/*_test.cpp (one file per source file), linked
# with its module alone (and srtc_testing), so that a test cannot hide a dependency the module
# does not declare. The exceptions are the fixtures below: what a module's tests use beyond it.
set(srtc_test_uses_basis srtc_testing_systems)
set(srtc_test_uses_calibration srtc_testing_systems)
set(srtc_test_uses_cm srtc_testing_systems srtc_basis)  # petal_correction_test: a KL basis
set(srtc_test_uses_dm srtc_testing_systems)
set(srtc_test_uses_fitting srtc_geometry)  # synthetic_system.hpp: grids and a misregistration
set(srtc_test_uses_misreg srtc_testing_systems srtc_atmos srtc_basis srtc_calibration)  # misreg_system.hpp: a calibrated small system
set(srtc_test_uses_pipeline srtc_testing_loop)  # the small loop's configuration and calibration
set(srtc_test_uses_sim srtc_testing_loop)
set(srtc_test_uses_wfs srtc_testing_systems)  # the sample systems' pupils (and their DMs)
foreach(m ${SRTC_MODULES})
  file(GLOB test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${m}/*_test.cpp)
  if(test_sources)
    add_executable(srtc_${m}_test ${test_sources})
    target_link_libraries(srtc_${m}_test PRIVATE srtc_${m} ${srtc_test_uses_${m}} srtc_testing GTest::gtest_main)
    srtc_target_hygiene(srtc_${m}_test)
    # Tests that need a private header of their module (backend tests) include "<module>/x.hpp".
    target_include_directories(srtc_${m}_test PRIVATE ${PROJECT_BINARY_DIR}/module_src/${m})
    gtest_discover_tests(srtc_${m}_test DISCOVERY_TIMEOUT 120 PROPERTIES LABELS ${m})
  endif()
endforeach()

# gcc 12 with -fsanitize at -O1 reports -Wmaybe-uninitialized inside libstdc++'s <regex>
# (std::function members of std::__detail::_State, bits/std_function.h:247/405), a false positive
# of the compiler, not of these files; only the two tests that use std::regex, only in that build.
if(SRTC_SANITIZE AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/io/provenance_test.cpp
                              ${CMAKE_CURRENT_SOURCE_DIR}/io/summary_test.cpp
                              PROPERTIES COMPILE_OPTIONS -Wno-maybe-uninitialized)
endif()

# The io tests check the on-disk layout with the raw HDF5 / cfitsio APIs.
if(TARGET srtc_io_test)
  find_package(ZLIB REQUIRED)  # plot_test decodes the PNGs it renders
  target_link_libraries(srtc_io_test PRIVATE HDF5::HDF5 PkgConfig::CFITSIO ZLIB::ZLIB)
endif()

# A CM read by someone else's code: astropy and h5py open the CM files alone (issue 10). Skipped
# (exit code 77) where python3-h5py / python3-astropy are not installed; tools/setup.sh installs them.
# Debian's interpreter (where python3-h5py / python3-astropy install) before another python3 on PATH.
if(NOT Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3)
endif()
find_package(Python3 COMPONENTS Interpreter QUIET)
if(Python3_Interpreter_FOUND)
  add_test(NAME python_cm_reader
           COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/python/cm_reader_test.py
                   $<TARGET_FILE:srtc_cli> ${CMAKE_CURRENT_BINARY_DIR}/python_cm_reader)
  set_tests_properties(python_cm_reader PROPERTIES SKIP_RETURN_CODE 77 LABELS "tools;python" TIMEOUT 600)
endif()

# The Python module (python/, README "Python module"): pytest on tests/python/test_*.py, one test
# per file, with PYTHONPATH at the build's module folder and SRTC_CLI the built binary (each file
# compares the module with the CLI's own files). Only where the module is built (SRTC_HAVE_PYTHON).
if(SRTC_HAVE_PYTHON)
  file(GLOB python_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/python/test_*.py)
  foreach(t ${python_tests})
    get_filename_component(name ${t} NAME_WE)
    add_test(NAME python_${name}
             COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider ${t})
    set_tests_properties(python_${name} PROPERTIES
      ENVIRONMENT "PYTHONPATH=${PROJECT_BINARY_DIR}/python;PYTHONDONTWRITEBYTECODE=1;SRTC_CLI=$<TARGET_FILE:srtc_cli>;SRTC_TEST_WORK=${CMAKE_CURRENT_BINARY_DIR}/python_${name}"
      LABELS python TIMEOUT 900)
  endforeach()
  # The whole metis-lite chain twice (CLI and module): minutes, more on a loaded machine.
  set_tests_properties(python_test_lite_chain PROPERTIES LABELS "python;slow" TIMEOUT 2400)
  # The example (examples/python/cm_for_angle.py) on the tiny system.
  add_test(NAME python_example_cm_for_angle
           COMMAND ${CMAKE_COMMAND} -E env PYTHONPATH=${PROJECT_BINARY_DIR}/python PYTHONDONTWRITEBYTECODE=1
                   bash ${CMAKE_CURRENT_SOURCE_DIR}/python/run_example.sh $<TARGET_FILE:srtc_cli> ${Python3_EXECUTABLE}
                   ${PROJECT_SOURCE_DIR}/examples/python/cm_for_angle.py ${CMAKE_CURRENT_BINARY_DIR}/python_example)
  set_tests_properties(python_example_cm_for_angle PROPERTIES LABELS python TIMEOUT 600)
endif()

# CLI tests (tests/tools/*_test.cpp) run the built `srtc` binary.
file(GLOB tool_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tools/*_test.cpp)
if(tool_tests)
  add_executable(srtc_tools_test ${tool_tests})
  # cfitsio: the CM-file tests read CMs as a user would, with the raw API.
  target_link_libraries(srtc_tools_test PRIVATE srtc_testing_loop srtc GTest::gtest_main PkgConfig::CFITSIO)
  srtc_target_hygiene(srtc_tools_test)
  target_compile_definitions(srtc_tools_test PRIVATE SRTC_CLI="$<TARGET_FILE:srtc_cli>")
  add_dependencies(srtc_tools_test srtc_cli)
  gtest_discover_tests(srtc_tools_test DISCOVERY_TIMEOUT 120 PROPERTIES LABELS tools)
endif()

# Reliability regression tests (issue 11: full disk, failed writes at every stage, corrupt files),
# CTest label `reliability`: tests/reliability/*_test.cpp, one executable that may also run the
# built `srtc` binary and read files with the raw HDF5 / cfitsio APIs.
file(GLOB reliability_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/reliability/*_test.cpp)
if(reliability_tests)
  add_executable(srtc_reliability_test ${reliability_tests})
  target_link_libraries(srtc_reliability_test PRIVATE srtc_testing_loop srtc GTest::gtest_main HDF5::HDF5 PkgConfig::CFITSIO)
  srtc_target_hygiene(srtc_reliability_test)
  target_compile_definitions(srtc_reliability_test PRIVATE SRTC_CLI="$<TARGET_FILE:srtc_cli>")
  add_dependencies(srtc_reliability_test srtc_cli)
  gtest_discover_tests(srtc_reliability_test DISCOVERY_TIMEOUT 120 PROPERTIES LABELS reliability TIMEOUT 900)
endif()
# The same for the CLI on a real full file system (a small tmpfs; skipped, exit 77, where none can be mounted).
add_test(NAME reliability_full_disk_cli
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/reliability/full_disk_cli.sh $<TARGET_FILE:srtc_cli>
                 ${CMAKE_CURRENT_BINARY_DIR}/reliability_full_disk_cli)
set_tests_properties(reliability_full_disk_cli PROPERTIES SKIP_RETURN_CODE 77 LABELS reliability TIMEOUT 900)
# Issue 11 regression cases of the configuration and the CLI (`ctest -L reliability`): the
# *Reliability suites of srtc_io_test and srtc_tools_test once more, under one label.
if(TARGET srtc_io_test)
  add_test(NAME reliability_config COMMAND srtc_io_test --gtest_filter=ConfigReliability.*)
  set_tests_properties(reliability_config PROPERTIES LABELS "reliability;io")
endif()
if(TARGET srtc_tools_test)
  add_test(NAME reliability_cli COMMAND srtc_tools_test --gtest_filter=CliReliability.*)
  set_tests_properties(reliability_cli PROPERTIES LABELS "reliability;tools" TIMEOUT 600)
endif()
# The readers' validation and the provenance refusals (failures 2, 3 and 5 of issue 11).
if(TARGET srtc_io_test)
  add_test(NAME reliability_readers
           COMMAND srtc_io_test --gtest_filter=CalibrationFiles.Read*:Hdf5.DeclaredShapes*:Hdf5.NonFinite*:ReaderLimits.*)
  set_tests_properties(reliability_readers PROPERTIES LABELS "reliability;io")
endif()
if(TARGET srtc_tools_test)
  add_test(NAME reliability_provenance
           COMMAND srtc_tools_test --gtest_filter=CliValidate.ACmOfAnotherConfiguration*:CliValidate.AFitsCmWithAnotherCms*)
  set_tests_properties(reliability_provenance PROPERTIES LABELS "reliability;tools" TIMEOUT 600)
endif()

# `cmake --install` into a scratch prefix: every installed piece is there and the binary runs.
add_test(NAME tools_install
  COMMAND ${CMAKE_COMMAND} -DBUILD=${PROJECT_BINARY_DIR} -DPREFIX=${PROJECT_BINARY_DIR}/install_test
          -P ${PROJECT_SOURCE_DIR}/cmake/check_install.cmake)
set_tests_properties(tools_install PROPERTIES LABELS tools)

# Layering: the real tree must pass, a tree with a back-edge must fail.
add_test(NAME layering
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
          -DDEPS_FILE=${PROJECT_BINARY_DIR}/srtc_module_deps.txt
          -P ${PROJECT_SOURCE_DIR}/cmake/check_layering.cmake)
set(bad ${PROJECT_BINARY_DIR}/layering_bad)
file(MAKE_DIRECTORY ${bad}/libsrtc/src/core ${bad}/libsrtc/include/srtc/geometry)
file(WRITE ${bad}/libsrtc/src/core/bad.cpp "#include \"srtc/geometry/pupil.hpp\"\n")
file(WRITE ${bad}/libsrtc/include/srtc/geometry/pupil.hpp "#include <fftw3.h>\n")
add_test(NAME layering_detects_back_edge
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${bad}
          -DDEPS_FILE=${PROJECT_BINARY_DIR}/srtc_module_deps.txt
          -P ${PROJECT_SOURCE_DIR}/cmake/check_layering.cmake)
# It must fail for that reason (the expression names the back-edge, not the tree's other errors).
set_tests_properties(layering_detects_back_edge PROPERTIES
  PASS_REGULAR_EXPRESSION "module 'core' includes '#include \"srtc/geometry/pupil.hpp\"' but does not depend on 'geometry'")

# The build itself refuses a sideways include: a source of control (DEPS core linalg) that
# includes a wfs header does not compile with control's include path, while one that includes
# control, linalg and core headers does. Both probes are built by the tests only (EXCLUDE_FROM_ALL).
set(probe ${PROJECT_BINARY_DIR}/layering_probe)
file(WRITE ${probe}/control_declared.cpp
  "#include \"srtc/control/controller.hpp\"\n#include \"srtc/linalg/blas.hpp\"\n#include \"srtc/core/error.hpp\"\n")
file(WRITE ${probe}/control_sideways.cpp
  "#include \"srtc/control/controller.hpp\"\n#include \"srtc/wfs/pyramid_options.hpp\"\n")
foreach(p declared sideways)
  add_library(srtc_layering_probe_${p} OBJECT EXCLUDE_FROM_ALL ${probe}/control_${p}.cpp)
  target_link_libraries(srtc_layering_probe_${p} PRIVATE srtc_control)
  target_include_directories(srtc_layering_probe_${p} PRIVATE ${PROJECT_BINARY_DIR}/module_src/control)
  add_test(NAME layering_build_${p}_include
           COMMAND ${CMAKE_COMMAND} --build ${PROJECT_BINARY_DIR} --target srtc_layering_probe_${p})
  # Two builds in one build folder at once could race on its bookkeeping files.
  set_tests_properties(layering_build_${p}_include PROPERTIES LABELS layering RESOURCE_LOCK srtc_build_folder)
endforeach()
# gcc: "srtc/wfs/pyramid_options.hpp: No such file or directory"; clang: "'...' file not found".
set_tests_properties(layering_build_sideways_include PROPERTIES
  PASS_REGULAR_EXPRESSION "srtc/wfs/pyramid_options\\.hpp('? file not found|: No such file)")

if(SRTC_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
