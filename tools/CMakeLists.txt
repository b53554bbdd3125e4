# The `srtc` command-line tool: main.cpp + one file per subcommand (cmd_<name>.cpp).
file(GLOB cli_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(srtc_cli ${cli_sources})
set_target_properties(srtc_cli PROPERTIES OUTPUT_NAME srtc)
target_include_directories(srtc_cli PRIVATE ${CLI11_INCLUDE_DIR} ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(srtc_cli PRIVATE srtc)
target_compile_definitions(srtc_cli PRIVATE SRTC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
