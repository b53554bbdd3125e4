# libFuzzer targets (SRTC_BUILD_FUZZERS=ON, clang): one executable per tests/fuzz/*_fuzz.cpp,
# linked with -fsanitize=fuzzer against the srtc library of this build folder (ASan + UBSan).
# Run: tools/ci_extra.sh fuzz, or by hand (tests/fuzz/README.md).
file(GLOB fuzz_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_fuzz.cpp)
set(SRTC_FUZZ_TARGETS "")
foreach(src ${fuzz_sources})
  get_filename_component(name ${src} NAME_WE)
  add_executable(srtc_${name} ${src} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_common.cpp)
  target_include_directories(srtc_${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(srtc_${name} PRIVATE srtc)
  target_link_options(srtc_${name} PRIVATE -fsanitize=fuzzer)
  srtc_target_hygiene(srtc_${name})
  list(APPEND SRTC_FUZZ_TARGETS srtc_${name})
endforeach()
add_custom_target(srtc_fuzzers DEPENDS ${SRTC_FUZZ_TARGETS})

# The seed generator (binary seeds written by the srtc writers; tools/ci_extra.sh runs it).
add_executable(srtc_fuzz_seeds ${CMAKE_CURRENT_SOURCE_DIR}/make_seeds.cpp ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_common.cpp)
target_include_directories(srtc_fuzz_seeds PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(srtc_fuzz_seeds PRIVATE srtc)
srtc_target_hygiene(srtc_fuzz_seeds)
add_dependencies(srtc_fuzzers srtc_fuzz_seeds)
