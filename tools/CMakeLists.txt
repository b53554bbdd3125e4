# The `srtc` command-line tool: main.cpp + one file per subcommand (cmd_<name>.cpp).
file(GLOB cli_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(srtc_cli ${cli_sources})
set_target_properties(srtc_cli PROPERTIES OUTPUT_NAME srtc)
target_include_directories(srtc_cli PRIVATE ${CLI11_INCLUDE_DIR} ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(srtc_cli PRIVATE srtc)
srtc_target_hygiene(srtc_cli)
target_compile_definitions(srtc_cli PRIVATE SRTC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# The bash completion script, generated from the CLI itself after every link (it cannot drift).
set(SRTC_COMPLETION_FILE ${PROJECT_BINARY_DIR}/share/bash-completion/completions/srtc)
add_custom_command(TARGET srtc_cli POST_BUILD
  COMMAND ${CMAKE_COMMAND} -E make_directory ${PROJECT_BINARY_DIR}/share/bash-completion/completions
  COMMAND ${CMAKE_COMMAND} -DSRTC=$<TARGET_FILE:srtc_cli> -DOUT=${SRTC_COMPLETION_FILE}
          -P ${PROJECT_SOURCE_DIR}/cmake/srtc_completion.cmake
  COMMENT "bash completion of srtc"
  VERBATIM)

# `cmake --install build --prefix P`: P/bin/srtc, P/lib/libsrtc_<module>.a, P/include/srtc/...,
# P/share/bash-completion/completions/srtc, P/share/srtc/examples/, P/share/doc/srtc/.
include(GNUInstallDirs)
install(TARGETS srtc_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
foreach(m ${SRTC_MODULES})
  install(TARGETS srtc_${m} ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
endforeach()
install(DIRECTORY ${PROJECT_SOURCE_DIR}/libsrtc/include/srtc DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(FILES ${SRTC_COMPLETION_FILE} DESTINATION ${CMAKE_INSTALL_DATADIR}/bash-completion/completions)
install(DIRECTORY ${PROJECT_SOURCE_DIR}/examples/ DESTINATION ${CMAKE_INSTALL_DATADIR}/srtc/examples
        FILES_MATCHING PATTERN "*.yaml" PATTERN "*.cpp" PATTERN "*.md" PATTERN "*.fits" PATTERN "*.py")
install(FILES ${PROJECT_SOURCE_DIR}/README.md DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(DIRECTORY ${PROJECT_SOURCE_DIR}/libsrtc/doc/ DESTINATION ${CMAKE_INSTALL_DOCDIR})
