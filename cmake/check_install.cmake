# ctest tools_install: `cmake --install BUILD --prefix PREFIX` puts the binary, the libraries, the
# headers, the completion script and the examples in place, and the installed srtc runs.
file(REMOVE_RECURSE ${PREFIX})
execute_process(COMMAND ${CMAKE_COMMAND} --install ${BUILD} --prefix ${PREFIX} RESULT_VARIABLE rc OUTPUT_QUIET)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "cmake --install failed (${rc})")
endif()
foreach(f bin/srtc lib/libsrtc_core.a lib/libsrtc_io.a include/srtc/core/error.hpp include/srtc/io/config.hpp
          share/bash-completion/completions/srtc share/srtc/examples/metis-lite.yaml share/doc/srtc/README.md)
  if(NOT EXISTS ${PREFIX}/${f})
    message(FATAL_ERROR "not installed: ${PREFIX}/${f}")
  endif()
endforeach()
execute_process(COMMAND ${PREFIX}/bin/srtc config ${PREFIX}/share/srtc/examples/metis-lite.yaml
                RESULT_VARIABLE rc OUTPUT_QUIET)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "the installed srtc does not load the installed example (${rc})")
endif()
file(READ ${PREFIX}/share/bash-completion/completions/srtc script)
if(NOT script MATCHES "complete -o default -F _srtc srtc")
  message(FATAL_ERROR "the installed completion script is not srtc's")
endif()
file(REMOVE_RECURSE ${PREFIX})
